//! Light probes (`--probes`) against known answers: an open plane under a
//! uniform sky, the white furnace, probes inside geometry, a sealed wall, the
//! runtime's probe lighting against the CPU reference, bad settings, and
//! bit-identical reruns.
//!
//! Tolerances: irradiance from SH L2 is exact for these lightings (a constant
//! plus a step across a plane has no band above 1 that the cosine kernel
//! keeps), so what remains is Monte Carlo noise of 4096 directions per probe
//! and the plane's finite size: the sky seen in the band below the horizon
//! that misses the plane, which L2 cannot hold sharply and smears into every
//! direction (a 3.4° band cost 1 % downwards; at 0.8° it is a quarter of that).

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_runtime::camera::Camera;
use kiln_runtime::offscreen::write_image;
use kiln_runtime::scene::{ProbeData, SceneData};
use kiln_scene::probes::sh_irradiance;
use std::f32::consts::PI;
use std::path::Path;

fn probes_of(dir: &Path) -> ProbeData {
    ProbeData::load(&dir.join("probes.json")).expect("probes.json loads")
}

#[test]
fn a_probe_over_an_open_plane_sees_the_sky_above_and_the_plane_below() {
    // Sky L = 1, an 80 × 80 plane of albedo ρ = 0.5, probes 0.5 above it:
    // E(up) = πL, E(down) = πρL, E(sideways) = π(1 + ρ)L/2.
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::Scene::default();
    let grey = s.material("grey", [0.5; 3], [0.0; 3]);
    let m = plane(&mut s, 40.0, grey);
    s.node("plane", m, Vec3::ZERO);
    s.pack(32, 2);
    let scene = write_scene(&s, d.path(), "plane.gltf");
    let args = ["--resolution", "32", "--samples", "4", "--sky", "1,1,1", "--probes"];
    let more = ["--probe-spacing", "1", "--probe-samples", "4096"];
    let all: Vec<&str> = args.iter().chain(&more).copied().collect();
    bake_ok(&scene, &d.path().join("b"), &all);
    let p = probes_of(&d.path().join("b"));
    assert_eq!(p.file.grid.counts, [80, 1, 80]);
    let mut worst = 0.0f32;
    let mut n = 0;
    for (i, probe) in p.file.probes.iter().enumerate() {
        let at = p.file.grid.position(i);
        assert!(probe.valid, "probe {i} at {at} lies in open space");
        assert!((at.y - 0.5).abs() < 1e-5, "half a spacing above the plane: {at}");
        if at.x.abs() > 1.5 || at.z.abs() > 1.5 {
            continue;
        }
        n += 1;
        // Sideways a cosine near 1 weighs that band: E gains ≈ 2δ(1 − ρ)L/E,
        // 0.6 % at δ = 0.8°: 1.5 %.
        for (normal, want, tol) in [
            (Vec3::Y, PI, 0.01),
            (Vec3::NEG_Y, PI * 0.5, 0.01),
            (Vec3::X, PI * 0.75, 0.015),
            (Vec3::NEG_Z, PI * 0.75, 0.015),
        ] {
            let e = sh_irradiance(&probe.sh, normal);
            let rel = (e - Vec3::splat(want)).abs().max_element() / want;
            if tol == 0.01 {
                worst = worst.max(rel);
            }
            assert!(rel < tol, "probe {i} at {at}, normal {normal}: {e} vs {want}");
        }
    }
    eprintln!("open plane: {n} central probes, worst relative error up and down {worst:.4}");
    assert_eq!(n, 16);
    // The same probes in Bevy's irradiance-volume layout, read with the ktx2
    // crate: (nx, 2ny, 3nz) texels; probe (x, 0, z) facing +Y at (x, 0, z + nz)
    // reads E(up)/π = L, facing −Y at (x, 1, z + nz) ρL, as Bevy's shader
    // indexes it; the Transform puts the unit cube over the probes' cells.
    let bytes = std::fs::read(d.path().join("b").join("probes-bevy.ktx2")).unwrap();
    let k = ktx2::Reader::new(&bytes[..]).expect("the ktx2 crate parses it");
    let h = k.header();
    assert_eq!((h.pixel_width, h.pixel_height, h.pixel_depth), (80, 2, 240));
    assert_eq!(h.format, Some(ktx2::Format::R16G16B16A16_SFLOAT));
    let vol = kiln_scene::ktx::read_rgba16f(&bytes, 1024).unwrap();
    let texel = |x: usize, y: usize, z: usize| vol.levels[0][(z * 2 + y) * 80 + x];
    for (x, z) in [(40, 40), (39, 41)] {
        let i = z * 80 + x;
        assert!(p.file.grid.position(i).x.abs() < 1.5, "a central probe");
        let (up, down) = (texel(x, 0, z + 80)[0], texel(x, 1, z + 80)[0]);
        assert!((up - 1.0).abs() < 0.01 && (down - 0.5).abs() < 0.01, "{up} {down}");
        let side = texel(x, 0, z)[1];
        assert!((side - 0.75).abs() < 0.015, "+X: {side}");
    }
    let (t, scale) = p.file.grid.bevy_transform();
    assert!(
        (scale - Vec3::new(80.0, 1.0, 80.0)).abs().max_element() < 1e-3,
        "{scale}"
    );
    assert!((t - Vec3::new(0.0, 0.5, 0.0)).abs().max_element() < 1e-3, "{t}");
}

