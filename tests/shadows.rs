//! The runtime's shadow maps (crates/runtime/src/shadow.rs) against known answers:
//! the CPU reference's exact visibility (a ray per pixel towards the sun), the
//! analytic share of a sun's direct light, and a fully baked light map.
//!
//! Tolerances: a pixel's class (sunlit or shadowed) may differ from the exact
//! one only within 1.5 px of the exact boundary (PCF blurs the edge over ±2
//! shadow-map texels, a few millimetres here, against centimetre pixels).
//! More than 2 px from any edge of the reference image (silhouettes, shadow
//! edges, mask gradients) values agree within 1 % (the light map is uploaded as
//! f16, the sun is f32 arithmetic on both sides); 4 px at 10° elevation, where
//! the filter's footprint stretches 1/sin 10° = 5.8× along the floor.

use crate::common::*;
use crate::preview::plane_mesh;
use glam::{Mat4, Vec3, Vec4};
use kiln_runtime::Lightmap;
use kiln_runtime::camera::Camera;
use kiln_runtime::gpu::{DirectionalLight, Filtering, FrameParams, GpuScene, Renderer};
use kiln_runtime::offscreen::{Headless, write_image};
use kiln_runtime::reference;
use kiln_runtime::scene::{InstanceData, LightmapRef, MaterialData, MeshData, SceneData};
use kiln_runtime::shadow::{Casters, ShadowSettings};
use std::path::PathBuf;

/// Base colour of every surface, and the floor's baked (indirect) light.
const ALBEDO: f32 = 0.8;
const INDIRECT: f32 = 0.2;
const SUN: f32 = 3.0;

const LM: usize = 64;

/// A floor of half-size `h` at y = 0 with a constant light map of INDIRECT;
/// with `mask`, its shadow mask's channel 0 is 0 where the floor's x < 0 (a
/// static shadow baked into the mask) and 1 elsewhere.
fn floor_scene(h: f32, mask: bool) -> SceneData {
    let shadowmask = mask.then(|| {
        (0..LM * LM)
            .map(|k| {
                let v = if k % LM < LM / 2 { 0.0 } else { 1.0 };
                [v, 1.0, 1.0, 1.0]
            })
            .collect()
    });
    SceneData {
        meshes: vec![plane_mesh(h)],
        materials: vec![MaterialData {
            base_color: Vec4::new(ALBEDO, ALBEDO, ALBEDO, 1.0),
            ..Default::default()
        }],
        lightmaps: vec![Lightmap {
            width: LM,
            height: LM,
            texels: vec![[INDIRECT, INDIRECT, INDIRECT, 1.0]; LM * LM],
            directional: None,
            shadowmask,
        }],
        instances: vec![InstanceData {
            name: "floor".into(),
            meshes: vec![0],
            world: Mat4::IDENTITY,
            lightmap: Some(LightmapRef {
                atlas: 0,
                scale_offset: [1.0, 1.0, 0.0, 0.0],
            }),
        }],
        ..Default::default()
    }
}

/// Add a box of half-extents `half` at `centre`: light-mapped (static, reading
/// the floor's atlas) or dynamic (no light map). Returns its instance index.
fn add_box(s: &mut SceneData, centre: Vec3, half: Vec3, dynamic: bool) -> usize {
    s.meshes.push(MeshData {
        material: Some(0),
        ..MeshData::cuboid(half)
    });
    s.instances.push(InstanceData {
        name: "box".into(),
        meshes: vec![s.meshes.len() - 1],
        world: Mat4::from_translation(centre),
        lightmap: (!dynamic).then_some(LightmapRef {
            atlas: 0,
            scale_offset: [1.0, 1.0, 0.0, 0.0],
        }),
    });
    s.instances.len() - 1
}

/// A sun at `elevation` degrees travelling towards +x and a little +z.
fn sun_at(elevation: f32) -> Vec3 {
    let e = elevation.to_radians();
    Vec3::new(e.cos(), -e.sin(), e.cos() * 0.3).normalize()
}

fn frame(camera: Camera, (w, h): (u32, u32), light: Option<DirectionalLight>) -> FrameParams {
    FrameParams {
        camera,
        aspect: w as f32 / h as f32,
        light,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    }
}

