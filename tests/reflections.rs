//! Reflection probes (`--reflection-probe`, `extras.kiln.probe`) against known
//! answers: a sky of one colour per octant seen by every face texel, each MIP
//! level against a brute-force GGX integral, the KTX2 file through the `ktx2`
//! crate, a mirror sphere in the preview reflecting the sky behind the camera,
//! the GPU pass against the CPU reference on mirror and rough spheres, bad
//! input, `kiln check`, and bit-identical reruns.
//!
//! Tolerances: level 0 texels lie wholly inside one octant (even face sizes put
//! the octant borders on texel edges, and the sky map's on its texel edges), so
//! every ray of a texel returns the same colour and only RGBA16F rounding
//! (2⁻¹¹ relative) remains. The prefilter is a deterministic sum over
//! downsampled copies, measured within 0.3 % of the full sum
//! (kiln-bake's unit test): 1 % here. The preview is 8-bit sRGB: 2 % covers a
//! code step at these values plus the environment BRDF fit's ≤ 0.6 % at a
//! smooth metal seen head-on.

use crate::common::*;
use glam::{Mat4, Vec3, Vec4};
use kiln_runtime::camera::Camera;
use kiln_runtime::scene::{MaterialData, ReflectionData, SceneData};
use kiln_scene::cube;
use kiln_scene::reflection::{ggx_d, level_roughness};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The sky: one colour per octant, all below 1 (so an 8-bit preview holds it).
fn octant(d: Vec3) -> Vec3 {
    let s = |v: f32, hi: f32, lo: f32| if v >= 0.0 { hi } else { lo };
    Vec3::new(s(d.x, 0.9, 0.3), s(d.y, 0.8, 0.2), s(d.z, 0.7, 0.25))
}

/// An equirect EXR of [`octant`]: its texels' borders lie on the octants'.
fn octant_sky(dir: &Path) -> PathBuf {
    let (w, h) = (64u32, 32u32);
    let px: Vec<[f32; 4]> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            // docs/CONVENTIONS.md, "Sky": u = 0.5 + atan2(x, −z)/2π, v = acos(y)/π.
            let (u, v) = ((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
            let (phi, theta) = ((u - 0.5) * std::f32::consts::TAU, v * std::f32::consts::PI);
            let d = Vec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos());
            octant(d).extend(1.0).to_array()
        })
        .collect();
    let p = dir.join("octants.exr");
    kiln_bake::io::image::write_exr(&p, w, h, &px).unwrap();
    p
}

/// A 2 × 2 floor that casts nothing (every ray passes it) and a probe node at
/// its centre with `extras`.
fn open_scene(dir: &Path, probe: serde_json::Value) -> PathBuf {
    scene_with(dir, probe, false)
}

/// [`open_scene`], or with `solid` a floor that casts and a 0.4 block on it,
/// the probe node 0.2 above the floor.
fn scene_with(dir: &Path, probe: serde_json::Value, solid: bool) -> PathBuf {
    let mut s = kiln_fixtures::Scene::default();
    let grey = s.material("grey", [0.5; 3], [0.0; 3]);
    let m = plane(&mut s, 1.0, grey);
    let n = s.node("floor", m, Vec3::ZERO);
    if solid {
        let mut block = kiln_fixtures::Prim::default();
        block.cuboid(Vec3::ZERO, Vec3::splat(0.2), false);
        let b = s.mesh("block", vec![block]);
        s.node("block", b, Vec3::new(0.5, 0.2, 0.5));
    } else {
        s.nodes[n].extras = Some(json!({"kiln": {"cast_shadows": false}}));
    }
    s.nodes.push(kiln_fixtures::Node {
        name: "probe".into(),
        extras: Some(probe),
        translation: Vec3::new(0.0, if solid { 0.2 } else { 0.0 }, 0.0),
        ..Default::default()
    });
    s.pack(16, 2);
    write_scene(&s, dir, "open.gltf")
}

const BAKE: [&str; 4] = ["--resolution", "16", "--samples", "4"];