#[test]
fn probes_in_the_white_furnace_read_the_geometric_series_in_every_direction() {
    // Emission Le and albedo ρ everywhere: incident radiance Le·Σ_{k=0..B} ρ^k
    // in every direction, so E(n)/π is that for every n. The mean over the
    // probes within 1 % (the light maps' bias bound is 0.5 %; this adds SH
    // truncation of nothing and Monte Carlo noise), every probe within 5 %.
    let d = tempfile::tempdir().unwrap();
    let (rho, le) = (0.5f32, 2.0f32);
    let (s, _) = kiln_fixtures::furnace(rho, le, 16);
    let scene = write_scene(&s, d.path(), "furnace.gltf");
    for bounces in [0u32, 3] {
        let out = d.path().join(format!("b{bounces}"));
        let b = bounces.to_string();
        let args = [
            "--resolution",
            "16",
            "--samples",
            "4",
            "--bounces",
            &b,
            "--probes",
            "--probe-spacing",
            "0.5",
        ];
        bake_ok(&scene, &out, &args);
        let p = probes_of(&out);
        let want = le * (0..=bounces).map(|k| rho.powi(k as i32)).sum::<f32>();
        let dirs = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
        let (mut sum, mut count) = (0.0f32, 0);
        for (i, probe) in p.file.probes.iter().enumerate() {
            assert!(probe.valid, "probe {i} inside the furnace is in open space");
            for n in dirs {
                let v = sh_irradiance(&probe.sh, n).x / PI;
                assert!(
                    (v - want).abs() < 0.05 * want,
                    "B={bounces} probe {i} normal {n}: {v} vs {want}"
                );
                sum += v;
                count += 1;
            }
        }
        let mean = sum / count as f32;
        eprintln!("furnace B={bounces}: {count} readings, mean {mean:.4} vs {want:.4}");
        assert_eq!(p.file.probes.len(), 64);
        assert!((mean - want).abs() < 0.01 * want, "B={bounces}: mean {mean} vs {want}");
    }
}

#[test]
fn probes_inside_geometry_are_flagged_and_counted() {
    // A solid 2 × 2 × 2 cube (outward faces) on a plane: probes inside it see
    // only back faces, probes well outside none.
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::Scene::default();
    let grey = s.material("grey", [0.5; 3], [0.0; 3]);
    let m = plane(&mut s, 4.0, grey);
    s.node("plane", m, Vec3::ZERO);
    let mut cube = kiln_fixtures::Prim {
        material: grey,
        ..Default::default()
    };
    cube.cuboid(Vec3::new(0.0, 1.0, 0.0), Vec3::ONE, false);
    let cm = s.mesh("cube", vec![cube]);
    s.node("cube", cm, Vec3::ZERO);
    s.pack(64, 2);
    let scene = write_scene(&s, d.path(), "cube.gltf");
    let out = d.path().join("b");
    let args = [
        "--resolution",
        "64",
        "--samples",
        "4",
        "--sky",
        "1,1,1",
        "--probes",
        "--probe-spacing",
        "0.5",
    ];
    bake_ok(&scene, &out, &args);
    let p = probes_of(&out);
    let (mut inside, mut outside) = (0, 0);
    for (i, probe) in p.file.probes.iter().enumerate() {
        let at = p.file.grid.position(i);
        let depth = 1.0 - (at - Vec3::new(0.0, 1.0, 0.0)).abs().max_element();
        if depth > 0.05 {
            assert!(!probe.valid, "probe {i} at {at} is inside the cube");
            inside += 1;
        } else if depth < -0.3 {
            assert!(probe.valid, "probe {i} at {at} is outside the cube");
            outside += 1;
        }
    }
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap();
    let invalid = p.file.probes.iter().filter(|p| !p.valid).count();
    eprintln!("cube: {inside} probes inside, {outside} outside, {invalid} flagged");
    assert!(inside >= 8 && outside > 50);
    assert_eq!(manifest["probes"]["invalid"], invalid);
    assert_eq!(p.file.invalid as usize, invalid);
}