/// The floor's value in sunlight and in shadow for a sun along `dir`.
fn floor_values(dir: Vec3) -> (f32, f32) {
    let cos = -dir.normalize().y;
    (
        ALBEDO * (INDIRECT + SUN * cos / std::f32::consts::PI),
        ALBEDO * INDIRECT,
    )
}

/// Per pixel: is it sunlit (above the midpoint of the floor's two values)?
fn classes(img: &[[f32; 4]], (lit, dark): (f32, f32)) -> Vec<Option<bool>> {
    img.iter()
        .map(|p| (p[3] > 0.0).then_some(p[1] > 0.5 * (lit + dark)))
        .collect()
}

/// Whether pixel k has a 3×3 neighbour of another class in `c`, or at the edge.
fn near_boundary(c: &[Option<bool>], w: u32, h: u32, k: usize) -> bool {
    let (x, y) = ((k as u32 % w) as i64, (k as u32 / w) as i64);
    (-1..=1).any(|dy| {
        (-1..=1).any(|dx| {
            let (i, j) = (x + dx, y + dy);
            i < 0 || j < 0 || i >= w as i64 || j >= h as i64 || c[(j * w as i64 + i) as usize] != c[k]
        })
    })
}

/// Whether pixel k lies in a flat part of `img`: every pixel within `r` px
/// (Chebyshev) is covered and within 1 % of it (no silhouette, shadow edge or
/// mask gradient that near).
fn flat(img: &[[f32; 4]], (w, h): (u32, u32), r: i64, k: usize) -> bool {
    let (x, y) = ((k as u32 % w) as i64, (k as u32 / w) as i64);
    let c = img[k];
    (-r..=r).all(|dy| {
        (-r..=r).all(|dx| {
            let (i, j) = (x + dx, y + dy);
            if i < 0 || j < 0 || i >= w as i64 || j >= h as i64 {
                return false;
            }
            let p = img[(j * w as i64 + i) as usize];
            p[3] > 0.0 && (0..3).all(|q| (p[q] - c[q]).abs() <= 0.01 * c[q].max(1e-3))
        })
    })
}

/// GPU against reference: (class mismatches more than 1.5 px from the
/// reference's boundary, worst relative difference on the reference's pixels
/// `r` px from any edge, those pixels' count).
fn against_reference(
    gpu: &[[f32; 4]],
    cpu: &[[f32; 4]],
    (w, h): (u32, u32),
    values: (f32, f32),
    r: i64,
) -> (Vec<usize>, f32, usize) {
    let (cg, cc) = (classes(gpu, values), classes(cpu, values));
    let (mut far, mut worst, mut n) = (Vec::new(), 0.0f32, 0);
    for k in 0..cpu.len() {
        if cc[k].is_some() && cg[k] != cc[k] && !near_boundary(&cc, w, h, k) {
            far.push(k);
        }
        if flat(cpu, (w, h), r, k) {
            n += 1;
            let rel = (0..3)
                .map(|c| (gpu[k][c] - cpu[k][c]).abs() / cpu[k][c].max(1e-3))
                .fold(0.0, f32::max);
            worst = worst.max(rel);
        }
    }
    (far, worst, n)
}

fn save(name: &str, (w, h): (u32, u32), img: &[[f32; 4]]) {
    write_image(&test_output_dir().join(name), w, h, img).unwrap();
}

#[test]
fn the_shadow_map_matches_exact_visibility_under_steep_perspective() {
    // A large two-triangle floor seen at a grazing angle (its far half spans a
    // few rows, its near half most of the image) under a board floating at 1 m:
    // light-space coordinates interpolated affinely across those triangles
    // would bend the board's straight shadow edges by many pixels; the pass
    // computes them per fragment from the (perspective-correct) world position.
    let size = (320, 240);
    let mut s = floor_scene(6.0, false);
    add_box(&mut s, Vec3::new(0.3, 1.0, 0.5), Vec3::new(0.7, 0.05, 0.5), false);
    let dir = sun_at(50.0);
    let cam = Camera::look_at(Vec3::new(0.0, 0.9, 5.0), Vec3::new(0.0, 0.0, -1.0), 0.9, 0.1, 40.0);
    let f = frame(cam, size, Some(DirectionalLight::new(dir, Vec3::splat(SUN))));
    let gpu = Headless::new()
        .unwrap()
        .render(&s, &f, size.0, size.1, Filtering::default())
        .unwrap();
    let cpu = reference::render(&s, &f, size.0, size.1);
    save("shadows-perspective-gpu.png", size, &gpu);
    save("shadows-perspective-cpu.png", size, &cpu);
    let values = floor_values(dir);
    let (far, worst, n) = against_reference(&gpu, &cpu, size, values, 2);
    let shadowed = classes(&cpu, values).iter().filter(|c| **c == Some(false)).count();
    eprintln!(
        "perspective: {n} pixels compared, {shadowed} in shadow, {} off the boundary, worst {worst:.4}",
        far.len()
    );
    assert!(shadowed > 1000, "the board's shadow is in view ({shadowed} px)");
    assert!(
        far.is_empty(),
        "{} pixels more than 1.5 px off the shadow edge: {:?}",
        far.len(),
        &far[..far.len().min(10)]
    );
    assert!(worst < 0.01, "away from edges GPU and reference differ by {worst}");
}

