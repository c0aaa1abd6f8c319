//! Mixed lighting in the baker (`extras.kiln.mode`, `--light-mode`, `--mixed`): a
//! mixed light's direct light leaves the light map exactly, its indirect light
//! stays, its visibility goes to the shadow mask; realtime lights are not baked.

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Light, Prim, Scene};
use std::path::Path;

/// A 4×4 plane (one chart) under a sun straight overhead of illuminance `e`,
/// and a floating 1×1 board at y = 0.6 over (−0.5..0.5)² casting its shadow; the
/// board is light-mapped or not and has albedo `board_albedo`. Black sky.
fn sun_and_board(mode: Option<&str>, e: f32, board_albedo: f32, board_lightmap: bool) -> (Scene, usize) {
    let mut s = Scene::default();
    let white = s.material("white", [0.5; 3], [0.0; 3]);
    let board_m = s.material("board", [board_albedo; 3], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, white);
    s.node("plane", mesh, Vec3::ZERO);
    let mut board = Prim {
        material: board_m,
        ..Default::default()
    };
    board.cuboid(Vec3::new(0.0, 0.6, 0.0), Vec3::new(0.5, 0.05, 0.5), false);
    let bm = s.mesh("board", vec![board]);
    let b = s.node("board", bm, Vec3::ZERO);
    if !board_lightmap {
        s.nodes[b].extras = Some(serde_json::json!({"kiln": {"lightmap": false}}));
    }
    let sun = s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: e,
        },
        Vec3::new(0.0, 5.0, 0.0),
        Vec3::NEG_Y,
    );
    if let Some(m) = mode {
        s.nodes[sun].extras = Some(serde_json::json!({"kiln": {"mode": m}}));
    }
    s.pack(64, 2);
    (s, mesh)
}

/// The shadow mask of atlas 0, RGBA8.
fn mask(dir: &Path) -> image::RgbaImage {
    image::open(dir.join("shadowmask-0.png"))
        .expect("shadowmask-0.png")
        .to_rgba8()
}

/// Per texel of the plane: Some(true) well inside the board's shadow, Some(false)
/// well outside it (1.5 texels of margin; the 4-unit plane spans so[0]·64
/// texels), None near its edge or off the plane.
fn in_shadow(scene: &Scene, mesh: usize, so: [f32; 4]) -> Vec<Option<bool>> {
    let pts = sample_points(scene, mesh, Mat4::IDENTITY, so, 64);
    let pitch = 4.0 / (so[0] * 64.0);
    let margin = 1.5 * pitch;
    pts.iter()
        .map(|p| {
            let (p, _) = (*p)?;
            let d = p.x.abs().max(p.z.abs());
            if d < 0.5 - margin {
                Some(true)
            } else if d > 0.5 + margin {
                Some(false)
            } else {
                None
            }
        })
        .collect()
}