/// Two sealed rooms side by side, a 0.1 thick wall between them (x ∈ [0, 0.1]):
/// the left one a white furnace (every wall emits Le = 2, albedo 0.5), the
/// right one grey walls, no emission.
fn two_rooms() -> kiln_fixtures::Scene {
    let mut s = kiln_fixtures::Scene::default();
    let lit = s.material("lit", [0.5; 3], [2.0; 3]);
    let dark = s.material("dark", [0.5; 3], [0.0; 3]);
    for (name, m, x) in [("lit room", lit, -1.0f32), ("dark room", dark, 1.1)] {
        let mut p = kiln_fixtures::Prim {
            material: m,
            ..Default::default()
        };
        p.cuboid(Vec3::new(x, 1.0, 0.0), Vec3::ONE, true);
        let mesh = s.mesh(name, vec![p]);
        s.node(name, mesh, Vec3::ZERO);
    }
    s.pack(64, 2);
    s
}

/// The baked two rooms with a small dynamic box at `at`, seen from `camera`
/// looking at it: (GPU picture, reference picture, pixels on the box).
fn box_in_rooms(gltf: &Path, at: Vec3, camera: Vec3) -> (Vec<[f32; 4]>, Vec<[f32; 4]>, Vec<usize>) {
    let mut data = SceneData::load_baked(gltf).unwrap();
    let cube = SceneData::box_object(Vec3::splat(0.1));
    data.add_dynamic(cube, Mat4::from_translation(at));
    let size = (96, 72);
    let (gpu, cpu) = gpu_and_reference(&data, Camera::look_at(camera, at, 0.6, 0.01, 10.0), size);
    // The box fills the centre of the view (15 px across from 1.6 away).
    let on_box = (0..cpu.len())
        .filter(|&k| (44..52).contains(&(k % 96)) && (32..40).contains(&(k / 96)))
        .collect();
    (gpu, cpu, on_box)
}

#[test]
fn a_dynamic_box_beside_a_sealed_wall_gets_no_light_through_it() {
    // The box sits 0.05 from the wall; the probe cell around it spans the
    // wall, so plain trilinear weights would give it about half the lit room's
    // light. The probes' hit-distance moments see the wall: on the dark side
    // the box reads under 1 % of what the same box reads in the lit room.
    let d = tempfile::tempdir().unwrap();
    let scene = write_scene(&two_rooms(), d.path(), "rooms.gltf");
    let out = d.path().join("b");
    let args = [
        "--resolution",
        "64",
        "--samples",
        "16",
        "--bounces",
        "2",
        "--probes",
        "--probe-spacing",
        "0.5",
    ];
    bake_ok(&scene, &out, &args);
    let gltf = out.join("rooms.gltf");
    let p = probes_of(&out);
    // The probes themselves: the dark room's hold nothing, the lit room's the series.
    for (i, probe) in p.file.probes.iter().enumerate() {
        let at = p.file.grid.position(i);
        let e = sh_irradiance(&probe.sh, Vec3::Y).max_element() / PI;
        if at.x > 0.0 {
            // In the dark room, or beyond its far wall (outside, invalid): black.
            assert!(e.abs() < 1e-6, "dark-room probe {i} at {at}: {e}");
        } else {
            assert!((e - 3.5).abs() < 0.2, "lit-room probe {i} at {at}: {e}");
        }
    }
    let (lit_gpu, lit_cpu, lit_px) = box_in_rooms(&gltf, Vec3::new(-0.15, 1.0, 0.0), Vec3::new(-1.8, 1.2, 0.5));
    let (dark_gpu, dark_cpu, dark_px) = box_in_rooms(&gltf, Vec3::new(0.25, 1.0, 0.0), Vec3::new(1.8, 1.2, 0.5));
    write_image(&test_output_dir().join("probes-lit-room.png"), 96, 72, &lit_gpu).unwrap();
    write_image(&test_output_dir().join("probes-dark-room.png"), 96, 72, &dark_gpu).unwrap();
    let mean = |img: &[[f32; 4]], px: &[usize]| px.iter().map(|&k| img[k][1]).sum::<f32>() / px.len().max(1) as f32;
    let (lit, dark) = (mean(&lit_gpu, &lit_px), mean(&dark_gpu, &dark_px));
    let (lit_ref, dark_ref) = (mean(&lit_cpu, &lit_px), mean(&dark_cpu, &dark_px));
    eprintln!(
        "sealed wall: box in the lit room {lit:.4} (reference {lit_ref:.4}), beside the wall in the dark room {dark:.5} (reference {dark_ref:.5}), {} and {} px",
        lit_px.len(),
        dark_px.len()
    );
    assert_eq!((lit_px.len(), dark_px.len()), (64, 64));
    assert!(lit > 0.5, "the box in the lit room is lit: {lit}");
    assert!(
        (lit - lit_ref).abs() < 0.01 * lit_ref,
        "GPU {lit} vs reference {lit_ref}"
    );
    // Without the visibility moments (every texel open space) the same point
    // takes the lit room's probes at their trilinear weight: the leak the
    // moments stop, measured.
    let mut blind = p.clone();
    let open = [blind.file.max_distance, blind.file.max_distance.powi(2)];
    blind.visibility.iter_mut().for_each(|m| *m = open);
    let face = Vec3::new(0.15, 1.0, 0.0);
    let (with, without) = (p.irradiance(face, Vec3::NEG_X).y, blind.irradiance(face, Vec3::NEG_X).y);
    eprintln!("the box's face towards the wall: E/π {with:.5} with the moments, {without:.4} without");
    assert!(without > 0.2 * lit, "without visibility the wall leaks ({without})");
    assert!(with < 0.01 * lit, "with it, nothing: {with}");
    assert!(dark < 0.01 * lit, "no leak: {dark} against {lit}");
    assert!(dark_ref < 0.01 * lit_ref, "no leak in the reference either: {dark_ref}");
}