#[test]
fn a_floor_at_ten_degrees_has_no_acne_and_a_box_on_it_keeps_its_contact_shadow() {
    // No acne: at 10° elevation every floor pixel the exact visibility lights is
    // lit (no self-shadowing from depth quantisation or the PCF footprint). No
    // leak: a box standing on the floor shadows the floor right up to its base
    // (no peter-panning from the bias), at 10° and at 45°.
    let size = (320, 240);
    for elevation in [10.0f32, 45.0] {
        let mut s = floor_scene(4.0, false);
        add_box(&mut s, Vec3::new(-1.5, 0.3, 0.0), Vec3::splat(0.3), false);
        let dir = sun_at(elevation);
        let cam = Camera::look_at(Vec3::new(0.5, 5.0, 4.0), Vec3::new(0.5, 0.0, 0.0), 0.9, 0.1, 40.0);
        let f = frame(cam, size, Some(DirectionalLight::new(dir, Vec3::splat(SUN))));
        let gpu = Headless::new()
            .unwrap()
            .render(&s, &f, size.0, size.1, Filtering::default())
            .unwrap();
        let cpu = reference::render(&s, &f, size.0, size.1);
        save(&format!("shadows-{elevation}deg-gpu.png"), size, &gpu);
        let values = floor_values(dir);
        let r = if elevation < 20.0 { 4 } else { 2 };
        let (far, worst, n) = against_reference(&gpu, &cpu, size, values, r);
        // The floor's shadowed pixels next to the box's base: the box's footprint
        // edge, seen from above, borders them.
        let cc = classes(&cpu, values);
        let lit = cc.iter().filter(|c| **c == Some(true)).count();
        let shadowed = cc.iter().filter(|c| **c == Some(false)).count();
        eprintln!(
            "{elevation}°: {n} pixels compared ({lit} lit, {shadowed} shadowed), {} off the boundary, worst {worst:.4}",
            far.len()
        );
        assert!(lit > 20_000 && shadowed > 800, "{lit} lit, {shadowed} shadowed");
        let acne: Vec<_> = far.iter().filter(|&&k| cc[k] == Some(true)).collect();
        let leaks: Vec<_> = far.iter().filter(|&&k| cc[k] == Some(false)).collect();
        assert!(
            acne.is_empty(),
            "{elevation}°: {} sunlit pixels shadowed (acne): {:?}",
            acne.len(),
            &acne[..acne.len().min(10)]
        );
        assert!(
            leaks.is_empty(),
            "{elevation}°: {} shadowed pixels lit (leaks): {:?}",
            leaks.len(),
            &leaks[..leaks.len().min(10)]
        );
        assert!(
            worst < 0.01,
            "{elevation}°: away from edges GPU and reference differ by {worst}"
        );
    }
}

/// Render `s` with its instance `moving` moved to `at` after upload (as a game
/// moves its objects), with the sun along `dir` and shadow-mask channel `mask`.
fn render_moved(
    gpu: &Headless,
    s: &SceneData,
    moving: usize,
    at: Vec3,
    f: &FrameParams,
    size: (u32, u32),
    casters: Casters,
) -> Vec<[f32; 4]> {
    let shadows = ShadowSettings {
        casters,
        ..Default::default()
    };
    let renderer = Renderer::with_shadows(&gpu.device, gpu.format, Filtering::default(), shadows);
    let mut scene = GpuScene::upload(&gpu.device, &gpu.queue, &renderer, s).unwrap();
    scene.set_world(&gpu.queue, moving, Mat4::from_translation(at)).unwrap();
    gpu.draw(&renderer, &[&scene], f, size).unwrap()
}

