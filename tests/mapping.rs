//! `kiln unwrap --project`: texture coordinates from the formulas of
//! docs/CONVENTIONS.md ("Projection mappings"), checked against those formulas
//! written out again here, on shapes whose answer is known; seams split; the
//! output validates, bakes, and renders square checks.

use crate::common::*;
use glam::{DVec3, Vec2, Vec3};
use kiln_fixtures::{Material, Prim, Scene};
use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};

fn unwrap(scene: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    kiln()
        .arg("unwrap")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(args)
        .output()
        .expect("kiln runs")
}

fn unwrap_ok(scene: &Path, out: &Path, args: &[&str]) -> kiln_scene::Scene {
    let o = unwrap(scene, out, args);
    assert!(
        o.status.success(),
        "kiln unwrap failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    validate(out);
    kiln_scene::load(out).expect("the projected glTF loads")
}

/// A welded side of a cylinder about +Y: `seg` columns sharing the seam vertex,
/// `rows` bands, centred at the origin; and, when `caps`, two welded fans whose
/// centres lie on the axis.
fn cylinder(radius: f32, height: f32, seg: u32, rows: u32, caps: bool) -> Prim {
    let mut p = Prim::default();
    for r in 0..=rows {
        let y = height * (r as f32 / rows as f32 - 0.5);
        for s in 0..seg {
            let a = TAU as f32 * s as f32 / seg as f32;
            let n = Vec3::new(a.cos(), 0.0, a.sin());
            p.positions.push(n * radius + Vec3::Y * y);
            p.normals.push(n);
        }
    }
    for r in 0..rows {
        for s in 0..seg {
            let (a, b) = (r * seg + s, r * seg + (s + 1) % seg);
            let (c, d) = (a + seg, b + seg);
            p.indices.extend([a, c, b, b, c, d]);
        }
    }
    if caps {
        for (y, n, ring) in [(-0.5, -1.0f32, 0), (0.5, 1.0, rows * seg)] {
            let centre = p.positions.len() as u32;
            p.positions.push(Vec3::Y * height * y);
            p.normals.push(Vec3::Y * n);
            let first = p.positions.len() as u32;
            for s in 0..seg {
                let v = p.positions[(ring + s) as usize];
                p.positions.push(v);
                p.normals.push(Vec3::Y * n);
            }
            for s in 0..seg {
                let (a, b) = (first + s, first + (s + 1) % seg);
                if n > 0.0 {
                    p.indices.extend([centre, b, a]);
                } else {
                    p.indices.extend([centre, a, b]);
                }
            }
        }
    }
    p
}

/// A welded UV sphere: one vertex per pole, `seg` columns sharing the seam.
fn sphere(radius: f32, seg: u32, rings: u32) -> Prim {
    let mut p = Prim::default();
    p.positions.push(Vec3::Y * radius);
    p.normals.push(Vec3::Y);
    for r in 1..rings {
        let t = PI as f32 * r as f32 / rings as f32;
        for s in 0..seg {
            let a = TAU as f32 * s as f32 / seg as f32;
            let n = Vec3::new(t.sin() * a.cos(), t.cos(), t.sin() * a.sin());
            p.positions.push(n * radius);
            p.normals.push(n);
        }
    }
    p.positions.push(-Vec3::Y * radius);
    p.normals.push(-Vec3::Y);
    let south = p.positions.len() as u32 - 1;
    let ring = |r: u32, s: u32| 1 + (r - 1) * seg + s % seg;
    for s in 0..seg {
        p.indices.extend([0, ring(1, s + 1), ring(1, s)]);
        p.indices.extend([south, ring(rings - 1, s), ring(rings - 1, s + 1)]);
    }
    for r in 1..rings - 1 {
        for s in 0..seg {
            p.indices.extend([
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r, s + 1),
                ring(r + 1, s + 1),
                ring(r + 1, s),
            ]);
        }
    }
    p
}

