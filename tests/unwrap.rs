//! Light maps on scenes without TEXCOORD_1: generated layouts (uvunwrap) must be
//! exact — every triangle present, no two charts sharing a texel, equal density
//! across scaled instances — and bakes on them must meet the analytic answers.

use crate::common::*;
use glam::{Vec2, Vec3};
use kiln_fixtures::{Light, Prim, Scene};
use std::path::{Path, PathBuf};

fn strip_uv1(s: &mut Scene) {
    for (_, prims) in &mut s.meshes {
        prims.iter_mut().for_each(|p| p.uv1 = None);
    }
}

/// A square quad (centre `c`, half-side `half`, in the XZ plane facing up) whose
/// authored TEXCOORD_1 is the rectangle `lo`–`hi`.
fn authored_quad(material: usize, c: Vec3, half: f32, lo: Vec2, hi: Vec2) -> Prim {
    let mut q = Prim {
        material,
        ..Default::default()
    };
    q.quad(c, Vec3::X * half, Vec3::NEG_Z * half);
    q.uv1 = Some(vec![lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)]);
    q
}

#[test]
fn the_cornell_box_obj_bakes_with_generated_uvs_and_a_valid_gltf() {
    let d = tempfile::tempdir().unwrap();
    let obj = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/cornell-box/CornellBox-Original.obj");
    let out = d.path().join("out");
    let b = bake_ok(&obj, &out, &["--resolution", "128", "--samples", "8"]);
    let a = &b.manifest["atlases"][0];
    assert_eq!(a["shared_texels"], 0, "generated charts never share a texel");
    assert_eq!(a["overlapping_texels"], 0);
    assert!(
        b.manifest["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().starts_with("generated light-map UVs"))
    );
    // The light (Ke 17, 12, 4) lights the room: the mean of the valid texels is well above zero.
    let valid: Vec<f32> = b.atlases[0]
        .texels
        .iter()
        .filter(|t| t[3] == 1.0)
        .map(|t| t[0])
        .collect();
    assert!(valid.len() > 5000 && valid.iter().sum::<f32>() / valid.len() as f32 > 0.1);
    validate(&out.join("CornellBox-Original.gltf"));
    // The written glTF carries TEXCOORD_1 and reads back into Kiln.
    let back = kiln_scene::load(&out.join("CornellBox-Original.gltf")).unwrap();
    assert!(
        back.meshes
            .iter()
            .flat_map(|m| &m.primitives)
            .all(|p| p.triangles.is_empty() || p.uv1.is_some())
    );
    // Texels where they matter (issue 11): the lamp, whose reflected light is
    // nothing next to its emission, holds under 10 % of the texels. Texels are
    // proportional to light-map uv area (measured: 0.67 %, at the density of the
    // walls).
    let uv_area = |lamp: bool| -> f32 {
        back.meshes
            .iter()
            .flat_map(|m| &m.primitives)
            .filter(|p| p.material.is_some_and(|m| back.materials[m].name == "light") == lamp)
            .flat_map(|p| {
                let uv = p.uv1.as_ref().unwrap();
                p.triangles.iter().map(move |t| {
                    let (a, b, c) = (uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]);
                    0.5 * (b - a).perp_dot(c - a).abs()
                })
            })
            .sum()
    };
    let (lamp, rest) = (uv_area(true), uv_area(false));
    assert!(
        lamp > 0.0 && lamp / (lamp + rest) < 0.10,
        "the lamp holds {lamp} of {rest} uv area"
    );
}

#[test]
fn analytic_answers_hold_on_generated_layouts() {
    // The uniform-sky plane (exactly L) and the white furnace (Le Σρ^k, mean within
    // 0.5 %) of tests/lightmap.rs, without authored light-map UVs.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.8; 3], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    let p = write_scene(&s, d.path(), "plane.gltf");
    let b = bake_ok(
        &p,
        &d.path().join("p"),
        &["--resolution", "64", "--samples", "8", "--sky", "0.5,0.7,1.0"],
    );
    let valid: Vec<_> = b.atlases[0].texels.iter().filter(|t| t[3] == 1.0).collect();
    assert!(valid.len() > 1000, "{} texels", valid.len());
    assert!(
        valid
            .iter()
            .all(|t| (rgb(**t) - Vec3::new(0.5, 0.7, 1.0)).abs().max_element() < 1e-5)
    );

    let mut f = Scene::default();
    let m = f.material("furnace", [0.5; 3], [2.0; 3]);
    let mut bx = Prim {
        material: m,
        ..Default::default()
    };
    bx.cuboid(Vec3::ZERO, Vec3::ONE, true);
    let mesh = f.mesh("box", vec![bx]);
    f.node("box", mesh, Vec3::ZERO);
    let p = write_scene(&f, d.path(), "furnace.gltf");
    let b = bake_ok(
        &p,
        &d.path().join("f"),
        &["--resolution", "32", "--samples", "256", "--bounces", "3"],
    );
    let expected = 2.0 * (1.0 + 0.5 + 0.25 + 0.125);
    let mean = valid_mean(&b);
    assert!(
        (mean / expected - 1.0).abs() < 0.005,
        "furnace mean {mean} vs {expected}"
    );
}