#[test]
fn a_dynamic_box_takes_exactly_the_suns_share_and_nothing_else() {
    // A dynamic box (uploaded elsewhere, then moved with set_world) hovers over
    // a light-mapped floor under a mixed sun.
    // - baked-indirect: floor pixels in its shadow read base × indirect (the
    //   sun's direct share gone, within 2 %), every other pixel is the frame
    //   without the box, to f32 rounding;
    // - shadowmask (static shadow on x < 0 in the mask, casters: dynamic only,
    //   and casters: all): where the box's shadow overlaps the static one the
    //   floor loses the sun once, reading base × indirect, not less. (Both
    //   shadows are hard here, so this holds for min and for a product alike;
    //   it rules out a composition that subtracts the sun per shadow.)
    let size = (320, 240);
    let headless = Headless::new().unwrap();
    let dir = sun_at(60.0);
    let (lit, dark) = floor_values(dir);
    let cam = Camera::look_at(Vec3::new(0.0, 4.0, 3.0), Vec3::ZERO, 0.9, 0.1, 40.0);
    let at = Vec3::new(-0.5, 1.2, 0.0);
    for mask in [false, true] {
        let light = DirectionalLight {
            shadowmask: mask.then_some(0),
            ..DirectionalLight::new(dir, Vec3::splat(SUN))
        };
        let f = frame(cam, size, Some(light));
        let mut s = floor_scene(3.0, mask);
        let moving = add_box(&mut s, Vec3::new(40.0, 5.0, 0.0), Vec3::new(0.4, 0.2, 0.4), true);
        let without = render_moved(&headless, &s, moving, Vec3::new(40.0, 5.0, 0.0), &f, size, Casters::All);
        for casters in [Casters::All, Casters::Dynamic] {
            let gpu = render_moved(&headless, &s, moving, at, &f, size, casters);
            let mut placed = s.clone();
            placed.instances[moving].world = Mat4::from_translation(at);
            let cpu = reference::render_with(&placed, &f, size.0, size.1, casters);
            save(&format!("shadows-dynamic-mask{mask}-{casters:?}.png"), size, &gpu);
            let (far, worst, n) = against_reference(&gpu, &cpu, size, (lit, dark), 2);
            assert!(
                far.is_empty(),
                "mask {mask}, {casters:?}: {} pixels off the boundary",
                far.len()
            );
            assert!(
                worst < 0.01,
                "mask {mask}, {casters:?}: GPU and reference differ by {worst}"
            );
            // The box's shadow: floor pixels dark with the box, lit without it.
            // Floor pixels: the unlit frame reads base × indirect there and 0 on
            // the box (it has no light map).
            let unlit = reference::render(&placed, &frame(cam, size, None), size.0, size.1);
            let floor = |k: usize| (unlit[k][1] - dark).abs() <= 1e-3 * dark;
            // The box's own shadow: the same frame without the shadow mask.
            let no_mask = Some(DirectionalLight::new(dir, Vec3::splat(SUN)));
            let box_only = classes(
                &reference::render(&placed, &frame(cam, size, no_mask), size.0, size.1),
                (lit, dark),
            );
            let (cw, cwo) = (classes(&cpu, (lit, dark)), classes(&without, (lit, dark)));
            let (mut in_box, mut overlap, mut unchanged) = (0, 0, 0);
            for k in 0..cpu.len() {
                if !floor(k) || !flat(&cpu, size, 2, k) || !flat(&without, size, 2, k) {
                    continue;
                }
                let g = gpu[k][1];
                if cw[k] == Some(false) {
                    // In a shadow: the sun's share is gone, once.
                    assert!(
                        (g - dark).abs() <= 0.02 * dark,
                        "mask {mask}, {casters:?}: shadowed pixel {k} reads {g}, not {dark}"
                    );
                    in_box += (cwo[k] == Some(true)) as usize;
                    overlap += (cwo[k] == Some(false) && box_only[k] == Some(false)) as usize;
                } else if gpu[k][3] > 0.0 && (g - lit).abs() <= 0.02 * lit {
                    // Lit floor: the frame without the box, bit for bit in value.
                    assert!(
                        (g - without[k][1]).abs() <= 1e-5 * lit,
                        "mask {mask}, {casters:?}: pixel {k} changed: {g} vs {}",
                        without[k][1]
                    );
                    unchanged += 1;
                }
            }
            eprintln!(
                "mask {mask}, {casters:?}: {n} compared (worst {worst:.4}), {in_box} px in the box's shadow only, {overlap} in both shadows, {unchanged} lit and unchanged"
            );
            assert!(
                in_box > 500 && unchanged > 10_000,
                "{in_box} in the box's shadow, {unchanged} unchanged"
            );
            if mask {
                assert!(overlap > 300, "the box's shadow overlaps the static one: {overlap} px");
            }
        }
    }
}