fn one_mesh_scene(prim: Prim, at: Vec3) -> Scene {
    let mut s = Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mesh = s.mesh("shape", vec![Prim { material: m, ..prim }]);
    s.node("shape", mesh, at);
    s
}

/// The sky maps' u of direction d about +Y: 0.5 + atan2(x, −z)/2π.
fn azimuth_u(d: DVec3) -> f64 {
    0.5 + d.x.atan2(-d.z) / TAU
}

/// Every primitive's (world position, uv) per vertex (the fixtures put nodes at a translation).
fn vertices(s: &kiln_scene::Scene) -> Vec<(DVec3, Vec2)> {
    let mut v = Vec::new();
    for inst in &s.instances {
        for p in &s.meshes[inst.mesh].primitives {
            let uv = p.uv0.as_ref().expect("TEXCOORD_0 written");
            for (q, t) in p.positions.iter().zip(uv) {
                v.push((inst.world.transform_point3(q.as_dvec3()), *t));
            }
        }
    }
    v
}

/// Largest u extent of any triangle.
fn widest_u(s: &kiln_scene::Scene) -> f32 {
    let mut w = 0.0f32;
    for p in s.meshes.iter().flat_map(|m| &m.primitives) {
        let uv = p.uv0.as_ref().unwrap();
        for t in &p.triangles {
            let u = t.map(|i| uv[i as usize].x);
            w = w.max(u.iter().copied().fold(f32::MIN, f32::max) - u.iter().copied().fold(f32::MAX, f32::min));
        }
    }
    w
}

#[test]
fn planar_uvs_equal_the_formula_on_an_axis_aligned_quad() {
    // A quad facing +Z at z = 0.3 in a node at (1, 2, 3): along z the image's right
    // is +X and its up +Y, and v grows down the image, so
    // (u, v) = ((x − cx)/S, −(y − cy)/S), computed in f64 and rounded once.
    let d = tempfile::tempdir().unwrap();
    let mut q = Prim::default();
    q.quad(Vec3::new(0.25, -0.5, 0.3), Vec3::X * 0.75, Vec3::Y * 0.5);
    let src = write_scene(&one_mesh_scene(q, Vec3::new(1.0, 2.0, 3.0)), d.path(), "quad.gltf");
    let out = d.path().join("planar.gltf");
    let s = unwrap_ok(
        &src,
        &out,
        &[
            "--project",
            "planar",
            "--axis",
            "z",
            "--center",
            "0.5,1,0",
            "--scale",
            "2",
        ],
    );
    let v = vertices(&s);
    assert_eq!(v.len(), 4, "a planar projection splits nothing");
    for (p, uv) in v {
        let expect = Vec2::new(((p.x - 0.5) / 2.0) as f32, (-(p.y - 1.0) / 2.0) as f32);
        assert_eq!(uv, expect, "at {p}");
    }
    // --axis -z looks from behind: the image's right is −X.
    let s = unwrap_ok(
        &src,
        &out,
        &["--project", "planar", "--axis", "-z", "--center", "0,0,0"],
    );
    for (p, uv) in vertices(&s) {
        assert_eq!(uv, Vec2::new(-p.x as f32, -p.y as f32), "at {p}");
    }
}