#[test]
fn the_runtime_lights_a_dynamic_object_from_the_probes_as_the_reference_does() {
    // The demo baked with probes, a box dropped into it: GPU against the CPU
    // reference's ProbeData::irradiance on the box's pixels 2 px from any
    // silhouette (no pixel within 2 px 10 % apart; the probe light varies
    // smoothly across a face, by a few % per pixel here).
    let d = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    let out = d.path().join("b");
    bake_ok(
        &demo,
        &out,
        &[
            "--resolution",
            "64",
            "--samples",
            "16",
            "--probes",
            "--probe-samples",
            "256",
        ],
    );
    let mut data = SceneData::load_baked(&out.join("demo.gltf")).unwrap();
    let probes = data.probes.clone().expect("the bake has probes");
    let cube = SceneData::box_object(Vec3::splat(0.3));
    let placed = data.add_dynamic(cube, Mat4::from_translation(Vec3::new(0.2, 0.8, 0.6)));
    assert_eq!(placed.len(), 1);
    let size = (160, 120);
    let (gpu, cpu) = gpu_and_reference(
        &data,
        Camera::look_at(Vec3::new(0.6, 1.4, 2.4), Vec3::new(0.2, 0.8, 0.6), 0.7, 0.05, 20.0),
        size,
    );
    write_image(&test_output_dir().join("probes-demo-box.png"), size.0, size.1, &gpu).unwrap();
    // The box's pixels: centre of the view (the box fills it).
    let (mut worst, mut n) = (0.0f32, 0);
    for y in 45..75 {
        for x in 60..100 {
            let flat = (-2i32..=2).all(|dy| {
                (-2i32..=2).all(|dx| {
                    let k = ((y + dy) as usize) * 160 + (x + dx) as usize;
                    (0..3)
                        .all(|c| (cpu[k][c] - cpu[y as usize * 160 + x as usize][c]).abs() < 0.1 * cpu[k][c].max(1e-3))
                })
            });
            let k = y as usize * 160 + x as usize;
            if !flat {
                continue;
            }
            n += 1;
            let rel = (0..3)
                .map(|c| (gpu[k][c] - cpu[k][c]).abs() / cpu[k][c].max(1e-3))
                .fold(0.0, f32::max);
            worst = worst.max(rel);
        }
    }
    let centre = probes.irradiance(Vec3::new(0.2, 0.8, 0.9), Vec3::Z);
    eprintln!("demo box: {n} flat pixels, worst {worst:.4}; E/π at its front face's centre {centre}");
    assert!(n > 200, "{n} flat pixels on the box");
    assert!(worst < 0.01, "GPU and reference differ by {worst}");
    assert!(centre.min_element() > 0.01, "the box is lit by the room: {centre}");
}