#[test]
fn a_mixed_sun_leaves_the_light_map_and_its_visibility_goes_to_the_shadow_mask() {
    let dir = tempfile::tempdir().unwrap();
    // A black board bounces nothing: with the sun mixed the plane receives no
    // light at all in the bake.
    let (s, mesh) = sun_and_board(Some("mixed"), 3.0, 0.0, false);
    let scene = write_scene(&s, dir.path(), "scene.gltf");
    let args = ["--resolution", "64", "--samples", "32"];
    let bi = bake_ok(&scene, &dir.path().join("bi"), &args);
    let max = bi.atlases[0]
        .texels
        .iter()
        .map(|t| rgb(*t).max_element())
        .fold(0.0f32, f32::max);
    assert_eq!(max, 0.0, "baked-indirect: the mixed sun's direct light is absent");
    let mut a = args.to_vec();
    a.extend(["--mixed", "shadowmask"]);
    let sm_dir = dir.path().join("sm");
    let sm = bake_ok(&scene, &sm_dir, &a);
    assert_eq!(sm.manifest["shadowmask"]["channels"], serde_json::json!(["sun"]));
    // The sun is the scene's third node (plane, board, sun).
    let light = serde_json::json!([{"name": "sun", "node": 2, "mode": "mixed"}]);
    assert_eq!(sm.manifest["lights"], light);
    let gltf: serde_json::Value = serde_json::from_slice(&std::fs::read(sm_dir.join("scene.gltf")).unwrap()).unwrap();
    assert_eq!(
        gltf["extras"]["kiln_lightmaps"]["lights"], light,
        "what a runtime draws in real time"
    );
    assert_eq!(gltf["nodes"][2]["name"], "sun");
    let node = &gltf["nodes"];
    let plane_node = node.as_array().unwrap().iter().find(|n| n["name"] == "plane").unwrap();
    assert_eq!(
        plane_node["extras"]["kiln_lightmap"]["shadowmask"],
        serde_json::json!({"uri": "shadowmask-0.png", "channels": ["sun"]})
    );
    // The same light map; the mask is the sun's visibility, 1 or 0 away from the
    // shadow's edge; G, B and A (no light) are 255.
    assert_eq!(
        std::fs::read(sm_dir.join("lightmap-0.exr")).unwrap(),
        std::fs::read(dir.path().join("bi/lightmap-0.exr")).unwrap()
    );
    let m = mask(&sm_dir);
    let so = sm.node("plane").unwrap().scale_offset;
    let (mut lit, mut dark) = (0, 0);
    for (i, c) in in_shadow(&s, mesh, so).iter().enumerate() {
        let px = m.get_pixel(i as u32 % 64, i as u32 / 64).0;
        assert_eq!(&px[1..], &[255, 255, 255], "texel {i}: unused channels");
        match c {
            Some(true) => {
                assert_eq!(px[0], 0, "texel {i} lies in the board's shadow");
                dark += 1;
            }
            Some(false) => {
                assert_eq!(px[0], 255, "texel {i} sees the sun");
                lit += 1;
            }
            None => {}
        }
    }
    assert!(lit > 1000 && dark > 50, "{lit} lit and {dark} shadowed texels checked");
    // Baked (and not denoised, whose weights reach across the edge at ~1e-6),
    // the sun is back: E/π on the lit texels, 0 in the shadow.
    let (s, _) = sun_and_board(None, 3.0, 0.0, false);
    let scene = write_scene(&s, dir.path(), "baked.gltf");
    let mut a = args.to_vec();
    a.extend(["--denoise", "off"]);
    let baked = bake_ok(&scene, &dir.path().join("baked"), &a);
    for (i, c) in in_shadow(&s, mesh, so).iter().enumerate() {
        let v = rgb(baked.atlases[0].texels[i]).x;
        match c {
            Some(false) => assert!((v - 3.0 / std::f32::consts::PI).abs() < 1e-3, "texel {i}: {v}"),
            Some(true) => assert_eq!(v, 0.0, "texel {i}"),
            None => {}
        }
    }
}

#[test]
fn baked_indirect_plus_the_suns_masked_direct_light_is_the_baked_bake() {
    // A white, light-mapped board bounces the sun onto the plane (and the plane
    // onto the board): the mixed bake keeps that indirect light. Per texel,
    // baked − baked-indirect is the sun's direct E·cos/π times the texel's
    // visibility, which the shadow mask holds (same sample points, same paths).
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--resolution",
        "64",
        "--samples",
        "64",
        "--denoise",
        "off",
        "--mixed",
        "shadowmask",
    ];
    let (s, mesh) = sun_and_board(None, 3.0, 0.8, true);
    let baked = bake_ok(
        &write_scene(&s, dir.path(), "b.gltf"),
        &dir.path().join("baked"),
        &args[..6],
    );
    let (s_m, _) = sun_and_board(Some("mixed"), 3.0, 0.8, true);
    let mixed_dir = dir.path().join("mixed");
    let mixed = bake_ok(&write_scene(&s_m, dir.path(), "m.gltf"), &mixed_dir, &args);
    let m = mask(&mixed_dir);
    let so = baked.node("plane").unwrap().scale_offset;
    let pts = sample_points(&s, mesh, Mat4::IDENTITY, so, 64);
    let direct = 3.0 / std::f32::consts::PI;
    let (mut n, mut indirect) = (0, 0.0f64);
    for (i, p) in pts.iter().enumerate() {
        let (Some(_), b, x) = (p, baked.atlases[0].texels[i], mixed.atlases[0].texels[i]) else {
            continue;
        };
        if b[3] == 0.0 {
            continue;
        }
        let v = m.get_pixel(i as u32 % 64, i as u32 / 64).0[0] as f32 / 255.0;
        let diff = rgb(b).x - rgb(x).x;
        // The mask is quantised to 1/255; the running means round at ~1e-6.
        assert!(
            (diff - direct * v).abs() <= direct * 0.6 / 255.0 + 1e-4,
            "texel {i}: {diff} vs {}",
            direct * v
        );
        n += 1;
        indirect += rgb(x).x as f64;
    }
    assert!(n > 1500, "{n} texels");
    // The board's bounce is really there, in both.
    assert!(indirect / n as f64 > 0.01, "mean indirect {}", indirect / n as f64);
}

