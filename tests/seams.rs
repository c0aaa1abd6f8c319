//! Light-map seam stitching (`--seams`), checked from the outside: the baked
//! glTF and EXR as the runtime loads them, seams found anew from the written
//! mesh, and the light maps read with the runtime's bilinear lookup.

use crate::common::*;
use glam::{Vec2, Vec3};
use kiln_fixtures::Light;
use kiln_runtime::scene::SceneData;

/// The sun's direction of travel and illuminance.
const SUN: Vec3 = Vec3::new(-0.4, -1.0, -0.3);
const SUN_E: f32 = 3.0;

/// The sun of these tests, added to `s`.
fn add_sun(s: &mut kiln_fixtures::Scene) {
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: SUN_E,
        },
        Vec3::new(0.0, 3.0, 0.0),
        SUN,
    );
}

/// Bake `scene` with `args` and `--seams seams` into `dir/seams`: that
/// directory and the bake.
fn bake_seams(
    scene: &std::path::Path,
    dir: &std::path::Path,
    args: &[&str],
    seams: &str,
) -> (std::path::PathBuf, kiln_runtime::Bake) {
    let out = dir.join(seams);
    let mut a = args.to_vec();
    a.extend(["--seams", seams]);
    let b = bake_ok(scene, &out, &a);
    (out, b)
}

/// A smooth sphere (generated light-map UVs: a dozen charts) lit by the sun
/// alone: convex, so each point's E/π is exactly SUN_E·max(0, n·l)/π, with n
/// the shading normal (no occluder, nothing to bounce off).
fn sunlit_sphere(dir: &std::path::Path) -> std::path::PathBuf {
    let mut s = sphere_scene(1.0, 48, 24);
    add_sun(&mut s);
    write_scene(&s, dir, "sphere.gltf")
}

/// One seam of the written mesh: the two sides' atlas uvs at the edge's ends
/// (in the same order along it) and the shading normals there.
struct Seam {
    a: [Vec2; 2],
    b: [Vec2; 2],
    n: [Vec3; 2],
}

/// Every edge two triangles share (the same corner positions) whose light-map
/// uvs differ there, whose normals agree (cos > 0.99) and whose faces meet at
/// under 41° (cos > 0.75): what the bake should have stitched, found from the
/// written glTF alone.
fn seams_of(scene: &SceneData) -> Vec<Seam> {
    use std::collections::HashMap;
    let inst = &scene.instances[0];
    let so = inst.lightmap.as_ref().unwrap().scale_offset;
    let atlas_uv = |uv: Vec2| Vec2::new(uv.x * so[0] + so[2], uv.y * so[1] + so[3]);
    let key = |p: Vec3| p.to_array().map(|c| (c + 0.0).to_bits());
    // Per edge (its two corners' position bits): each triangle's two atlas
    // uvs, two vertex normals and face normal there.
    type Side = (Vec2, Vec2, Vec3, Vec3, Vec3);
    let mut edges: HashMap<([u32; 3], [u32; 3]), Vec<Side>> = HashMap::new();
    for &m in &inst.meshes {
        let mesh = &scene.meshes[m];
        for t in mesh.indices.chunks_exact(3) {
            let t: [u32; 3] = t.try_into().unwrap();
            let p = t.map(|i| mesh.positions[i as usize]);
            let face = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            for k in 0..3 {
                let (i, j) = (t[k] as usize, t[(k + 1) % 3] as usize);
                let (i, j) = if key(mesh.positions[i]) < key(mesh.positions[j]) {
                    (i, j)
                } else {
                    (j, i)
                };
                edges
                    .entry((key(mesh.positions[i]), key(mesh.positions[j])))
                    .or_default()
                    .push((
                        atlas_uv(mesh.uv1[i]),
                        atlas_uv(mesh.uv1[j]),
                        mesh.normals[i],
                        mesh.normals[j],
                        face,
                    ));
            }
        }
    }
    let texel = 1.0 / scene.lightmaps[0].width as f32;
    edges
        .into_values()
        .filter(|e| e.len() == 2)
        .filter(|e| e[0].0.distance(e[1].0) > 1e-3 * texel || e[0].1.distance(e[1].1) > 1e-3 * texel)
        .filter(|e| e[0].2.dot(e[1].2) > 0.99 && e[0].3.dot(e[1].3) > 0.99 && e[0].4.dot(e[1].4) > 0.75)
        .map(|e| Seam {
            a: [e[0].0, e[0].1],
            b: [e[1].0, e[1].1],
            n: [e[0].2, e[0].3],
        })
        .collect()
}