#[test]
fn bad_probe_settings_are_refused_and_nothing_is_written() {
    let d = tempfile::tempdir().unwrap();
    let scene = write_scene(&mixed_sun_scene(None), d.path(), "s.gltf");
    for (flags, needle) in [
        (&["--probe-spacing", "0"][..], "--probe-spacing"),
        (&["--probe-spacing", "-1"][..], "--probe-spacing"),
        (&["--probe-spacing", "NaN"][..], "--probe-spacing"),
        (&["--probe-spacing", "0.001"][..], "--probe-spacing"),
        (&["--probe-samples", "0"][..], "--probe-samples"),
    ] {
        let out = d.path().join("never");
        let all: Vec<&str> = ["--resolution", "16", "--samples", "2", "--probes"]
            .iter()
            .chain(flags)
            .copied()
            .collect();
        let o = bake(&scene, &out, &all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{flags:?}: {err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "{flags:?}: {err}");
        assert!(!out.exists(), "{flags:?}: nothing written");
    }
}

#[test]
fn probes_are_bit_identical_on_any_thread_count() {
    let d = tempfile::tempdir().unwrap();
    let scene = write_scene(&mixed_sun_scene(None), d.path(), "s.gltf");
    let args = [
        "--resolution",
        "16",
        "--samples",
        "4",
        "--probes",
        "--probe-samples",
        "128",
    ];
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let out = d.path().join(format!("t{threads}"));
        let all: Vec<&str> = args.iter().copied().chain(["--threads", threads]).collect();
        bake_ok(&scene, &out, &all);
        outs.push((
            std::fs::read(out.join("probes.json")).unwrap(),
            std::fs::read(out.join("probes-visibility.bin")).unwrap(),
        ));
    }
    assert!(outs[0] == outs[1], "probes differ between 1 and 2 threads");
}

#[test]
fn a_mixed_sun_leaves_the_probes_its_bounced_light_and_the_runtime_its_direct_light() {
    // The same split as the light maps' (docs/CONVENTIONS.md, "Mixed
    // lighting"): a probe of the bake with the sun baked holds, beyond what the
    // mixed bake's probe holds, exactly the sun's direct light (a delta
    // E·Y_k(ω_sun) where the probe sees the sun, nothing where it does not):
    // the bounced light is the same paths with the same seed in both.
    let d = tempfile::tempdir().unwrap();
    let args = [
        "--resolution",
        "32",
        "--samples",
        "4",
        "--probes",
        "--probe-samples",
        "256",
    ];
    let mut got = Vec::new();
    for (mode, name) in [(None, "baked"), (Some("mixed"), "mixed")] {
        let scene = write_scene(&mixed_sun_scene(mode), d.path(), &format!("{name}.gltf"));
        let out = d.path().join(name);
        bake_ok(&scene, &out, &args);
        got.push(probes_of(&out));
    }
    let l = -Vec3::new(0.5, -1.0, 0.2).normalize();
    let y = kiln_scene::probes::sh_basis(l);
    let (mut lit, mut shadowed) = (0, 0);
    for (i, (b, m)) in got[0].file.probes.iter().zip(&got[1].file.probes).enumerate() {
        let diff: Vec<f32> = (0..9).map(|k| b.sh[k][0] - m.sh[k][0]).collect();
        // 3 lux along l, or nothing (the board shadows it, or it is inside).
        let sees = (diff[0] - 3.0 * y[0]).abs() < 1e-3;
        if sees {
            for k in 0..9 {
                assert!(
                    (diff[k] - 3.0 * y[k]).abs() < 1e-3,
                    "probe {i} coefficient {k}: {} vs {}",
                    diff[k],
                    3.0 * y[k]
                );
            }
            lit += 1;
        } else {
            assert!(diff.iter().all(|v| v.abs() < 1e-4), "probe {i}: {diff:?}");
            shadowed += 1;
        }
    }
    eprintln!("mixed split: {lit} probes see the sun, {shadowed} do not");
    assert!(lit > 100 && shadowed > 0, "{lit} lit, {shadowed} in shadow");
}