#[test]
fn cylindrical_and_spherical_uvs_follow_the_formula_and_split_the_seam() {
    let d = tempfile::tempdir().unwrap();
    // Cylinder of radius 0.5, height 2, in a node at (3, 1, −2); the default
    // centre is its bounds centre (3, 1, −2); u = the sky's azimuth about +Y,
    // v = −(y − cy)/S.
    let at = Vec3::new(3.0, 1.0, -2.0);
    let src = write_scene(
        &one_mesh_scene(cylinder(0.5, 2.0, 24, 4, true), at),
        d.path(),
        "cyl.gltf",
    );
    let out = d.path().join("cyl-uv.gltf");
    let s = unwrap_ok(&src, &out, &["--project", "cylindrical", "--scale", "4"]);
    let c = at.as_dvec3();
    let mut checked = 0;
    for (p, uv) in vertices(&s) {
        let q = p - c;
        if q.x.hypot(q.z) < 1e-6 {
            continue; // cap centres: on the axis, checked below
        }
        let du = (uv.x as f64 - azimuth_u(q)).rem_euclid(1.0);
        assert!(du.min(1.0 - du) < 1e-6, "u {} at {q} (expected {})", uv.x, azimuth_u(q));
        assert!((uv.y as f64 + q.y / 4.0).abs() < 1e-6, "v {} at {q}", uv.y);
        checked += 1;
    }
    assert!(checked >= 24 * 5 + 2 * 24, "{checked} vertices checked");
    assert!(widest_u(&s) <= 0.5, "a triangle spans {} of u", widest_u(&s));
    // The seam column and the cap centres were split: more vertices than the input.
    let before: usize = kiln_scene::load(&src).unwrap().meshes[0].primitives[0].positions.len();
    let after: usize = s.meshes[0].primitives[0].positions.len();
    assert!(after > before + 5, "{before} → {after} vertices");
    // Each cap-centre corner takes the u of its triangle's centroid.
    let prim = &s.meshes[0].primitives[0];
    let uv = prim.uv0.as_ref().unwrap();
    let mut poles = 0;
    for t in &prim.triangles {
        for k in 0..3 {
            let p = prim.positions[t[k] as usize].as_dvec3();
            if p.x.hypot(p.z) < 1e-6 {
                let centroid: DVec3 = t.iter().map(|&i| prim.positions[i as usize].as_dvec3()).sum::<DVec3>() / 3.0;
                let du = (uv[t[k] as usize].x as f64 - azimuth_u(centroid)).rem_euclid(1.0);
                assert!(du.min(1.0 - du) < 1e-6);
                poles += 1;
            }
        }
    }
    assert_eq!(poles, 48, "one axis corner per cap triangle");

    // Sphere of radius 0.8 about the origin: u as above, v = acos(y/|p|)/π, the
    // sky maps' mapping (v = φ/π + ½ with φ measured down from the equator).
    let src = write_scene(&one_mesh_scene(sphere(0.8, 32, 16), Vec3::ZERO), d.path(), "sph.gltf");
    let out = d.path().join("sph-uv.gltf");
    let s = unwrap_ok(&src, &out, &["--project", "spherical"]);
    for (p, uv) in vertices(&s) {
        let v = (p.y / p.length()).acos() / PI;
        assert!((uv.y as f64 - v).abs() < 1e-6, "v {} at {p}", uv.y);
        if p.x.hypot(p.z) > 1e-6 {
            let du = (uv.x as f64 - azimuth_u(p)).rem_euclid(1.0);
            assert!(du.min(1.0 - du) < 1e-6, "u {} at {p}", uv.x);
        }
    }
    assert!(widest_u(&s) <= 0.5, "a triangle spans {} of u", widest_u(&s));
    // MikkTSpace TANGENTs for the new TEXCOORD_0, one per vertex.
    let p = &s.meshes[0].primitives[0];
    assert_eq!(p.tangents.as_ref().map(Vec::len), Some(p.positions.len()));
}

/// The box faces' image axes (right, up), as docs/CONVENTIONS.md lists them.
fn box_axes(n: DVec3) -> (DVec3, DVec3) {
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        if n.x >= 0.0 {
            (-DVec3::Z, DVec3::Y)
        } else {
            (DVec3::Z, DVec3::Y)
        }
    } else if a.y >= a.z {
        if n.y >= 0.0 {
            (DVec3::X, -DVec3::Z)
        } else {
            (DVec3::X, DVec3::Z)
        }
    } else if n.z >= 0.0 {
        (DVec3::X, DVec3::Y)
    } else {
        (-DVec3::X, DVec3::Y)
    }
}