#[test]
fn an_octant_sky_fills_every_face_texel_and_each_level_is_its_ggx_filter() {
    let d = tempfile::tempdir().unwrap();
    let sky = octant_sky(d.path());
    let scene = open_scene(d.path(), json!({"kiln": {"probe": "reflection", "size": 32}}));
    let out = d.path().join("b");
    let mut args = BAKE.to_vec();
    args.extend([
        "--sky-map",
        sky.to_str().unwrap(),
        "--reflection-probe",
        "0.5,0,-0.25,16@-1,-1,-1,1,1,1",
    ]);
    bake_ok(&scene, &out, &args);
    let r = ReflectionData::load(&out.join("reflections.json")).expect("reflections.json loads");
    assert_eq!(r.file.probes.len(), 2, "the node's probe, then the flag's");
    assert_eq!((r.file.probes[0].name.as_str(), r.file.probes[0].size), ("probe", 32));
    assert_eq!((r.file.probes[1].name.as_str(), r.file.probes[1].size), ("probe0", 16));
    assert_eq!(
        r.file.probes[1].parallax_box,
        Some([[-1.0; 3], [1.0; 3]]),
        "the flag's box"
    );
    for (p, c) in r.file.probes.iter().zip(&r.cubes) {
        let size = p.size as usize;
        assert_eq!(c.levels.len(), p.levels as usize);
        // Level 0: each texel is the sky in its direction.
        for (i, t) in c.levels[0].iter().enumerate() {
            let (face, x, y) = (i / (size * size), i % size, (i / size) % size);
            // The texel of cube direction c holds the world's (c.x, c.y, −c.z).
            let want = octant(cube::cube_to_world(cube::texel_direction(face, x, y, size)));
            for k in 0..3 {
                assert!(
                    (t[k] - want[k]).abs() <= want[k] * 2f32.powi(-11) * 1.01,
                    "{}: face {face} ({x}, {y}): {t:?} vs {want}",
                    p.name
                );
            }
        }
        // Levels 1…: the GGX integral over level 0, brute force, on a few texels.
        for (m, level) in c.levels.iter().enumerate().skip(1) {
            let alpha = level_roughness(m as u32, p.levels).powi(2);
            let side = cube::level_size(size, m);
            for (face, x, y) in [
                (0, 0, 0),
                (1, side / 2, side / 2),
                (2, side - 1, 1),
                (5, side / 2 - 1, side - 1),
            ] {
                let n = cube::texel_direction(face, x, y, side);
                let (mut sum, mut wsum) = (glam::DVec3::ZERO, 0.0f64);
                for (i, t) in c.levels[0].iter().enumerate() {
                    let (f, sx, sy) = (i / (size * size), i % size, (i / size) % size);
                    let l = cube::texel_direction(f, sx, sy, size);
                    let cos = n.dot(l);
                    if cos > 0.0 {
                        let w = ggx_d(((1.0 + cos) * 0.5).sqrt(), alpha) as f64
                            * cos as f64
                            * cube::texel_solid_angle(sx, sy, size) as f64;
                        sum += Vec3::new(t[0], t[1], t[2]).as_dvec3() * w;
                        wsum += w;
                    }
                }
                let want = (sum / wsum).as_vec3();
                let got = Vec4::from_array(level[face * side * side + y * side + x]).truncate();
                let err = ((got - want) / want).abs().max_element();
                assert!(
                    err < 0.01,
                    "{} level {m} face {face} ({x}, {y}): {got} vs {want}",
                    p.name
                );
            }
        }
    }
    // The file as the ktx2 crate reads it: a cube map of RGBA16F with every level.
    let bytes = std::fs::read(out.join(&r.file.probes[0].uri)).unwrap();
    let k = ktx2::Reader::new(&bytes[..]).expect("the ktx2 crate parses it");
    let h = k.header();
    assert_eq!(h.format, Some(ktx2::Format::R16G16B16A16_SFLOAT));
    assert_eq!(
        (h.pixel_width, h.pixel_height, h.face_count, h.level_count),
        (32, 32, 6, 4)
    );
    assert_eq!(k.levels().count(), 4);
    // The glTF's root names the file; bake.json records it; kiln check reads it.
    let gltf: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("open.gltf")).unwrap()).unwrap();
    assert_eq!(
        gltf["extras"]["kiln_lightmaps"]["reflections"]["uri"],
        "reflections.json"
    );
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap();
    assert_eq!(manifest["reflections"]["count"], 2);
    assert!(out.join("reflection-0.png").exists(), "a picture of the probe");
    validate(&out.join("open.gltf"));
    let o = kiln().arg("check").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn reflection_probes_are_bit_identical_on_any_thread_count_and_kiln_check_finds_damage() {
    let d = tempfile::tempdir().unwrap();
    let sky = octant_sky(d.path());
    // A floor and a block that reflect: light-map reads, paths and the sky.
    let scene = scene_with(d.path(), json!({"kiln": {"probe": "reflection", "size": 16}}), true);
    let run = |threads: &str, out: &str| {
        let o = kiln()
            .env("RAYON_NUM_THREADS", threads)
            .args(["bake", "lightmap"])
            .arg(&scene)
            .arg("--out")
            .arg(d.path().join(out))
            .args(BAKE)
            .args([
                "--sky-map",
                sky.to_str().unwrap(),
                "--reflection-probe",
                "-0.5,0.3,0.4,16",
                "--reflection-samples",
                "8",
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(d.path().join(out).join("reflection-1.ktx2")).unwrap()
    };
    assert_eq!(run("1", "one"), run("2", "two"), "bit-identical on 1 and 2 threads");
    // A truncated cube map: kiln check names it and fails.
    let cube_path = d.path().join("two").join("reflection-1.ktx2");
    let bytes = std::fs::read(&cube_path).unwrap();
    std::fs::write(&cube_path, &bytes[..bytes.len() / 2]).unwrap();
    let o = kiln().arg("check").arg(d.path().join("two")).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{text}");
    assert!(text.contains("reflection-1.ktx2"), "{text}");
}

#[test]
fn bad_reflection_probes_are_clear_errors_and_nothing_is_written() {
    let d = tempfile::tempdir().unwrap();
    let plain = open_scene(d.path(), json!({"kiln": {}}));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--reflection-probe", "0,50,0"], "outside the scene's bounds"),
        (
            vec!["--reflection-probe", "0,0,0,0"],
            "--reflection-size must be 1..=2048",
        ),
        (
            vec!["--reflection-probe", "0,0,0", "--reflection-size", "4096"],
            "--reflection-size must be 1..=2048",
        ),
        (vec!["--reflection-probe", "nan,0,0"], "finite"),
        (vec!["--reflection-probe", "0,0"], "X,Y,Z"),
        (
            vec!["--reflection-probe", "0,0,0@1,1,1,0,2,2"],
            "must be finite, not empty, and hold it",
        ),
        (
            vec!["--reflection-probe", "0,0,0@-1,-1,-1,1,1"],
            "6 comma-separated numbers",
        ),
        (
            vec!["--reflection-probe", "0,0,0", "--reflection-samples", "0"],
            "--reflection-samples must be",
        ),
    ];
    for (i, (flags, says)) in cases.iter().enumerate() {
        let out = d.path().join(format!("out{i}"));
        let mut args = BAKE.to_vec();
        args.extend(flags);
        let o = bake(&plain, &out, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flags:?} must fail");
        assert!(err.contains(says), "{flags:?}: {err}");
        assert!(!out.exists(), "{flags:?}: nothing written");
    }
    // A node's bad size or box names the node.
    for (extras, says) in [
        (json!({"kiln": {"probe": "reflection", "size": 0}}), "size must be"),
        (
            json!({"kiln": {"probe": "reflection", "box": {"min": [1, 1, 1], "max": [0, 2, 2]}}}),
            "box.min",
        ),
        (json!({"kiln": {"probe": "mirror"}}), "must be \"reflection\""),
    ] {
        let e = tempfile::tempdir().unwrap();
        let scene = open_scene(e.path(), extras);
        let out = e.path().join("out");
        let o = bake(&scene, &out, &BAKE);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(says) && err.contains("'probe'"),
            "{err}"
        );
        assert!(!out.exists());
    }
}