#[test]
fn kiln_check_reads_the_probes_and_names_a_damaged_file() {
    let d = tempfile::tempdir().unwrap();
    let scene = write_scene(&mixed_sun_scene(None), d.path(), "s.gltf");
    let out = d.path().join("b");
    bake_ok(
        &scene,
        &out,
        &[
            "--resolution",
            "16",
            "--samples",
            "4",
            "--probes",
            "--probe-samples",
            "64",
        ],
    );
    let check = |dir: &Path| kiln().arg("check").arg(dir).output().unwrap();
    let o = check(&out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let json = out.join("probes.json");
    let vis = out.join("probes-visibility.bin");
    let (good_json, good_vis) = (std::fs::read(&json).unwrap(), std::fs::read(&vis).unwrap());
    for (what, file, bytes) in [
        ("truncated visibility", &vis, good_vis[..good_vis.len() - 8].to_vec()),
        (
            "a NaN coefficient",
            &json,
            String::from_utf8(good_json.clone())
                .unwrap()
                .replacen(
                    "\"sh\": [\n        [\n          ",
                    "\"sh\": [\n        [\n          NaN, ",
                    1,
                )
                .into_bytes(),
        ),
        ("not JSON", &json, b"{".to_vec()),
    ] {
        std::fs::write(file, &bytes).unwrap();
        let o = check(&out);
        let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{what}: {text}");
        let name = file.file_name().unwrap().to_str().unwrap();
        assert!(text.contains(name) && !text.contains("panicked"), "{what}: {text}");
        std::fs::write(&json, &good_json).unwrap();
        std::fs::write(&vis, &good_vis).unwrap();
    }
}

#[test]
fn probes_placed_by_nodes_are_baked_beside_the_grid_and_checked() {
    // A light-probe node 0.5 above the open plane of the first test: the same
    // answers (πL up, πρL down), in probes.json's `points` under its name.
    let d = tempfile::tempdir().unwrap();
    let write = |y: f32, name: &str| {
        let mut s = kiln_fixtures::Scene::default();
        let grey = s.material("grey", [0.5; 3], [0.0; 3]);
        let m = plane(&mut s, 40.0, grey);
        s.node("plane", m, Vec3::ZERO);
        // A 1 m block in a far corner gives the bounds height (3·10⁻⁴ sr seen
        // from the probe: nothing at 1 %).
        let mut block = kiln_fixtures::Prim::default();
        block.cuboid(Vec3::ZERO, Vec3::splat(0.5), false);
        let b = s.mesh("block", vec![block]);
        s.node("block", b, Vec3::new(39.0, 0.5, 39.0));
        s.nodes.push(kiln_fixtures::Node {
            name: "here".into(),
            translation: Vec3::new(0.3, y, -0.2),
            extras: Some(serde_json::json!({"kiln": {"probe": "light"}})),
            ..Default::default()
        });
        s.pack(32, 2);
        write_scene(&s, d.path(), name)
    };
    let scene = write(0.5, "plane.gltf");
    let args = ["--resolution", "32", "--samples", "4", "--sky", "1,1,1", "--probes"];
    let more = ["--probe-spacing", "20", "--probe-samples", "4096"];
    let all: Vec<&str> = args.iter().chain(&more).copied().collect();
    bake_ok(&scene, &d.path().join("b"), &all);
    let p = probes_of(&d.path().join("b"));
    assert_eq!(p.file.points.len(), 1);
    let point = &p.file.points[0];
    assert_eq!((point.name.as_str(), point.position), ("here", [0.3, 0.5, -0.2]));
    assert!(point.valid);
    for (normal, want) in [(Vec3::Y, PI), (Vec3::NEG_Y, PI * 0.5)] {
        let e = sh_irradiance(&point.sh, normal);
        assert!(
            ((e - Vec3::splat(want)).abs() / want).max_element() < 0.01,
            "{normal}: {e}"
        );
    }
    // Without --probes the node is named in bake.json's warnings, not baked.
    let o = bake(&scene, &d.path().join("c"), &args[..6]);
    assert!(o.status.success());
    let manifest = std::fs::read_to_string(d.path().join("c").join("bake.json")).unwrap();
    assert!(manifest.contains("not baked without --probes"), "{manifest}");
    assert!(!d.path().join("c").join("probes.json").exists());
    // Outside the scene's bounds: an error naming the node; nothing written.
    let far = write(30.0, "far.gltf");
    let o = bake(&far, &d.path().join("e"), &all);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("'here'") && err.contains("outside"),
        "{err}"
    );
    assert!(!d.path().join("e").exists());
}