/// Over points t = 1/8, 3/8, 5/8, 7/8 along every seam: the relative RMS of
/// the two sides' difference (over their mean), and of each side's error
/// against the exact E/π there (normal interpolated along the edge).
fn measure(scene: &SceneData, seams: &[Seam]) -> (f64, f64) {
    let lm = &scene.lightmaps[0];
    let l = -SUN.normalize();
    let (mut d2, mut m2, mut e2, mut t2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for s in seams {
        for k in 0..4 {
            let t = (k as f32 + 0.5) / 4.0;
            let at = |e: [Vec2; 2]| {
                let uv = e[0].lerp(e[1], t);
                let v = lm.sample_bilinear(uv.x, uv.y);
                Vec3::new(v[0], v[1], v[2])
            };
            let (a, b) = (at(s.a), at(s.b));
            let n = s.n[0].lerp(s.n[1], t).normalize();
            let exact = Vec3::splat(SUN_E * n.dot(l).max(0.0) / std::f32::consts::PI);
            d2 += (a - b).length_squared() as f64;
            m2 += ((a + b) * 0.5).length_squared() as f64;
            e2 += ((a - exact).length_squared() + (b - exact).length_squared()) as f64;
            t2 += 2.0 * exact.length_squared() as f64;
        }
    }
    ((d2 / m2).sqrt(), (e2 / t2).sqrt())
}

#[test]
fn smooth_seams_agree_across_the_cut_and_no_other_texel_moves() {
    // The same bake with --seams off and on (the default). Off, the two sides
    // of the sphere's cuts read different texels: 1.26 % relative RMS apart
    // (measured), from the grids' offsets and the gutters' dilated copies.
    // On, they must agree to a tenth of that (measured 0.05 %), and be no
    // further from the exact E/π than before (measured 0.67 % → 0.17 %: the
    // stitched value lies between two estimates of one irradiance). Only
    // texels within a bilinear footprint of a seam (1.5 texels of it) change;
    // every other is bit-identical.
    let dir = tempfile::tempdir().unwrap();
    let scene = sunlit_sphere(dir.path());
    let args = ["--resolution", "128", "--samples", "16", "--bounces", "0"];
    let bake = |seams: &str| {
        let (out, b) = bake_seams(&scene, dir.path(), &args, seams);
        (SceneData::load_baked(&out.join("sphere.gltf")).unwrap(), b)
    };
    let (off, off_bake) = bake("off");
    let (on, on_bake) = bake("on");
    assert!(off_bake.manifest["stats"].get("seams").is_none());
    assert_eq!(off_bake.manifest["settings"]["seams"], false);
    assert_eq!(on_bake.manifest["settings"]["seams"], true);
    let seams = seams_of(&on);
    assert!(seams.len() > 20, "{} seams", seams.len());
    let stats = &on_bake.manifest["stats"]["seams"];
    // The guard on steps leaves every one of them: the sun lights the sphere smoothly.
    assert_eq!(
        stats["edges"].as_u64().unwrap(),
        seams.len() as u64,
        "the bake found the same seams"
    );
    let ((gap_off, err_off), (gap_on, err_on)) = (measure(&off, &seams), measure(&on, &seams));
    eprintln!("mismatch {gap_off:.4} → {gap_on:.4}, error against exact {err_off:.4} → {err_on:.4}");
    assert!(gap_off > 0.006, "the control: unstitched seams differ ({gap_off})");
    assert!(gap_on < 0.1 * gap_off, "stitched: {gap_on} against {gap_off}");
    assert!(
        err_on <= err_off,
        "stitching moved the seams away from the exact value: {err_on} > {err_off}"
    );
    // Which texels changed: all near a seam, on one side of it or the other.
    let (w, h) = (on.lightmaps[0].width, on.lightmaps[0].height);
    let segments: Vec<[Vec2; 2]> = seams
        .iter()
        .flat_map(|s| [s.a, s.b])
        .map(|e| e.map(|uv| uv * Vec2::new(w as f32, h as f32)))
        .collect();
    let near = |p: Vec2| {
        segments.iter().any(|&[a, b]| {
            let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
            p.distance(a.lerp(b, t)) <= 1.5
        })
    };
    let mut changed = 0;
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (on.lightmaps[0].texel(x, y), off.lightmaps[0].texel(x, y));
            if a != b {
                changed += 1;
                let c = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                assert!(near(c), "texel ({x}, {y}) changed, away from every seam");
            }
        }
    }
    assert!(changed > 0 && changed as u64 <= stats["texels"].as_u64().unwrap());
}

#[test]
fn a_box_with_averaged_normals_keeps_its_hard_edges() {
    // A cube standing on a floor, its vertex normals averaged across every
    // corner (normalize(p − centre), as low-poly assets often ship): the
    // shading normals agree across each 90° edge, but the light steps there
    // (the bottom face is dark against the floor), so no edge is a seam and
    // --seams on writes the light maps of --seams off bit for bit.
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::Scene::default();
    let m = s.material("grey", [0.6; 3], [0.0; 3]);
    let mut floor = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    floor.quad(Vec3::ZERO, Vec3::X * 2.0, Vec3::NEG_Z * 2.0);
    let mut cube = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    let centre = Vec3::new(0.0, 0.3, 0.0);
    cube.cuboid(centre, Vec3::splat(0.3), false);
    cube.normals = cube.positions.iter().map(|p| (*p - centre).normalize()).collect();
    let (fm, cm) = (s.mesh("floor", vec![floor]), s.mesh("cube", vec![cube]));
    s.node("floor", fm, Vec3::ZERO);
    s.node("cube", cm, Vec3::ZERO);
    add_sun(&mut s);
    s.pack(64, 2);
    let scene = write_scene(&s, dir.path(), "box.gltf");
    let args = ["--resolution", "64", "--samples", "8", "--sky", "0.3,0.3,0.3"];
    let exr = |seams: &str| {
        let (out, b) = bake_seams(&scene, dir.path(), &args, seams);
        (std::fs::read(out.join("lightmap-0.exr")).unwrap(), b.manifest)
    };
    let ((on, manifest), (off, _)) = (exr("on"), exr("off"));
    assert_eq!(manifest["stats"]["seams"]["edges"], 0, "{}", manifest["stats"]["seams"]);
    assert!(on == off, "a hard edge was stitched");
}