#[test]
fn baked_indirect_plus_the_realtime_sun_matches_the_fully_baked_sun() {
    // The consistency test in Kiln's own pass: `kiln preview` draws the
    // bake's mixed sun with its shadow map over the baked-indirect light map
    // (and, with --mixed shadowmask, over the shadow mask with every caster or
    // only the dynamic ones, none here); the picture must match the bake with
    // the sun in it: 2 % mean and 5 % p95 relative difference on the lit
    // pixels, no pixel off the shadow boundary by more than 1.5 px.
    let d = tempfile::tempdir().unwrap();
    let args = ["--resolution", "128", "--samples", "64", "--denoise", "off"];
    let mixed = bake_baked_and_mixed(d.path(), mixed_sun_scene, &args);
    let mask_args: Vec<&str> = args.iter().copied().chain(["--mixed", "shadowmask"]).collect();
    bake_ok(&mixed, &d.path().join("mask"), &mask_args);
    let view: [&str; 6] = ["0,5,4", "0,0,0", "40", "480", "360", "0.1"];
    let shot = |bake: &str, out: &str, extra: &[&str]| {
        let stem = if bake == "baked" { "baked" } else { "mixed" };
        preview_shot(d.path(), (bake, stem), out, &view, extra, "shadows-consistency")
    };
    let b = shot("baked", "baked.png", &[]);
    let i = shot("mixed", "indirect.png", &["--no-lights"]);
    for (bake, out, extra) in [
        ("mixed", "mixed.png", &[][..]),
        ("mask", "mask-all.png", &[][..]),
        ("mask", "mask-dynamic.png", &["--casters", "dynamic"][..]),
    ] {
        let m = shot(bake, out, extra);
        let c = mixed_consistency(&b, &m, &i, MIXED_SUN_DIRECT);
        eprintln!("{out}: {c:?}");
        c.assert_within_bounds();
    }
}

#[test]
fn the_runtime_draws_the_lights_the_bake_left_out_and_no_other() {
    // The mode a runtime sees is the one the bake used: node extras, or
    // --light-mode over them, so a sun baked in full is never drawn again.
    let d = tempfile::tempdir().unwrap();
    let args = ["--resolution", "32", "--samples", "4", "--denoise", "off"];
    let plain = write_scene(&mixed_sun_scene(None), d.path(), "plain.gltf");
    let tagged = write_scene(&mixed_sun_scene(Some("mixed")), d.path(), "tagged.gltf");
    // (scene, extra flags, the sun a runtime draws: None when it draws none,
    // Some(its shadow-mask channel, if any)).
    type Case<'a> = (&'a PathBuf, &'a [&'a str], Option<Option<u8>>);
    let cases: [Case; 5] = [
        (&plain, &[], None),
        (&plain, &["--light-mode", "sun=mixed"], Some(None)),
        (&tagged, &[], Some(None)),
        (&tagged, &["--light-mode", "sun=baked"], None),
        (&tagged, &["--mixed", "shadowmask"], Some(Some(0))),
    ];
    for (k, (scene, extra, want)) in cases.into_iter().enumerate() {
        let out = d.path().join(format!("b{k}"));
        let all: Vec<&str> = args.iter().chain(extra).copied().collect();
        bake_ok(scene, &out, &all);
        let stem = scene.file_stem().unwrap().to_string_lossy();
        let data = SceneData::load_baked(&out.join(format!("{stem}.gltf"))).unwrap();
        let sun = data.sun();
        assert_eq!(sun.map(|s| s.shadowmask), want, "case {k}: {extra:?}");
        if let Some(s) = sun {
            // The light's direction and illuminance as the glTF states them.
            assert!((s.direction - Vec3::new(0.5, -1.0, 0.2).normalize()).length() < 1e-5);
            assert_eq!(s.illuminance, Vec3::splat(3.0));
            assert!(s.shadows);
        }
        assert_eq!(data.lightmaps[0].shadowmask.is_some(), want == Some(Some(0)));
    }
}