#[test]
fn box_faces_follow_the_dominant_normal_axis() {
    let d = tempfile::tempdir().unwrap();
    for (name, prim) in [
        ("cube", {
            let mut p = Prim::default();
            p.cuboid(Vec3::ZERO, Vec3::new(0.5, 0.75, 1.0), false);
            p
        }),
        ("sphere", sphere(1.0, 16, 9)),
    ] {
        let src = write_scene(
            &one_mesh_scene(prim, Vec3::new(0.5, 0.0, 0.0)),
            d.path(),
            &format!("{name}.gltf"),
        );
        let out = d.path().join(format!("{name}-box.gltf"));
        let s = unwrap_ok(&src, &out, &["--project", "box", "--center", "0,0,0", "--scale", "0.5"]);
        let world = s.instances[0].world;
        let p = &s.meshes[s.instances[0].mesh].primitives[0];
        let uv = p.uv0.as_ref().unwrap();
        for t in &p.triangles {
            let w = t.map(|i| world.transform_point3(p.positions[i as usize].as_dvec3()));
            let (right, up) = box_axes((w[1] - w[0]).cross(w[2] - w[0]));
            for k in 0..3 {
                let expect = Vec2::new((w[k].dot(right) / 0.5) as f32, (-w[k].dot(up) / 0.5) as f32);
                assert_eq!(uv[t[k] as usize], expect, "{name}: corner at {}", w[k]);
            }
        }
    }
}

#[test]
fn nodes_sharing_a_mesh_get_a_copy_each_when_their_uvs_differ() {
    // One mesh in two nodes, projected about a fixed centre: each node's UVs follow
    // its own world positions, so the second node gets a copy of the mesh. With
    // each node's own centre (the default) they differ by a translation only and
    // share the mesh.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mut q = Prim::default();
    q.quad(Vec3::ZERO, Vec3::X * 0.5, Vec3::Y * 0.5);
    let mesh = s.mesh("quad", vec![Prim { material: m, ..q }]);
    s.node("a", mesh, Vec3::new(-1.0, 0.0, 0.0));
    s.node("b", mesh, Vec3::new(2.0, 0.0, 0.0));
    let src = write_scene(&s, d.path(), "two.gltf");
    let out = d.path().join("two-uv.gltf");
    let got = unwrap_ok(&src, &out, &["--project", "planar", "--axis", "z", "--center", "0,0,0"]);
    assert_eq!(got.meshes.len(), 2);
    assert_ne!(got.instances[0].mesh, got.instances[1].mesh);
    for (p, uv) in vertices(&got) {
        assert_eq!(uv, Vec2::new(p.x as f32, -p.y as f32), "at {p}");
    }
    let got = unwrap_ok(&src, &out, &["--project", "planar", "--axis", "z"]);
    assert_eq!(got.meshes.len(), 1);
    // --only projects the named node alone; the other keeps the original UVs.
    let got = unwrap_ok(
        &src,
        &out,
        &["--project", "planar", "--axis", "z", "--only", "b", "--scale", "3"],
    );
    let (a, b) = (&got.instances[0], &got.instances[1]);
    assert_ne!(a.mesh, b.mesh);
    let uv_a = got.meshes[a.mesh].primitives[0].uv0.as_ref().unwrap();
    let uv_b = got.meshes[b.mesh].primitives[0].uv0.as_ref().unwrap();
    assert!(
        uv_a.iter().all(|t| (0.0..=1.0).contains(&t.x)),
        "node a keeps the fixture's [0, 1] uvs"
    );
    assert!(
        uv_b.iter().all(|t| t.x.abs() <= 0.5 / 3.0 + 1e-6),
        "node b: ±0.5/3 about its centre"
    );
}