#[test]
fn realtime_lights_are_not_baked_and_modes_come_from_the_flag_or_the_node() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let args = ["--resolution", "64", "--samples", "16"];
    // A realtime sun is absent, bounces included: the same light map as a sun of
    // zero intensity (dropped before the bake).
    let (s, _) = sun_and_board(Some("realtime"), 3.0, 0.8, true);
    let rt = bake_ok(&write_scene(&s, d, "rt.gltf"), &d.join("rt"), &args);
    let (s0, _) = sun_and_board(None, 0.0, 0.8, true);
    bake_ok(&write_scene(&s0, d, "zero.gltf"), &d.join("zero"), &args);
    let exr = |b: &str| std::fs::read(d.join(b).join("lightmap-0.exr")).unwrap();
    assert_eq!(exr("rt"), exr("zero"));
    let skipped = &rt.manifest["skipped"]["lights"];
    assert_eq!(
        skipped[0]["reason"], "mode realtime: drawn by the runtime, not baked",
        "{skipped}"
    );
    // --light-mode overrides the node: baked by flag equals baked by default.
    let (s, _) = sun_and_board(Some("realtime"), 3.0, 0.8, true);
    let flagged = write_scene(&s, d, "flag.gltf");
    let mut a = args.to_vec();
    a.extend(["--light-mode", "sun=baked"]);
    bake_ok(&flagged, &d.join("flag-baked"), &a);
    let (s, _) = sun_and_board(None, 3.0, 0.8, true);
    bake_ok(&write_scene(&s, d, "plain.gltf"), &d.join("plain"), &args);
    assert_eq!(exr("flag-baked"), exr("plain"));
    // And the mixed mode by flag equals the mixed mode from extras.
    let mut a = args.to_vec();
    a.extend(["--light-mode", "sun=mixed"]);
    bake_ok(&write_scene(&s, d, "plain2.gltf"), &d.join("flag-mixed"), &a);
    let (s, _) = sun_and_board(Some("mixed"), 3.0, 0.8, true);
    bake_ok(&write_scene(&s, d, "extras.gltf"), &d.join("extras-mixed"), &args);
    assert_eq!(exr("flag-mixed"), exr("extras-mixed"));
    // Bad modes are clear errors.
    let fails = |scene: &Path, extra: &[&str], expect: &str| {
        let mut a = args.to_vec();
        a.extend(extra);
        let o = bake(scene, &d.join("bad"), &a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(expect), "'{err}' does not say '{expect}'");
        assert!(!d.join("bad").exists());
    };
    fails(
        &flagged,
        &["--light-mode", "moon=mixed"],
        "--light-mode 'moon': no KHR_lights_punctual light",
    );
    let (s, _) = sun_and_board(Some("sometimes"), 3.0, 0.8, true);
    let bad = write_scene(&s, d, "badmode.gltf");
    fails(
        &bad,
        &[],
        "extras.kiln.mode: must be \"baked\", \"mixed\" or \"realtime\"",
    );
    // Five mixed lights do not fit a four-channel mask.
    let (mut s, _) = sun_and_board(Some("mixed"), 3.0, 0.8, true);
    for k in 0..4 {
        let l = s.light(
            &format!("lamp{k}"),
            Light::Point {
                color: [1.0; 3],
                intensity: 1.0,
                range: None,
            },
            Vec3::new(k as f32, 1.0, 0.0),
            Vec3::NEG_Y,
        );
        s.nodes[l].extras = Some(serde_json::json!({"kiln": {"mode": "mixed"}}));
    }
    let five = write_scene(&s, d, "five.gltf");
    fails(
        &five,
        &["--mixed", "shadowmask"],
        "shadowmask holds at most 4 mixed lights",
    );
}

#[test]
fn kiln_check_reads_the_shadow_mask() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = sun_and_board(Some("mixed"), 3.0, 0.8, true);
    let scene = write_scene(&s, dir.path(), "scene.gltf");
    let out = dir.path().join("sm");
    bake_ok(
        &scene,
        &out,
        &["--resolution", "32", "--samples", "8", "--mixed", "shadowmask"],
    );
    let check = || kiln().arg("check").arg(&out).output().unwrap();
    let o = check();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    // A mask of the wrong size (written as the user might, hash and all) fails.
    let grey = image::GrayImage::new(16, 16);
    grey.save(out.join("shadowmask-0.png")).unwrap();
    let o = check();
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{said}");
    assert!(said.contains("not the atlas's 32×32 RGBA8"), "{said}");
}