/// A sphere of `material` at `c`, radius `r`, as a dynamic object's scene.
fn sphere_object(c: Vec3, r: f32, material: MaterialData) -> SceneData {
    let mut s = kiln_fixtures::Scene::default();
    s.material("m", [1.0; 3], [0.0; 3]);
    let mut p = kiln_fixtures::Prim::default();
    p.sphere(Vec3::ZERO, r, 64, 32);
    let mesh = s.mesh("sphere", vec![p]);
    s.node("sphere", mesh, Vec3::ZERO);
    let d = tempfile::tempdir().unwrap();
    let path = write_scene(&s, d.path(), "sphere.gltf");
    // (Through the importer: the runtime has no sphere builder of its own.)
    let loaded = kiln_scene::load(&path).unwrap();
    let mut data = SceneData::from_scene(&loaded, &[], Vec::new());
    data.materials = vec![material];
    for mesh in &mut data.meshes {
        mesh.material = Some(0);
    }
    let mut out = SceneData::default();
    out.add_dynamic(data, Mat4::from_translation(c));
    out
}

#[test]
fn a_mirror_sphere_in_the_preview_reflects_the_sky_behind_the_camera() {
    // The probe sees the octant sky (the floor casts nothing); a mirror sphere
    // (metallic 1, roughness 0, white) dropped in with --dynamic returns, at
    // the pixel of its centre, the sky in the direction of the camera.
    let d = tempfile::tempdir().unwrap();
    let sky = octant_sky(d.path());
    let scene = open_scene(d.path(), json!({"kiln": {"probe": "reflection", "size": 64}}));
    let out = d.path().join("b");
    let mut args = BAKE.to_vec();
    args.extend(["--sky-map", sky.to_str().unwrap()]);
    bake_ok(&scene, &out, &args);
    let mut s = kiln_fixtures::Scene::default();
    let chrome = s.material("chrome", [1.0; 3], [0.0; 3]);
    s.materials[chrome].metallic_roughness = Some([1.0, 0.0]);
    let mut p = kiln_fixtures::Prim::default();
    p.sphere(Vec3::ZERO, 0.3, 64, 32);
    let mesh = s.mesh("sphere", vec![p]);
    s.node("mirror", mesh, Vec3::ZERO);
    let ball = write_scene(&s, d.path(), "mirror.gltf");
    let centre = Vec3::new(0.0, 0.4, 0.0);
    for (camera, tag) in [
        (Vec3::new(1.2, 1.4, 1.6), "above"),
        (Vec3::new(-1.5, -0.6, -1.1), "below"),
    ] {
        let cam = centre + camera;
        let png = d.path().join(format!("mirror-{tag}.png"));
        let view = [
            &format!("{},{},{}", cam.x, cam.y, cam.z)[..],
            &format!("{},{},{}", centre.x, centre.y, centre.z)[..],
            "30",
            "161",
            "121",
            "0.05",
        ];
        let dynamic = format!("{}@{},{},{}", ball.display(), centre.x, centre.y, centre.z);
        kiln_preview_from(&out.join("open.gltf"), &png, &view, &["--dynamic", &dynamic]);
        std::fs::copy(&png, test_output_dir().join(format!("reflections-mirror-{tag}.png"))).unwrap();
        let img = rgba(&png);
        let px = img.get_pixel(80, 60);
        let got = Vec3::new(linear(px[0]), linear(px[1]), linear(px[2]));
        let want = octant(camera.normalize());
        assert!(
            ((got - want) / want).abs().max_element() < 0.02,
            "{tag}: centre pixel {got}, the sky towards the camera {want}"
        );
    }
}