/// A torus of `n` × `m` quads with smooth normals (no UVs).
fn torus(r: f32, t: f32, n: u32, m: u32) -> Prim {
    let mut p = Prim::default();
    for i in 0..n {
        for j in 0..m {
            let (a, b) = (
                std::f32::consts::TAU * i as f32 / n as f32,
                std::f32::consts::TAU * j as f32 / m as f32,
            );
            let c = Vec3::new(a.cos(), 0.0, a.sin());
            let nrm = c * b.cos() + Vec3::Y * b.sin();
            p.positions.push(c * r + nrm * t);
            p.normals.push(nrm);
            p.uv0.push(glam::Vec2::ZERO);
            p.chart_uv.push(glam::Vec2::ZERO);
            p.chart.push(0);
        }
    }
    for i in 0..n {
        for j in 0..m {
            let q = |i: u32, j: u32| (i % n) * m + (j % m);
            let (a, b, c, e) = (q(i, j), q(i + 1, j), q(i + 1, j + 1), q(i, j + 1));
            p.indices.extend([a, e, c, a, c, b]);
        }
    }
    p
}

#[test]
fn generated_charts_never_share_texels_and_scaled_instances_share_one_density() {
    // A box (hard edges), a sphere, a torus and one mesh drawn at scales 1 and 2:
    // zero texels touched by two charts (conservative coverage), every triangle
    // baked, and the scale-2 instance's rectangle twice the scale-1 one's (±2 %:
    // whole-texel rounding of the packed rectangles).
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let mut bx = Prim {
        material: m,
        ..Default::default()
    };
    bx.cuboid(Vec3::ZERO, Vec3::new(0.5, 0.3, 0.4), false);
    let mut sp = Prim {
        material: m,
        ..Default::default()
    };
    sp.sphere(Vec3::ZERO, 0.5, 24, 12);
    let mut to = torus(0.6, 0.2, 24, 12);
    to.material = m;
    let (b, sph, tor) = (
        s.mesh("box", vec![bx]),
        s.mesh("sphere", vec![sp]),
        s.mesh("torus", vec![to]),
    );
    s.node("box", b, Vec3::new(-2.0, 0.5, 0.0));
    s.node("sphere", sph, Vec3::new(0.0, 0.5, 0.0));
    s.node("torus", tor, Vec3::new(2.0, 0.5, 0.0));
    let big = s.node("box_big", b, Vec3::new(0.0, 0.6, 3.0));
    s.nodes[big].scale = Some(Vec3::splat(2.0));
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 3.0,
        },
        Vec3::Y * 5.0,
        Vec3::new(0.3, -1.0, 0.2),
    );
    let p = write_scene(&s, d.path(), "shapes.gltf");
    // Both packers (`--packing`) keep every invariant; the manifest names
    // the packer where it is not the default.
    for packing in ["shape", "fast"] {
        let out = d.path().join(packing);
        let bake = bake_ok(
            &p,
            &out,
            &[
                "--resolution",
                "256",
                "--samples",
                "4",
                "--sky",
                "0.2,0.2,0.2",
                "--padding",
                "2",
                "--packing",
                packing,
            ],
        );
        let recorded = bake.manifest["settings"].get("packing").and_then(|v| v.as_str());
        assert_eq!(recorded, (packing == "fast").then_some("fast"));
        check_shapes_bake(&bake, &out);
    }
}

/// The invariants of a bake of the box, sphere, torus and scaled box scene.
fn check_shapes_bake(bake: &kiln_runtime::Bake, out: &Path) {
    for a in bake.manifest["atlases"].as_array().unwrap() {
        assert_eq!(a["shared_texels"], 0, "charts share texels: {a:#}");
        assert_eq!(a["overlapping_texels"], 0);
    }
    assert_eq!(bake.manifest["stats"]["degenerate_triangles"], 0);
    // Equal density: rectangle sizes scale with the node.
    let (small, large) = (bake.node("box").unwrap(), bake.node("box_big").unwrap());
    for k in 0..2 {
        let r = large.scale_offset[k] / small.scale_offset[k];
        assert!((r - 2.0).abs() < 0.04, "axis {k}: {r}");
    }
    // Every triangle got texels: each node's region holds valid texels, and the
    // re-read glTF has TEXCOORD_1 with non-zero UV area on every triangle.
    let back = kiln_scene::load(&out.join("shapes.gltf")).unwrap();
    for mesh in &back.meshes {
        for prim in &mesh.primitives {
            let uv = prim.uv1.as_ref().expect("TEXCOORD_1 written");
            for t in &prim.triangles {
                let (a, b, c) = (uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]);
                assert!(
                    (b - a).perp_dot(c - a).abs() > 1e-9,
                    "triangle {t:?} of '{}' has no UV area",
                    mesh.name
                );
            }
        }
    }
    validate(&out.join("shapes.gltf"));
}

#[test]
fn generated_layouts_are_deterministic_across_threads() {
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    strip_uv1(&mut s);
    let p = write_scene(&s, d.path(), "demo.gltf");
    for packing in ["shape", "fast"] {
        let args = |t: &'static str| {
            [
                "--resolution",
                "64",
                "--samples",
                "4",
                "--threads",
                t,
                "--packing",
                packing,
            ]
        };
        let (a, b) = (
            d.path().join(format!("{packing}-1")),
            d.path().join(format!("{packing}-2")),
        );
        bake_ok(&p, &a, &args("1"));
        bake_ok(&p, &b, &args("2"));
        for f in ["lightmap-0.exr", "demo.bin"] {
            assert_eq!(
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
                "{packing}: {f}"
            );
        }
    }
}

fn unwrap_run(scene: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    kiln()
        .arg("unwrap")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .expect("kiln runs")
}