#[test]
fn obj_input_and_texcoord_1_write_a_valid_gltf() {
    let d = tempfile::tempdir().unwrap();
    let obj = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/cornell-box/CornellBox-Original.obj");
    let out = d.path().join("cb.gltf");
    let s = unwrap_ok(&obj, &out, &["--project", "box"]);
    assert!(s.meshes.iter().flat_map(|m| &m.primitives).all(|p| p.uv0.is_some()));
    // Light-map UVs by projection: TEXCOORD_1, the material UVs left alone.
    let src = write_scene(&one_mesh_scene(sphere(1.0, 16, 8), Vec3::ZERO), d.path(), "s.gltf");
    let before = kiln_scene::load(&src).unwrap();
    let out = d.path().join("s1.gltf");
    let s = unwrap_ok(&src, &out, &["--project", "spherical", "--texcoord", "1"]);
    let p = &s.meshes[0].primitives[0];
    assert!(p.uv1.is_some() && p.uv0.is_some(), "TEXCOORD_0 is kept continuous");
    assert_eq!(before.meshes[0].primitives[0].triangles.len(), p.triangles.len());
}

#[test]
fn a_projected_mesh_bakes_a_flat_normal_map_against_itself() {
    // `kiln bake normal --low` on the projected mesh with the original as the
    // high-poly: the same surface, so every covered texel is the flat tangent-space
    // normal (128, 128, 255) within one code, if the UVs and the MikkTSpace
    // tangents written with them agree.
    let d = tempfile::tempdir().unwrap();
    let src = write_scene(
        &one_mesh_scene(cylinder(0.5, 1.5, 32, 3, false), Vec3::ZERO),
        d.path(),
        "c.gltf",
    );
    let low = d.path().join("c-uv.gltf");
    unwrap_ok(&src, &low, &["--project", "cylindrical", "--scale", "1.5"]);
    let map = d.path().join("n.png");
    let o = kiln()
        .args(["bake", "normal", "--high"])
        .arg(&src)
        .arg("--low")
        .arg(&low)
        .arg("--out")
        .arg(&map)
        .args(["--resolution", "128", "--samples", "1", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&map).unwrap().to_rgb8();
    let mut covered = 0;
    for p in img.pixels() {
        covered += 1;
        for (c, flat) in p.0.iter().zip([128u8, 128, 255]) {
            assert!(c.abs_diff(flat) <= 1, "texel {:?}", p.0);
        }
    }
    assert_eq!(covered, 128 * 128);
}

/// Linear radiance of an EXR image, row-major RGBA.
fn read_exr(p: &std::path::Path) -> (usize, usize, Vec<f32>) {
    let img = kiln_runtime::Lightmap::load(p).unwrap();
    (img.width, img.height, img.texels.into_iter().flatten().collect())
}

/// Sub-pixel positions where `line` crosses `mid`.
fn crossings(line: &[f32], mid: f32) -> Vec<f64> {
    line.windows(2)
        .enumerate()
        .filter(|(_, w)| (w[0] - mid) * (w[1] - mid) < 0.0)
        .map(|(i, w)| i as f64 + ((mid - w[0]) / (w[1] - w[0])) as f64)
        .collect()
}

#[test]
fn a_box_projected_cube_shows_square_checks_of_the_right_size_on_all_six_faces() {
    // A unit cube with an 8×8 checker texture, box-projected at --scale 1 (one
    // texture tile per world unit: checks of 0.125), light-mapped under a uniform
    // sky of 1 (a convex object sees the whole sky: E/π = 1 but for the two
    // shapes beside it, so the picture is the base colour), and seen head-on
    // through each face with `kiln preview`.
    // The checks measure 1 ± 2 % of their expected size in pixels, in both
    // directions, on every face.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let px = 256u32;
    let checker = image::RgbImage::from_fn(px, px, |x, y| {
        if (x / 32 + y / 32) % 2 == 0 {
            image::Rgb([230, 230, 230])
        } else {
            image::Rgb([20, 20, 20])
        }
    });
    let mut png = Vec::new();
    checker
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    s.materials.push(Material {
        name: "checker".into(),
        base_color: [1.0; 4],
        emissive: [0.0; 3],
        double_sided: false,
        base_color_png: Some(png),
        emissive_png: None,
        metallic_roughness: None,
        alpha: None,
    });
    let mut cube = Prim::default();
    cube.cuboid(Vec3::ZERO, Vec3::splat(0.5), false);
    let mesh = s.mesh("cube", vec![cube]);
    s.node("cube", mesh, Vec3::ZERO);
    // Beside it, out of every head-on view (28.6° off axis or behind, the views
    // span ±15°): a cylinder and a sphere, for the picture; each node gets its own
    // projection through --only, one run after another (box first for all, so
    // every step has the TEXCOORD_0 its textured material needs).
    let mesh = s.mesh("cylinder", vec![cylinder(0.5, 1.2, 48, 1, true)]);
    s.node("cylinder", mesh, Vec3::new(3.0, 0.0, -3.0));
    let mesh = s.mesh("sphere", vec![sphere(0.6, 48, 24)]);
    s.node("sphere", mesh, Vec3::new(-3.0, 0.0, -3.0));
    let src = write_scene(&s, d.path(), "cube.gltf");
    let projected = d.path().join("cube-box.gltf");
    let step = d.path().join("step.gltf");
    unwrap_ok(&src, &projected, &["--project", "box"]);
    unwrap_ok(
        &projected,
        &step,
        &["--project", "cylindrical", "--only", "cylinder", "--scale", "3.14159"],
    );
    let back = unwrap_ok(&step, &projected, &["--project", "spherical", "--only", "sphere"]);
    assert_eq!(back.meshes.len(), 3);
    let baked = d.path().join("baked");
    bake_ok(
        &projected,
        &baked,
        &["--resolution", "128", "--samples", "8", "--sky", "1,1,1"],
    );
    let gltf = baked.join("cube-box.gltf");
    let (size, dist, fov) = (240usize, 2.5f64, 30f64);
    // Pixels per world unit on the face plane, at distance dist − 0.5.
    let per_unit = size as f64 / (2.0 * (dist - 0.5) * (fov.to_radians() / 2.0).tan());
    let expect = 0.125 * per_unit;
    for axis in [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z] {
        let img = d.path().join("face.exr");
        let cam = axis * dist;
        let o = kiln()
            .arg("preview")
            .arg(&gltf)
            .arg("--out")
            .arg(&img)
            .args(["--width", &size.to_string(), "--height", &size.to_string(), "--quiet"])
            .arg(format!("--camera-pos={},{},{}", cam.x, cam.y, cam.z))
            .args(["--look-at", "0,0,0", "--fov-y", &fov.to_string(), "--supersample", "2"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (w, h, rgba) = read_exr(&img);
        let lum = |x: usize, y: usize| rgba[(y * w + x) * 4 + 1];
        // Through the middle of a check row/column (1/16 world unit off centre),
        // over the inner 80 % of the face.
        let off = (0.0625 * per_unit).round() as usize;
        let half = (0.4 * per_unit) as usize;
        let (cx, cy) = (w / 2, h / 2);
        let row: Vec<f32> = (cx - half..cx + half).map(|x| lum(x, cy + off)).collect();
        let col: Vec<f32> = (cy - half..cy + half).map(|y| lum(cx + off, y)).collect();
        let mid = (0.79 + 0.007) / 2.0; // the two checks' linear albedo
        let period = |line: &[f32]| {
            let c = crossings(line, mid);
            assert!(c.len() >= 5, "face {axis}: {} crossings", c.len());
            (c[c.len() - 1] - c[0]) / (c.len() - 1) as f64
        };
        let (pu, pv) = (period(&row), period(&col));
        eprintln!("face {axis}: checks {pu:.3} × {pv:.3} px, expected {expect:.3}");
        assert!((pu / pv - 1.0).abs() < 0.02, "face {axis}: checks {pu:.2} × {pv:.2} px");
        assert!(
            (pu / expect - 1.0).abs() < 0.02,
            "face {axis}: {pu:.2} px, expected {expect:.2}"
        );
        assert!(
            (pv / expect - 1.0).abs() < 0.02,
            "face {axis}: {pv:.2} px, expected {expect:.2}"
        );
    }
    // The three projections in one picture (docs/images/projections.png).
    let picture = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("../test-output/projections.png");
    std::fs::create_dir_all(picture.parent().unwrap()).unwrap();
    let o = kiln()
        .arg("preview")
        .arg(&gltf)
        .arg("--out")
        .arg(&picture)
        .args([
            "--width",
            "960",
            "--height",
            "400",
            "--camera-pos",
            "0,3.0,5.5",
            "--look-at",
            "0,-0.3,-1.5",
        ])
        .args(["--fov-y", "30", "--supersample", "2", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn bad_projection_flags_are_clear_errors_and_write_nothing() {
    let d = tempfile::tempdir().unwrap();
    let src = write_scene(&one_mesh_scene(sphere(1.0, 8, 4), Vec3::ZERO), d.path(), "s.gltf");
    let out = d.path().join("out.gltf");
    for (args, says) in [
        (
            vec!["--project", "spherical", "--scale", "2"],
            "--scale does not apply to the spherical",
        ),
        (vec!["--project", "planar", "--scale", "0"], "--scale must be positive"),
        (
            vec!["--project", "planar", "--axis", "0,0,0"],
            "the axis must not be zero",
        ),
        (
            vec!["--project", "box", "--axis", "x"],
            "--axis does not apply to --project box",
        ),
        (
            vec!["--project", "planar", "--only", "nope"],
            "nope: no node with a mesh has that name",
        ),
        (vec!["--texcoord", "0"], "--texcoord 0 needs --project"),
        (vec!["--project", "planar", "--texcoord", "2"], "2 is not in 0..=1"),
        (vec!["--project", "conical"], "invalid value 'conical'"),
        (
            vec!["--project", "planar", "--scale", "1e-40"],
            "beyond the range of f32",
        ),
    ] {
        let o = unwrap(&src, &out, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{args:?}: {err}");
        assert!(
            !out.exists() && !d.path().join("out.bin").exists(),
            "{args:?} wrote output"
        );
    }
    let o = unwrap(&src, &d.path().join("out.glb"), &["--project", "planar"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--out must name a .gltf"));
    let o = unwrap(&src, &src, &["--project", "planar"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("would overwrite the input"));
}

#[test]
fn degenerate_triangles_get_unit_tangents() {
    // A triangle with (almost) no uv area: MikkTSpace gives its corners a zero
    // tangent; glTF requires unit TANGENTs (the validator checks), so they get a
    // unit vector perpendicular to the normal.
    let d = tempfile::tempdir().unwrap();
    let mut q = Prim::default();
    q.quad(Vec3::ZERO, Vec3::X * 0.5, Vec3::Y * 0.5);
    // A sliver from the DamagedHelmet whose box-projected corners MikkTSpace left at zero.
    for p in [
        [0.911399, 0.414210, 0.104132],
        [0.910528, 0.413896, 0.107833],
        [0.942180, 0.425288, -0.027454],
    ] {
        q.positions.push(Vec3::from_array(p));
        q.normals.push(Vec3::X);
        q.uv0.push(Vec2::ZERO);
        q.chart_uv.push(Vec2::ZERO);
        q.chart.push(0);
    }
    q.indices.extend([4, 5, 6]);
    let src = write_scene(&one_mesh_scene(q, Vec3::ZERO), d.path(), "degenerate.gltf");
    let s = unwrap_ok(&src, &d.path().join("out.gltf"), &["--project", "box"]);
    let p = &s.meshes[0].primitives[0];
    for (t, n) in p.tangents.as_ref().unwrap().iter().zip(p.normals.as_ref().unwrap()) {
        assert!(
            (t.truncate().length() - 1.0).abs() < 1e-5 && t.truncate().dot(*n).abs() < 1e-5,
            "{t}"
        );
    }
}