#[test]
fn the_gpu_pass_matches_the_cpu_reference_on_mirror_and_rough_spheres() {
    // Specular light from a probe (octant sky, a box for parallax on one
    // sphere) on a mirror, a rough metal and a rough dielectric: the GPU's cube
    // sampling (face order, orientation, MIP selection) against
    // kiln_scene::cube and the reference's bilinear reads.
    let d = tempfile::tempdir().unwrap();
    let sky = octant_sky(d.path());
    let scene = open_scene(
        d.path(),
        json!({"kiln": {"probe": "reflection", "size": 64, "box": {"min": [-6, -6, -6], "max": [6, 6, 6]}}}),
    );
    let out = d.path().join("b");
    let mut args = BAKE.to_vec();
    args.extend(["--sky-map", sky.to_str().unwrap()]);
    bake_ok(&scene, &out, &args);
    let mut data = SceneData {
        reflections: Some(ReflectionData::load(&out.join("reflections.json")).unwrap()),
        ..Default::default()
    };
    let spheres = [
        (Vec3::new(-0.7, 0.4, 0.0), 1.0, 0.0, Vec4::ONE),
        (Vec3::new(0.0, 0.4, 0.0), 1.0, 0.45, Vec4::new(1.0, 0.8, 0.5, 1.0)),
        (Vec3::new(0.7, 0.4, 0.0), 0.0, 0.8, Vec4::new(0.2, 0.5, 0.9, 1.0)),
    ];
    for (c, metallic, roughness, base) in spheres {
        let material = MaterialData {
            base_color: base,
            metallic,
            roughness,
            ..Default::default()
        };
        let s = sphere_object(c, 0.3, material);
        data.add_dynamic(s, Mat4::IDENTITY);
    }
    let size = (240u32, 120u32);
    let camera = Camera::look_at(Vec3::new(0.2, 1.2, 2.2), Vec3::new(0.0, 0.4, 0.0), 0.6, 0.05, 50.0);
    let (gpu, cpu) = gpu_and_reference(&data, camera, size);
    let (mut n, mut sum, mut far) = (0usize, 0.0f64, 0usize);
    for (g, c) in gpu.iter().zip(&cpu) {
        if c[3] == 0.0 || g[3] == 0.0 {
            continue;
        }
        let (g, c) = (Vec3::new(g[0], g[1], g[2]), Vec3::new(c[0], c[1], c[2]));
        let rel = ((g - c).abs() / c.max(Vec3::splat(1e-3))).max_element();
        sum += rel as f64;
        n += 1;
        // Texels where an octant border crosses (a jump of ≥ 0.45 in a
        // channel) may land a pixel either side.
        far += (rel > 0.05) as usize;
    }
    let mean = sum / n as f64;
    let bright = cpu.iter().filter(|c| c[3] > 0.0 && c[0] + c[1] + c[2] > 0.3).count();
    eprintln!("{n} sphere pixels ({bright} bright): mean relative difference {mean:.5}, {far} beyond 5 %");
    // Not a match of two black pictures: the mirror and the rough metal reflect the sky.
    assert!(bright > 2000, "{bright} bright sphere pixels");
    assert!(n > 2000, "the spheres cover the picture ({n})");
    assert!(mean < 0.01, "mean relative difference {mean}");
    assert!(far * 50 < n, "{far} of {n} pixels beyond 5 %");
}