#[test]
fn a_damaged_shadow_mask_or_a_bad_transform_is_an_error_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    let scene = write_scene(&mixed_sun_scene(Some("mixed")), d.path(), "m.gltf");
    let out = d.path().join("b");
    bake_ok(
        &scene,
        &out,
        &["--resolution", "32", "--samples", "4", "--mixed", "shadowmask"],
    );
    let gltf = out.join("m.gltf");
    let mask = out.join("shadowmask-0.png");
    let good = std::fs::read(&mask).unwrap();
    for (what, bytes) in [
        ("a 1×1 PNG", {
            let mut c = std::io::Cursor::new(Vec::new());
            image::RgbaImage::new(1, 1)
                .write_to(&mut c, image::ImageFormat::Png)
                .unwrap();
            c.into_inner()
        }),
        ("truncated", good[..good.len() / 2].to_vec()),
        ("not an image", b"not a png".to_vec()),
    ] {
        std::fs::write(&mask, &bytes).unwrap();
        let o = kiln()
            .args(["preview"])
            .arg(&gltf)
            .arg("--out")
            .arg(d.path().join("p.png"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        assert!(
            err.contains("shadowmask-0.png") && !err.contains("panicked"),
            "{what}: {err}"
        );
        assert!(!d.path().join("p.png").exists(), "{what}: no picture is written");
    }
    std::fs::write(&mask, &good).unwrap();
    // Moving an instance that does not exist, or by a singular or NaN matrix.
    let headless = Headless::new().unwrap();
    let data = SceneData::load_baked(&gltf).unwrap();
    let renderer = Renderer::new(&headless.device, headless.format, Filtering::default());
    let mut gpu = GpuScene::upload(&headless.device, &headless.queue, &renderer, &data).unwrap();
    let n = data.instances.len();
    assert!(gpu.set_world(&headless.queue, n, Mat4::IDENTITY).is_err());
    assert!(gpu.set_world(&headless.queue, 0, Mat4::from_scale(Vec3::ZERO)).is_err());
    assert!(
        gpu.set_world(&headless.queue, 0, Mat4::from_translation(Vec3::NAN))
            .is_err()
    );
    assert!(
        gpu.set_world(&headless.queue, 0, Mat4::from_translation(Vec3::X))
            .is_ok()
    );
}

#[test]
fn spot_and_point_lights_match_the_reference_falloff_and_shadow() {
    // A shadowed spot (cone 25°–40°, range 8) over a floating board and an
    // unshadowed point light (range 5): the GPU's falloff, range window, cone
    // and spot shadow map against the reference's exact formulas and rays, on
    // every pixel 2 px from any edge of the reference image.
    let size = (320, 240);
    let mut s = floor_scene(4.0, false);
    add_box(&mut s, Vec3::new(0.2, 1.0, 0.1), Vec3::new(0.5, 0.05, 0.4), false);
    let cam = Camera::look_at(Vec3::new(0.0, 4.5, 4.0), Vec3::ZERO, 0.9, 0.1, 40.0);
    let mut f = frame(cam, size, None);
    f.punctual = vec![
        kiln_runtime::gpu::PunctualLight {
            position: Vec3::new(-0.5, 3.0, -0.3),
            direction: Vec3::new(0.15, -1.0, 0.1).normalize(),
            intensity: Vec3::splat(20.0),
            range: Some(8.0),
            cone: Some((25f32.to_radians(), 40f32.to_radians())),
            shadows: true,
            shadowmask: None,
        },
        kiln_runtime::gpu::PunctualLight {
            position: Vec3::new(2.0, 0.8, 1.5),
            direction: Vec3::NEG_Z,
            intensity: Vec3::new(2.0, 1.0, 0.5),
            range: Some(5.0),
            cone: None,
            shadows: false,
            shadowmask: None,
        },
    ];
    let gpu = Headless::new()
        .unwrap()
        .render(&s, &f, size.0, size.1, Filtering::default())
        .unwrap();
    let cpu = reference::render(&s, &f, size.0, size.1);
    save("shadows-spot-gpu.png", size, &gpu);
    save("shadows-spot-cpu.png", size, &cpu);
    // Classes by the spot's share: shadowed floor reads the point light and
    // indirect light only, far below the spot's lit value under its axis.
    let (far, worst, n) = against_reference(&gpu, &cpu, size, (1.5, ALBEDO * INDIRECT), 2);
    let floor_lit = cpu.iter().filter(|p| p[1] > 0.5).count();
    eprintln!(
        "spot + point: {n} flat pixels compared, {floor_lit} in the spot's light, worst {worst:.4}, {} class mismatches off edges",
        far.len()
    );
    assert!(
        n > 20_000 && floor_lit > 5_000,
        "{n} compared, {floor_lit} lit by the spot"
    );
    assert!(worst < 0.01, "GPU and reference differ by {worst} away from edges");
    assert!(far.is_empty(), "{} pixels off the spot's shadow edge", far.len());
}

/// The mixed-sun scene with a spot straight above the plane instead of its sun
/// (cone 40°–50°, 27 cd: 3 lux under it, the sun's illuminance).
fn mixed_spot_scene(mode: Option<&str>) -> kiln_fixtures::Scene {
    let spot = kiln_fixtures::Light::Spot {
        color: [1.0; 3],
        intensity: 27.0,
        inner: 40f32.to_radians(),
        outer: 50f32.to_radians(),
    };
    mixed_light_scene(
        mode,
        ("spot", spot),
        Vec3::new(0.3, 3.0, 0.2),
        Vec3::new(-0.1, -1.0, 0.0),
    )
}

#[test]
fn baked_indirect_plus_the_realtime_spot_matches_the_fully_baked_spot() {
    // The consistency test with a spot: its shadow map is a perspective one.
    let d = tempfile::tempdir().unwrap();
    let args = ["--resolution", "128", "--samples", "64", "--denoise", "off"];
    bake_baked_and_mixed(d.path(), mixed_spot_scene, &args);
    let view: [&str; 6] = ["0,5,4", "0,0,0", "40", "480", "360", "0.1"];
    let shot =
        |bake: &str, out: &str, extra: &[&str]| preview_shot(d.path(), (bake, bake), out, &view, extra, "shadows-spot");
    let b = shot("baked", "baked.png", &[]);
    let i = shot("mixed", "indirect.png", &["--no-lights"]);
    let m = shot("mixed", "mixed.png", &[]);
    // The spot's direct light on the plane under it: ρ·E/π with E = 3 lux.
    let c = mixed_consistency(&b, &m, &i, 0.6 * 3.0 / std::f32::consts::PI);
    eprintln!("mixed spot: {c:?}");
    c.assert_within_bounds();
}

#[test]
fn the_demo_under_its_mixed_sun_matches_the_baked_sun() {
    // The "no acne and no peter-panning on the demo's floor": the demo
    // with its sun mixed, drawn by the runtime with its shadow maps, against
    // the demo with the sun baked, from the demo's own camera: the same 2 %
    // mean / 5 % p95 and 1.5 px bounds. The sun falls through the window onto
    // the floor and the boxes: every shadow edge in view is compared.
    let d = tempfile::tempdir().unwrap();
    let demo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    // The light map at the demo's own 512² (at 256² its shadow edges on the
    // boxes blur over more than the 1.5 px allowed).
    let args = ["--resolution", "512", "--samples", "64", "--denoise", "off"];
    bake_ok(&demo, &d.path().join("baked"), &args);
    let mixed: Vec<&str> = args.iter().copied().chain(["--light-mode", "sun=mixed"]).collect();
    bake_ok(&demo, &d.path().join("mixed"), &mixed);
    let view: [&str; 6] = ["0,1.5,5.6", "0,1.5,0", "49", "480", "360", "0.01"];
    let shot = |bake: &str, out: &str, extra: &[&str]| {
        preview_shot(d.path(), (bake, "demo"), out, &view, extra, "shadows-demo")
    };
    let b = shot("baked", "baked.png", &[]);
    let i = shot("mixed", "indirect.png", &["--no-lights"]);
    let m = shot("mixed", "mixed.png", &[]);
    // The sun's direct light on the floor: 8 lux × (1, 0.95, 0.85) at the
    // window's angle, ρ ≈ 0.7: well above the indirect light's noise.
    let c = mixed_consistency(&b, &m, &i, 0.5);
    eprintln!("demo: {c:?}");
    for &(x, y) in &c.far_mismatch {
        let (pb, pm) = (b.get_pixel(x, y), m.get_pixel(x, y));
        eprintln!("  off the boundary at ({x}, {y}): baked {pb:?}, mixed {pm:?}");
    }
    // The sun patch is small in this view: the bounds, with fewer sunlit pixels.
    assert!(
        c.compared > 100_000 && c.sunlit > 1_500,
        "{} compared, {} sunlit",
        c.compared,
        c.sunlit
    );
    assert!(c.mean <= 0.02 && c.p95 <= 0.05, "mean {:.4}, p95 {:.4}", c.mean, c.p95);
    // Measured: 2 single pixels on the seam where the red wall meets the floor
    // read sunlit (the map does not resolve that seam: a texel's width); no
    // line, no acne, no detached shadow. Bound: 5 pixels, 0.005 % of those compared.
    assert!(
        c.far_mismatch.len() <= 5,
        "{} pixels off the boundary: {:?}",
        c.far_mismatch.len(),
        &c.far_mismatch[..c.far_mismatch.len().min(10)]
    );
}

#[test]
fn beyond_the_shadow_distance_only_the_shadow_mask_shadows() {
    // A dynamic board shadows a light-mapped floor near the camera and far from
    // it. With a shadow distance between the two, the far shadow is gone
    // (baked-indirect: nothing shadows there) while the near one holds; with a
    // shadow mask the mask alone shadows beyond the distance (Unity's
    // Shadowmask), so its static shadow (x < 0) stays everywhere.
    let size = (320, 240);
    let headless = Headless::new().unwrap();
    let dir = sun_at(60.0);
    let (lit, dark) = floor_values(dir);
    let cam = Camera::look_at(Vec3::new(0.0, 1.5, 4.0), Vec3::new(0.0, 0.0, -2.0), 0.9, 0.1, 40.0);
    for mask in [false, true] {
        let mut s = floor_scene(6.0, mask);
        // Near (view depth ≈ 3) and far (≈ 8) boards over x > 0.
        add_box(&mut s, Vec3::new(1.5, 1.0, 1.0), Vec3::new(0.6, 0.05, 0.6), true);
        add_box(&mut s, Vec3::new(1.5, 1.0, -4.0), Vec3::new(0.6, 0.05, 0.6), true);
        let light = DirectionalLight {
            shadowmask: mask.then_some(0),
            ..DirectionalLight::new(dir, Vec3::splat(SUN))
        };
        let f = frame(cam, size, Some(light));
        let shadows = ShadowSettings {
            distance: Some(5.0),
            ..Default::default()
        };
        let gpu = headless
            .render_shadowed(&s, &f, size, Filtering::default(), shadows)
            .unwrap();
        // Reference without the far board: what a shadow map ending at 5 sees.
        let mut near_only = s.clone();
        near_only.instances.pop();
        let cpu = reference::render(&near_only, &f, size.0, size.1);
        save(&format!("shadows-distance-mask{mask}.png"), size, &gpu);
        let (far, worst, n) = against_reference(&gpu, &cpu, size, (lit, dark), 2);
        // The far board itself (no light map, lit by the sun alone) is in
        // both pictures; count the floor's shadowed pixels in each half.
        let dark_px = |img: &[[f32; 4]]| {
            img.iter()
                .filter(|p| p[3] > 0.0 && (p[1] - dark).abs() < 0.02 * dark)
                .count()
        };
        eprintln!(
            "mask {mask}: {n} compared, worst {worst:.4}, {} off the boundary, {} shadowed floor px (reference {})",
            far.len(),
            dark_px(&gpu),
            dark_px(&cpu)
        );
        assert!(
            far.is_empty() && worst < 0.01,
            "mask {mask}: {} off, worst {worst}",
            far.len()
        );
    }
}