#[test]
fn kiln_unwrap_writes_a_valid_gltf_and_a_chart_picture_without_baking() {
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    strip_uv1(&mut s);
    let p = write_scene(&s, d.path(), "demo.gltf");
    let out = d.path().join("out").join("room.gltf");
    let o = unwrap_run(&p, &out, &["--resolution", "256"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("overlaps 0"), "{stdout}");
    validate(&out);
    assert!(out.with_file_name("room.bin").exists());
    assert!(!out.with_file_name("bake.json").exists(), "unwrap does not bake");
    let back = kiln_scene::load(&out).unwrap();
    assert!(
        back.meshes
            .iter()
            .flat_map(|m| &m.primitives)
            .all(|p| p.triangles.is_empty() || p.uv1.is_some())
    );
    // The picture: gutters dark, charts in many colours, as large as the atlas.
    let pic = image::open(out.with_file_name("room.atlas-0.png")).unwrap().to_rgb8();
    assert_eq!(pic.dimensions(), (256, 256));
    let colours: std::collections::HashSet<[u8; 3]> = pic.pixels().map(|p| p.0).collect();
    assert!(
        colours.contains(&[24, 24, 28]) && colours.len() > 20,
        "{} colours",
        colours.len()
    );
    // Every node with a mesh has its light-map reference.
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let refs = doc["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| !n["extras"]["kiln_lightmap"].is_null())
        .count();
    assert_eq!(refs, s.nodes.iter().filter(|n| n.mesh.is_some()).count());
}

#[test]
fn curved_meshes_unwrap_with_low_stretch_and_repack_evens_density() {
    // Sander's L2 stretch of the generated layout of a sphere and a torus:
    // mean ≤ 1.05 and worst triangle ≤ 1.4 (LSCM + ARAP; measured 1.004 / 1.151).
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let mut sp = Prim {
        material: m,
        ..Default::default()
    };
    sp.sphere(Vec3::ZERO, 1.0, 48, 24);
    let mut to = torus(1.0, 0.35, 48, 24);
    to.material = m;
    let (a, b) = (s.mesh("sphere", vec![sp]), s.mesh("torus", vec![to]));
    s.node("sphere", a, Vec3::ZERO);
    s.node("torus", b, Vec3::new(3.0, 0.0, 0.0));
    let p = write_scene(&s, d.path(), "curved.gltf");
    let o = unwrap_run(&p, &d.path().join("u.gltf"), &["--resolution", "512"]);
    assert!(o.status.success());
    let line = String::from_utf8_lossy(&o.stdout)
        .lines()
        .find(|l| l.contains("L2 stretch"))
        .unwrap()
        .to_string();
    let num = |key: &str| -> f64 {
        line.split(key)
            .nth(1)
            .unwrap()
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches(',')
            .parse()
            .unwrap()
    };
    let (mean, max) = (num("mean "), num("max "));
    assert!(mean <= 1.05 && max <= 1.4, "{line}");

    // The demo's authored layout has a lat–long sphere chart at another density
    // (spread 1.25); --repack makes every chart the same density (spread ≤ 1.02;
    // measured 1.000).
    let mut demo = kiln_fixtures::demo_room();
    demo.pack(256, 2);
    let p = write_scene(&demo, d.path(), "demo.gltf");
    let spread = |args: &[&str]| {
        let out = d.path().join(format!("o{}", args.len()));
        let b = bake_ok(
            &p,
            &out,
            &[&["--resolution", "256", "--samples", "1"][..], args].concat(),
        );
        b.manifest["layout"]["density_spread"].as_f64().unwrap()
    };
    let (authored, repacked) = (spread(&[]), spread(&["--repack"]));
    assert!(authored > 1.2, "authored spread {authored}");
    assert!(repacked < 1.02, "repacked spread {repacked}");
}

/// The demo packed at 128² with the sphere's TEXCOORD_1 removed (a mesh without
/// light-map UVs beside authored ones), written to `dir/mixed.gltf`.
fn demo_without_sphere_uv1(dir: &Path) -> (Scene, PathBuf) {
    let mut s = kiln_fixtures::demo_room();
    s.pack(128, 2);
    let sphere = s.meshes.iter().position(|(n, _)| n == "sphere").unwrap();
    s.meshes[sphere].1.iter_mut().for_each(|p| p.uv1 = None);
    let p = write_scene(&s, dir, "mixed.gltf");
    (s, p)
}

#[test]
fn mixed_input_keeps_authored_uvs_and_density_overflow_makes_more_atlases() {
    // The demo with the sphere's TEXCOORD_1 removed: the authored meshes keep atlas 0
    // exactly (identity scale_offset; the second short-box instance's copy may need a
    // page of its own at 128²), the sphere goes to a generated atlas after them.
    let d = tempfile::tempdir().unwrap();
    let (mut s, p) = demo_without_sphere_uv1(d.path());
    let b = bake_ok(
        &p,
        &d.path().join("m"),
        &["--resolution", "128", "--samples", "1", "--atlas-picture"],
    );
    let n = b.atlases.len();
    assert!(n >= 2);
    assert_eq!(b.node("room").unwrap().scale_offset, [1.0, 1.0, 0.0, 0.0]);
    assert_eq!(b.node("room").unwrap().atlas, 0);
    assert_eq!(
        b.node("sphere").unwrap().atlas,
        n - 1,
        "generated atlases follow the authored ones"
    );
    assert!(b.nodes.iter().filter(|x| x.name != "sphere").all(|x| x.atlas < n - 1));
    for i in 0..n {
        assert!(
            d.path().join(format!("m/atlas-{i}.png")).exists(),
            "--atlas-picture {i}"
        );
    }
    validate(&d.path().join("m/mixed.gltf"));

    // Twelve separate 1 m boxes at 50 texels per metre: each mesh's layout fits one
    // 256² atlas, all twelve do not, so they spread over several atlases of at most
    // --max-resolution, every chart at the requested density (within 5 %: whole-
    // texel snapping).
    let mut boxes = Scene::default();
    let m = boxes.material("white", [0.7; 3], [0.0; 3]);
    for i in 0..12 {
        let mut bx = Prim {
            material: m,
            ..Default::default()
        };
        bx.cuboid(Vec3::ZERO, Vec3::splat(0.5), false);
        let mesh = boxes.mesh(&format!("box{i}"), vec![bx]);
        boxes.node(&format!("box{i}"), mesh, Vec3::new(2.0 * i as f32, 0.5, 0.0));
    }
    let p = write_scene(&boxes, d.path(), "boxes.gltf");
    let b = bake_ok(
        &p,
        &d.path().join("dense"),
        &[
            "--texel-density",
            "50",
            "--max-resolution",
            "256",
            "--samples",
            "1",
            "--sky",
            "1,1,1",
        ],
    );
    assert!(b.atlases.len() >= 3, "{} atlases", b.atlases.len());
    assert!(b.atlases.iter().all(|a| a.width <= 256 && a.height <= 256));
    let q = &b.manifest["layout"];
    for key in ["density_min", "density_max"] {
        assert!((q[key].as_f64().unwrap() / 50.0 - 1.0).abs() < 0.05, "{q:#}");
    }
    assert_eq!(q["overlaps"], 0);
    // A mesh whose layout cannot fit one atlas at that density: a clear error, no output.
    strip_uv1(&mut s);
    let p = write_scene(&s, d.path(), "room.gltf");
    let o = bake(
        &p,
        &d.path().join("toolarge"),
        &["--texel-density", "50", "--max-resolution", "256"],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("raise --max-resolution"), "{err}");
    // Named: the mesh that does not fit on its own.
    assert!(
        err.contains("': its light-map layout does not fit one 256² atlas"),
        "{err}"
    );
    assert!(err.contains("mesh "), "{err}");
    assert!(!d.path().join("toolarge").exists());
}

#[test]
fn a_mesh_whose_charts_and_padding_outgrow_the_atlas_is_a_clear_error() {
    // 64 separate cubes in one mesh: at least 64 charts, each padded by 2
    // texels on every side at any density, so at least 64·5² = 1600 texels,
    // more than a 32² atlas (1024) holds. Automatic density cannot help: the
    // error says what can, and nothing is written.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let mut cubes = Prim {
        material: m,
        ..Default::default()
    };
    for k in 0..64 {
        let c = Vec3::new((k % 8) as f32, 0.5, (k / 8) as f32);
        cubes.cuboid(c, Vec3::splat(0.2), false);
    }
    let mesh = s.mesh("cubes", vec![cubes]);
    s.node("cubes", mesh, Vec3::ZERO);
    let p = write_scene(&s, d.path(), "cubes.gltf");
    let out = d.path().join("out");
    let o = bake(&p, &out, &["--resolution", "32", "--padding", "2", "--samples", "1"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("raise --resolution or lower --padding"), "{err}");
    // It names the mesh, not only the flags (uvunwrap's error names neither).
    assert!(
        err.contains("mesh 0 'cubes': its light-map charts need at least"),
        "{err}"
    );
    assert!(!out.exists());
    // With room for them it bakes.
    bake_ok(&p, &out, &["--resolution", "256", "--padding", "2", "--samples", "1"]);
}

#[test]
fn a_partly_authored_mesh_keeps_its_authored_islands() {
    // One mesh, two primitives: a 1×1 quad whose authored TEXCOORD_1 is a 2:1
    // rectangle, and a box without TEXCOORD_1. Each node's light map lives in one
    // atlas, so the mesh is laid out as a whole, but the quad's island keeps its
    // shape (aspect 2 within 1 %: uniform scale, maybe a 90° turn); a fresh
    // conformal unwrap would make it square.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let quad = authored_quad(m, Vec3::ZERO, 0.5, Vec2::new(0.1, 0.1), Vec2::new(0.5, 0.3));
    let mut bx = Prim {
        material: m,
        ..Default::default()
    };
    bx.cuboid(Vec3::new(0.0, 0.5, 0.0), Vec3::splat(0.2), false);
    let mesh = s.mesh("mixed", vec![quad, bx]);
    s.node("mixed", mesh, Vec3::ZERO);
    let p = write_scene(&s, d.path(), "mixed.gltf");
    let out = d.path().join("out");
    bake_ok(&p, &out, &["--resolution", "128", "--samples", "1", "--sky", "1,1,1"]);
    let back = kiln_scene::load(&out.join("mixed.gltf")).unwrap();
    let uv = back.meshes[0].primitives[0].uv1.as_ref().unwrap();
    let (lo, hi) = uv.iter().fold(
        (glam::Vec2::splat(f32::MAX), glam::Vec2::splat(f32::MIN)),
        |(a, b), u| (a.min(*u), b.max(*u)),
    );
    let e = hi - lo;
    let aspect = e.x.max(e.y) / e.x.min(e.y);
    assert!((aspect - 2.0).abs() < 0.02, "authored island aspect {aspect}");
    assert!(back.meshes[0].primitives[1].uv1.is_some());
    validate(&out.join("mixed.gltf"));
}

#[test]
fn authored_layouts_too_large_to_move_are_repacked_not_rejected() {
    // Two different meshes whose authored TEXCOORD_1 each fill [0, 1]: the first keeps
    // atlas 0; the second collides and cannot move whole, so its islands are
    // repacked by the unwrapper into a generated atlas, with a warning.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let full = |c: Vec3| authored_quad(m, c, 0.5, Vec2::ZERO, Vec2::ONE);
    let (a, b) = (s.mesh("a", vec![full(Vec3::ZERO)]), s.mesh("b", vec![full(Vec3::ZERO)]));
    s.node("a", a, Vec3::ZERO);
    s.node("b", b, Vec3::new(2.0, 0.0, 0.0));
    let p = write_scene(&s, d.path(), "full.gltf");
    let bake = bake_ok(
        &p,
        &d.path().join("out"),
        &["--resolution", "64", "--samples", "1", "--sky", "1,1,1"],
    );
    assert_eq!(bake.node("a").unwrap().atlas, 0);
    assert_eq!(bake.node("a").unwrap().scale_offset, [1.0, 1.0, 0.0, 0.0]);
    assert_eq!(bake.node("b").unwrap().atlas, 1);
    assert!(
        bake.manifest["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("repacked"))
    );
    assert_eq!(bake.manifest["layout"]["overlaps"], 0);
    // Both got their texels, all lit by the sky (E/π = 1).
    for n in ["a", "b"] {
        let lm = &bake.atlases[bake.node(n).unwrap().atlas];
        let valid: Vec<_> = lm.texels.iter().filter(|t| t[3] == 1.0).collect();
        assert!(
            valid.len() > 500 && valid.iter().all(|t| (t[0] - 1.0).abs() < 1e-5),
            "{n}: {} texels",
            valid.len()
        );
    }
}

#[test]
fn generated_charts_in_a_mixed_scene_match_the_authored_density() {
    // The demo with the sphere's TEXCOORD_1 removed (a mesh without light-map UVs
    // next to authored ones, like a lamp exported without UV2): the sphere's
    // generated charts get the authored layouts' texels per unit instead of filling
    // an atlas of their own. Measured at 128²: before this rule the sphere filled
    // its own atlas and the layout's density spread (max/min texels per unit) grew
    // with it; now the spread is the authored layout's own (bound: 2 % above it)
    // and the sphere holds under a tenth of the bake's texels.
    let d = tempfile::tempdir().unwrap();
    let (_, p) = demo_without_sphere_uv1(d.path());
    let b = bake_ok(&p, &d.path().join("m"), &["--resolution", "128", "--samples", "1"]);
    let q = &b.manifest["layout"];
    let spread = q["density_spread"].as_f64().unwrap();
    // The authored demo alone: its own charts already spread 1.25 (whole-texel
    // shelf packing of small charts); the generated sphere must not widen that.
    let mut all = kiln_fixtures::demo_room();
    all.pack(128, 2);
    let pa = write_scene(&all, d.path(), "authored.gltf");
    let a = bake_ok(&pa, &d.path().join("a"), &["--resolution", "128", "--samples", "1"]);
    let authored = a.manifest["layout"]["density_spread"].as_f64().unwrap();
    assert!(
        spread <= authored * 1.02,
        "density spread {spread} (authored alone {authored}): {q:#}"
    );
    let sphere_atlas = b.node("sphere").unwrap().atlas;
    let covered = |a: usize| b.manifest["atlases"][a]["covered_texels"].as_u64().unwrap();
    let total: u64 = (0..b.atlases.len()).map(covered).sum();
    assert!(
        covered(sphere_atlas) * 10 < total,
        "the sphere has {} of {total} texels",
        covered(sphere_atlas)
    );
    let w = b.manifest["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .any(|w| w.as_str().unwrap().contains("the authored layouts' density")),
        "{w:?}"
    );
    // Its atlas is halved while its charts fit, not a full 128² page of gutter.
    let side = b.atlases[sphere_atlas].width;
    assert!(side <= 64, "sphere atlas {side}²");
    // An explicit --texel-density still wins (its atlas is halved too: at the
    // default 4096 --max-resolution this bake once rasterized and dilated 16M
    // texels of gutter).
    let b = bake_ok(
        &p,
        &d.path().join("t"),
        &["--resolution", "128", "--samples", "1", "--texel-density", "3"],
    );
    let w = b.manifest["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .all(|w| !w.as_str().unwrap().contains("authored layouts' density"))
    );
    assert!(
        b.atlases.last().unwrap().width <= 64,
        "{}²",
        b.atlases.last().unwrap().width
    );
}

/// A square prop of side `prop` whose authored TEXCOORD_1 fills [0, 1] (its own
/// layout, as a prop exported alone has) beside a square floor of side `floor`
/// without TEXCOORD_1.
fn prop_and_floor(dir: &Path, prop: f32, floor: f32) -> PathBuf {
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let quad = authored_quad(m, Vec3::new(0.0, 0.5, 0.0), prop / 2.0, Vec2::ZERO, Vec2::ONE);
    let mut f = Prim {
        material: m,
        ..Default::default()
    };
    f.quad(Vec3::ZERO, Vec3::X * (floor / 2.0), Vec3::NEG_Z * (floor / 2.0));
    let (a, b) = (s.mesh("prop", vec![quad]), s.mesh("floor", vec![f]));
    s.node("prop", a, Vec3::new(floor, 0.0, 0.0));
    s.node("floor", b, Vec3::ZERO);
    write_scene(&s, dir, &format!("prop{prop}-floor{floor}.gltf"))
}

#[test]
fn authored_layouts_whose_density_the_rest_cannot_afford_are_repacked_with_it() {
    // A 4×4 prop with its own 0–1 layout (32 texels per unit at 128²) beside a
    // 60×60 floor without TEXCOORD_1, like the PICA PICA diorama's three pins
    // among 161 unwrapped meshes: the prop holds 0.44 % of the area, and
    // matching its density would give the floor 3.7·10⁶ texels (225 atlases of
    // 128²). Before this rule the floor fell back to filling one atlas, about
    // 10× below the prop (density spread 10.4 with a 40×40 floor), and a larger
    // floor was an error (more texels than one bake holds). Now both are
    // repacked at one density, in one atlas, and the summary says why: measured
    // spread 1.00; the bound, 1.25, leaves room for the whole-texel rounding of
    // small charts. Sky 1: every valid texel reads E/π = 1.
    let d = tempfile::tempdir().unwrap();
    let p = prop_and_floor(d.path(), 4.0, 60.0);
    let args = ["--resolution", "128", "--samples", "1", "--sky", "1,1,1"];
    let bake = bake_ok(&p, &d.path().join("out"), &args);
    let q = &bake.manifest["layout"];
    let spread = q["density_spread"].as_f64().unwrap();
    assert!(spread <= 1.25, "density spread {spread}: {q:#}");
    assert_eq!(bake.atlases.len(), 1, "{q:#}");
    let warned = |b: &kiln_runtime::Bake, what: &str| {
        b.manifest["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains(what))
    };
    let repacked = "every light-mapped mesh was repacked at one density";
    assert!(warned(&bake, repacked), "{}", bake.manifest["warnings"]);
    let lm = &bake.atlases[0];
    let valid: Vec<_> = lm.texels.iter().filter(|t| t[3] == 1.0).collect();
    assert!(
        valid.len() > 1000 && valid.iter().all(|t| (t[0] - 1.0).abs() < 1e-5),
        "{} valid texels",
        valid.len()
    );
    // An explicit --texel-density keeps the authored layout in place: the prop
    // stays in atlas 0 with the identity scale_offset.
    let kept = bake_ok(
        &p,
        &d.path().join("t"),
        &["--resolution", "128", "--samples", "1", "--texel-density", "2"],
    );
    let prop = kept.node("prop").unwrap();
    assert_eq!((prop.atlas, prop.scale_offset), (0, [1.0, 1.0, 0.0, 0.0]));
    // So does a prop of 8×8, 1.7 % of the area (over kiln_bake's
    // MAX_OUTLIER_SHARE, 1 %): a level's own layout, not an outlier. The floor
    // then cannot match its 16 texels per unit in one 128² atlas and fills one.
    let p = prop_and_floor(d.path(), 8.0, 60.0);
    let level = bake_ok(&p, &d.path().join("level"), &args);
    let prop = level.node("prop").unwrap();
    assert_eq!((prop.atlas, prop.scale_offset), (0, [1.0, 1.0, 0.0, 0.0]));
    assert!(!warned(&level, repacked), "{}", level.manifest["warnings"]);
    assert!(warned(
        &level,
        "cannot match the authored layouts' 16.00 texels per unit"
    ));
}

#[test]
fn obj_textures_are_carried_into_the_output_gltf() {
    // An OBJ quad with map_Kd and map_Ke textures: the written glTF embeds those
    // images as the material's baseColorTexture and emissiveTexture (it used to
    // keep the factors alone), passes the validator, and reads back with the
    // same texels. The MTL gives map_Ke without Ke: the emission is the map's.
    let d = tempfile::tempdir().unwrap();
    let tex = image::RgbImage::from_fn(8, 4, |x, y| image::Rgb([(x * 30) as u8, (y * 60) as u8, 200]));
    tex.save(d.path().join("checker.png")).unwrap();
    let glow = image::RgbImage::from_fn(4, 4, |x, _| image::Rgb([(x * 80) as u8, 0, 40]));
    glow.save(d.path().join("glow.png")).unwrap();
    std::fs::write(
        d.path().join("quad.mtl"),
        "newmtl checker\nKd 1 1 1\nmap_Kd checker.png\nmap_Ke glow.png\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("quad.obj"),
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 1 0\n\
         usemtl checker\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n",
    )
    .unwrap();
    let obj = d.path().join("quad.obj");
    let before = kiln_scene::load(&obj).unwrap();
    let out = d.path().join("out.gltf");
    let (stdout, after) = unwrapped(&obj, &out);
    assert!(!stdout.contains("not carried"));
    let m = after.material(&after.meshes[0].primitives[0]);
    let t = m
        .base_color_texture
        .expect("the map_Kd texture is the baseColorTexture");
    let (a, b) = (&before.textures[0], &after.textures[t.texture]);
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert!(a.texels().eq(b.texels()), "the same image, byte for byte");
    let src = before.material(&before.meshes[0].primitives[0]);
    assert_eq!(src.emissive, Vec3::ONE, "map_Ke alone emits the map");
    let e = m.emissive_texture.expect("the map_Ke texture is the emissiveTexture");
    assert_eq!(m.emissive, Vec3::ONE);
    let (a, b) = (
        &before.textures[src.emissive_texture.unwrap().texture],
        &after.textures[e.texture],
    );
    assert_eq!((a.width, a.height), (4, 4));
    assert!(a.texels().eq(b.texels()), "the same emission image");
}

#[test]
fn sparse_accessors_on_meshes_that_need_generated_uvs_are_rewritten() {
    // POSITION of a mesh without TEXCOORD_1 made sparse (one corner moved by the
    // sparse substitution): the unwrap re-indexes it densely, with the moved
    // corner, instead of refusing sparse accessors.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.8; 3], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    strip_uv1(&mut s);
    let path = write_scene(&s, d.path(), "sparse.gltf");
    let mut root: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let bin_path = d.path().join(root["buffers"][0]["uri"].as_str().unwrap());
    let mut bin = std::fs::read(&bin_path).unwrap();
    let moved = [0.25f32, 0.5, -0.75];
    let views = root["bufferViews"].as_array().unwrap().len();
    let push = |bin: &mut Vec<u8>, bytes: &[u8]| {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let at = bin.len();
        bin.extend_from_slice(bytes);
        serde_json::json!({"buffer": 0, "byteOffset": at, "byteLength": bytes.len()})
    };
    let vi = push(&mut bin, &0u32.to_le_bytes());
    let vv = push(
        &mut bin,
        &moved.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>(),
    );
    root["bufferViews"].as_array_mut().unwrap().extend([vi, vv]);
    root["buffers"][0]["byteLength"] = serde_json::json!(bin.len());
    let pa = root["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
        .as_u64()
        .unwrap() as usize;
    root["accessors"][pa]["sparse"] = serde_json::json!({
        "count": 1,
        "indices": {"bufferView": views, "componentType": 5125},
        "values": {"bufferView": views + 1},
    });
    root["accessors"][pa]["min"] = serde_json::json!([-1.0, 0.0, -1.0]);
    root["accessors"][pa]["max"] = serde_json::json!([1.0, 0.5, 1.0]);
    std::fs::write(&path, serde_json::to_vec(&root).unwrap()).unwrap();
    std::fs::write(&bin_path, &bin).unwrap();
    let before = kiln_scene::load(&path).unwrap();
    assert!(
        before.meshes[0].primitives[0]
            .positions
            .contains(&Vec3::from_array(moved))
    );
    let out = d.path().join("out.gltf");
    let (_, after) = unwrapped(&path, &out);
    let p = &after.meshes[0].primitives[0];
    assert!(p.uv1.is_some() && p.positions.contains(&Vec3::from_array(moved)));
    assert!(
        p.positions
            .iter()
            .all(|q| before.meshes[0].primitives[0].positions.contains(q))
    );
}

#[test]
fn a_moved_authored_copy_keeps_the_padding_from_its_neighbours() {
    // One mesh drawn twice; its authored TEXCOORD_1 fills the left quarter of the
    // atlas (u 0.01..0.24, v 0.05..0.95). The first node keeps it; the second collides and is
    // moved by whole texels into the first free rectangle that also holds
    // --padding 2 around it: so no texel of the copy lies within 2 texels of the
    // original (with no padding the copy would sit in the very next column).
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.7; 3], [0.0; 3]);
    let q = authored_quad(m, Vec3::ZERO, 0.5, Vec2::new(0.01, 0.05), Vec2::new(0.24, 0.95));
    let mesh = s.mesh("quarter", vec![q]);
    s.node("a", mesh, Vec3::ZERO);
    s.node("b", mesh, Vec3::new(2.0, 0.0, 0.0));
    let p = write_scene(&s, d.path(), "quarter.gltf");
    let bake = bake_ok(
        &p,
        &d.path().join("out"),
        &[
            "--resolution",
            "128",
            "--padding",
            "2",
            "--samples",
            "1",
            "--sky",
            "1,1,1",
        ],
    );
    let (a, b) = (bake.node("a").unwrap().clone(), bake.node("b").unwrap().clone());
    assert_eq!(
        (a.atlas, a.scale_offset),
        (0, [1.0, 1.0, 0.0, 0.0]),
        "{}",
        bake.manifest["warnings"]
    );
    assert_eq!(b.atlas, 0, "the copy fits beside the original");
    let cover = |so| kiln_test_points(&s, mesh, so);
    let (ta, tb) = (cover(a.scale_offset), cover(b.scale_offset));
    let gap = tb
        .iter()
        .flat_map(|&(x, y)| ta.iter().map(move |&(u, v)| (x - u).abs().max((y - v).abs())))
        .min()
        .unwrap();
    assert!(gap > 2, "the copy is {gap} texels (Chebyshev) from the original");
    assert_eq!(bake.manifest["atlases"][0]["shared_texels"], 0);
}

/// Texels (x, y) of a 128² atlas that `mesh` covers at `so`.
fn kiln_test_points(s: &Scene, mesh: usize, so: [f32; 4]) -> Vec<(i64, i64)> {
    sample_points(s, mesh, glam::Mat4::IDENTITY, so, 128)
        .iter()
        .enumerate()
        .filter(|(_, c)| c.is_some())
        .map(|(i, _)| (i as i64 % 128, i as i64 / 128))
        .collect()
}

#[test]
fn mtl_map_options_are_read_and_not_taken_for_the_file_name() {
    // `map_Kd -clamp on -s 2 2 checker.png`: the file is checker.png (it used
    // to be looked up as "-clamp on -s 2 2 checker.png", not found, and the
    // colour used alone), its lookups clamp to the edge, and the scale it
    // cannot apply is named in a warning. `-bm` on a map changes nothing Kiln
    // reads and passes quietly.
    let d = tempfile::tempdir().unwrap();
    let tex = image::RgbImage::from_fn(4, 4, |x, _| image::Rgb([(x * 60) as u8, 0, 0]));
    tex.save(d.path().join("checker.png")).unwrap();
    std::fs::write(
        d.path().join("quad.mtl"),
        "newmtl a\nKd 1 1 1\nmap_Kd -clamp on -s 2 2 checker.png\n\
         newmtl b\nKd 1 1 1\nmap_Kd -bm 1 checker.png\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("quad.obj"),
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 1 0\n\
         usemtl a\nf 1/1/1 2/2/1 3/3/1\nusemtl b\nf 1/1/1 3/3/1 4/4/1\n",
    )
    .unwrap();
    let s = kiln_scene::load(&d.path().join("quad.obj")).unwrap();
    let tex_of = |name: &str| {
        let m = s.materials.iter().find(|m| m.name == name).unwrap();
        &s.textures[m.base_color_texture.expect("map_Kd read").texture]
    };
    let (a, b) = (tex_of("a"), tex_of("b"));
    assert_eq!((a.width, a.height), (4, 4));
    assert_eq!(
        (a.wrap_s, a.wrap_t),
        (kiln_scene::Wrap::ClampToEdge, kiln_scene::Wrap::ClampToEdge)
    );
    assert_eq!(
        (b.wrap_s, b.wrap_t),
        (kiln_scene::Wrap::Repeat, kiln_scene::Wrap::Repeat)
    );
    assert!(a.texels().eq(b.texels()), "one file, two wrap modes");
    assert_eq!(
        s.warnings,
        ["material 'a': map_Kd options -s 2 2 are not applied"],
        "{:?}",
        s.warnings
    );
    // Written as glTF, each keeps its wrap mode (a sampler each).
    let out = d.path().join("out.gltf");
    let (_, back) = unwrapped(&d.path().join("quad.obj"), &out);
    let wraps = |name: &str| {
        let m = back.materials.iter().find(|m| m.name == name).unwrap();
        let t = &back.textures[m.base_color_texture.expect("baseColorTexture").texture];
        (t.wrap_s, t.wrap_t)
    };
    assert_eq!(
        wraps("a"),
        (kiln_scene::Wrap::ClampToEdge, kiln_scene::Wrap::ClampToEdge)
    );
    assert_eq!(wraps("b"), (kiln_scene::Wrap::Repeat, kiln_scene::Wrap::Repeat));
}

#[test]
fn mtl_normal_maps_are_read_and_height_maps_named() {
    // `map_Bump -bm 0.5 n.png` with an RGB normal map (as Blender writes its
    // normal maps): the material's tangent-space normal map, linear (not
    // sRGB-decoded), scale 0.5, carried into the written glTF as its
    // normalTexture. `norm` wins over `map_Bump`. A grey `bump` image is a
    // height map: not read, and a warning says what to do with it.
    let d = tempfile::tempdir().unwrap();
    let normal = image::RgbImage::from_fn(4, 4, |x, y| image::Rgb([100 + x as u8 * 10, 128 + y as u8, 250]));
    normal.save(d.path().join("n.png")).unwrap();
    let other = image::RgbImage::from_pixel(2, 2, image::Rgb([128, 128, 255]));
    other.save(d.path().join("flat.png")).unwrap();
    let height = image::RgbImage::from_fn(4, 4, |x, _| image::Rgb([x as u8 * 60; 3]));
    height.save(d.path().join("h.png")).unwrap();
    std::fs::write(
        d.path().join("quad.mtl"),
        "newmtl a\nKd 1 1 1\nmap_Bump -bm 0.5 n.png\n\
         newmtl b\nKd 1 1 1\nbump h.png\n\
         newmtl c\nKd 1 1 1\nmap_Bump flat.png\nnorm n.png\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("quad.obj"),
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 1 0\n\
         usemtl a\nf 1/1/1 2/2/1 3/3/1\nusemtl b\nf 1/1/1 3/3/1 4/4/1\nusemtl c\nf 2/2/1 5/3/1 3/4/1\n",
    )
    .unwrap();
    let obj = d.path().join("quad.obj");
    let s = kiln_scene::load(&obj).unwrap();
    let mat = |s: &kiln_scene::Scene, name: &str| s.materials.iter().find(|m| m.name == name).unwrap().clone();
    let a = mat(&s, "a");
    let t = &s.textures[a.normal_texture.expect("map_Bump's normal map").texture];
    assert_eq!(a.normal_scale, 0.5);
    // Texel (1, 2): (110, 130, 250) / 255, as stored.
    let texel = t.texel(2 * 4 + 1);
    assert!(
        (texel.truncate() - Vec3::new(110.0, 130.0, 250.0) / 255.0).length() < 1e-6,
        "{texel}"
    );
    assert!(
        mat(&s, "b").normal_texture.is_none(),
        "a height map is not a normal map"
    );
    assert!(
        s.warnings
            .iter()
            .any(|w| w.contains("'b': map_Bump h.png is a height (bump) map")),
        "{:?}",
        s.warnings
    );
    let c = mat(&s, "c");
    assert_eq!(
        s.textures[c.normal_texture.unwrap().texture].name,
        "n.png",
        "norm over map_Bump"
    );
    // Written as glTF and read back: the same normal map and scale.
    let out = d.path().join("out.gltf");
    let (_, back) = unwrapped(&obj, &out);
    let a2 = mat(&back, "a");
    assert_eq!(a2.normal_scale, 0.5);
    assert!(
        back.textures[a2.normal_texture.expect("normalTexture").texture]
            .texels()
            .eq(t.texels())
    );
}
