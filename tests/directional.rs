//! Directional light maps (`--directional`): known answers on an open plane
//! under a uniform sky and under one sun, through the runtime's wgpu pass (what
//! `kiln preview` draws) and its CPU reference; L0 unchanged bit for bit; no
//! NaN where L0 is 0; the L1 files part of `kiln check` and of the incremental
//! rebake.

use crate::common::*;
use glam::{Vec3, Vec4};
use kiln_fixtures::{Light, Scene};
use kiln_runtime::camera::Camera;
use kiln_runtime::gpu::{Filtering, FrameParams};
use kiln_runtime::mips::Role;
use kiln_runtime::offscreen::Headless;
use kiln_runtime::reference;
use kiln_runtime::scene::{ImageData, ImageTexels, SceneData};
use std::f32::consts::PI;
use std::path::{Path, PathBuf};

/// An open white plane (half-size 1 at y = 0, facing +Y), packed for `res`²,
/// under an optional light (kind, direction it travels).
fn open_plane(dir: &Path, light: Option<(Light, Vec3)>, res: u32) -> PathBuf {
    let mut s = Scene::default();
    let m = s.material("white", [1.0; 3], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    if let Some((l, d)) = light {
        s.light("sun", l, Vec3::Y * 3.0, d);
    }
    s.pack(res, 2);
    write_scene(&s, dir, "plane.gltf")
}

/// A constant tangent-space normal map tilting the normal by `deg` degrees
/// towards +X (tangent +X, so N = sin·X + cos·Y), and the unit normal the
/// shader decodes from its 8-bit texel.
fn tilt_map(deg: f32) -> (ImageData, Vec3) {
    let t = deg.to_radians();
    let enc = |v: f32| ((v * 0.5 + 0.5) * 255.0).round() / 255.0;
    let texel = [enc(t.sin()), enc(0.0), enc(t.cos()), 1.0];
    let s = Vec3::new(texel[0], texel[1], texel[2]) * 2.0 - 1.0;
    // x·t + y·b + z·n with t = X, b = w·cross(n, t) = −Z, n = Y.
    let n = (s.x * Vec3::X - s.y * Vec3::Z + s.z * Vec3::Y).normalize();
    let img = ImageData::linear(2, 2, vec![texel; 4]);
    (img, n)
}

/// The baked plane with the tilt map as its normal texture (None: no normal
/// map), rendered straight down by the wgpu pass and by the CPU reference: the
/// mean of the central pixels of each (base colour 1, so pixels are E(n′)/π),
/// and the normal they shade with.
fn render_tilted(out: &Path, deg: Option<f32>, directional: bool) -> (Vec3, Vec3, Vec3) {
    let mut scene = SceneData::load_baked(&out.join("plane.gltf")).expect("bake loads");
    let mut n = Vec3::Y;
    if let Some(deg) = deg {
        let (img, mapped) = tilt_map(deg);
        n = mapped;
        scene.images.push(img);
        let tex = scene.images.len() - 1;
        for m in &mut scene.materials {
            m.normal_texture = Some(tex);
            m.normal_scale = 1.0;
        }
        for m in &mut scene.meshes {
            m.tangents = vec![Vec4::new(1.0, 0.0, 0.0, 1.0); m.positions.len()];
        }
    }
    let (w, h) = (32, 32);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(0.0, 2.0, 0.001), Vec3::ZERO, 0.3, 0.05, 10.0),
        aspect: 1.0,
        light: None,
        exposure: 1.0,
        directional,
        punctual: Vec::new(),
    };
    let filtering = Filtering {
        trilinear: false,
        anisotropy: 1,
    };
    let g = Headless::new()
        .unwrap()
        .render(&scene, &frame, w, h, filtering)
        .unwrap();
    let c = reference::render(&scene, &frame, w, h);
    let mean = |img: &[[f32; 4]]| {
        let mut s = Vec3::ZERO;
        let mut k = 0.0;
        for y in 8..24 {
            for x in 8..24 {
                let p = img[(y * w + x) as usize];
                assert_eq!(p[3], 1.0, "pixel ({x}, {y}) sees the plane");
                s += Vec3::new(p[0], p[1], p[2]);
                k += 1.0;
            }
        }
        s / k
    };
    (mean(&g), mean(&c), n)
}

fn rel(a: Vec3, b: Vec3) -> f32 {
    ((a - b).abs() / b.abs().max(Vec3::splat(1e-6))).max_element()
}

#[test]
fn a_tilted_normal_under_a_uniform_sky_sees_half_a_cosine_more_sky() {
    // A uniform sky L over an open plane: the light map holds L, and a normal
    // tilted by θ sees E(θ)/π = L(1 + cos θ)/2 (the sky's hemisphere minus the
    // wedge below the horizon). `sh` and `mono-sh` reconstruct it from L0 and
    // L1 within 1 % (16-bit half floats on the GPU, a cosine-sampled L1);
    // `none` gives L at every θ (the control).
    let dir = tempfile::tempdir().unwrap();
    let scene = open_plane(dir.path(), None, 16);
    let sky = Vec3::new(0.8, 0.6, 0.4);
    let args = ["--resolution", "16", "--samples", "256", "--sky", "0.8,0.6,0.4"];
    for mode in ["sh", "mono-sh", "none"] {
        let out = dir.path().join(mode);
        let mut a = args.to_vec();
        a.extend(["--directional", mode]);
        bake_ok(&scene, &out, &a);
        for deg in [0.0, 30.0, 60.0, 85.0] {
            let (gpu, cpu, n) = render_tilted(&out, Some(deg), true);
            let want = if mode == "none" {
                sky
            } else {
                sky * (1.0 + n.dot(Vec3::Y)) / 2.0
            };
            let (eg, ec) = (rel(gpu, want), rel(cpu, want));
            eprintln!("{mode} θ = {deg}°: GPU {gpu:?}, CPU {cpu:?}, want {want:?}: {eg:.4}, {ec:.4}");
            assert!(
                eg < 0.01 && ec < 0.01,
                "{mode} at {deg}°: GPU {gpu:?} CPU {cpu:?}, want {want:?}"
            );
        }
    }
}

/// The light map's L0 (RGB) and each channel's L1 at the middle of the
/// plane's chart of a bake in `out`.
fn centre_l0_l1(out: &Path) -> ([f32; 3], [Vec3; 3]) {
    let bake = kiln_runtime::Bake::load(out).unwrap();
    let node = &bake.nodes[0];
    let lm = &bake.atlases[node.atlas];
    let [u, v] = node.atlas_uv([0.5, 0.5]);
    let s = lm.sample_bilinear(u, v);
    let l0 = [s[0], s[1], s[2]];
    (l0, lm.sample_l1(u, v, l0).expect("a directional bake"))
}

#[test]
fn a_tilted_normal_under_one_sun_follows_its_cosine() {
    // One directional light 45° from the normal, E⊥ = 3: the light map holds
    // E⊥·cos 45°/π. At the surface normal the directional bake reads exactly
    // that; tilted by ±15° and ±30° towards (+) or away from (−) the light the
    // answer is E⊥·max(n′·l, 0)/π. The reconstruction (sky + one light fitted
    // to L0 and L1) is exact for one light up to half floats (asserted within
    // 1 %); the linear L1 reading L0 + ¾·L1·(n′ − n), exact for the sky, is
    // far off here, and the test asserts the kept formula beats it at every tilt.
    let dir = tempfile::tempdir().unwrap();
    let to_light = Vec3::new(1.0, 1.0, 0.0).normalize();
    let light = Light::Directional {
        color: [1.0; 3],
        intensity: 3.0,
    };
    let scene = open_plane(dir.path(), Some((light, -to_light)), 16);
    let args = ["--resolution", "16", "--samples", "64", "--bounces", "0"];
    let none = dir.path().join("none");
    bake_ok(&scene, &none, &args);
    let out = dir.path().join("sh");
    let mut a = args.to_vec();
    a.extend(["--directional", "sh"]);
    bake_ok(&scene, &out, &a);
    let (flat, flat_cpu, _) = render_tilted(&none, None, true);
    let (at_n, at_n_cpu, _) = render_tilted(&out, None, true);
    // At the geometric normal: the non-directional bake's value (GPU against
    // GPU, CPU against CPU: the GPU reads half floats).
    assert!(
        rel(at_n, flat) < 1e-5 && rel(at_n_cpu, flat_cpu) < 1e-5,
        "{at_n:?} {at_n_cpu:?} vs {flat:?} {flat_cpu:?}"
    );
    let (l0, l1) = centre_l0_l1(&out);
    for deg in [0.0f32, 15.0, -15.0, 30.0, -30.0] {
        let (gpu, cpu, n) = render_tilted(&out, Some(deg), true);
        let want = 3.0 * n.dot(to_light).max(0.0) / PI;
        let linear: Vec3 = Vec3::from_array(std::array::from_fn(|c| {
            (l0[c] + 0.75 * l1[c].dot(n - Vec3::Y)).max(0.0)
        }));
        let (eg, ec, el) = (
            rel(gpu, Vec3::splat(want)),
            rel(cpu, Vec3::splat(want)),
            rel(linear, Vec3::splat(want)),
        );
        eprintln!(
            "tilt {deg:+}°: want {want:.4}, GPU {gpu:?} ({eg:.4}), CPU ({ec:.4}), linear L1 {linear:?} ({el:.4})"
        );
        assert!(
            eg < 0.01 && ec < 0.01,
            "tilt {deg}°: GPU {gpu:?} CPU {cpu:?} want {want}"
        );
        if deg != 0.0 {
            assert!(eg < el, "tilt {deg}°: the reconstruction ({eg}) beats linear L1 ({el})");
        }
    }
}

#[test]
fn l0_of_a_directional_bake_is_the_plain_bake_bit_for_bit() {
    // The demo room with every stage on (cache passes, footprints, denoiser):
    // L1 rides along, L0's bytes do not change; the L1 image is as wide as the
    // atlas with 1 (`mono-sh`) or 3 (`sh`) layers, finite, and named in
    // bake.json and the glTF's extras.
    let dir = tempfile::tempdir().unwrap();
    let scene = kiln_fixtures::demo_room();
    let path = write_scene(&scene, dir.path(), "demo.gltf");
    let args = ["--resolution", "64", "--samples", "32"];
    let none = dir.path().join("none");
    let mut a = args.to_vec();
    a.extend(["--directional", "none"]);
    bake_ok(&path, &none, &a);
    assert!(!none.join("lightmap-0-dir.exr").exists());
    let json = |p: &Path| -> serde_json::Value { serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap() };
    // `none` leaves bake.json as it was before directional maps existed.
    let m = json(&none.join("bake.json"));
    assert!(m["settings"].get("directional").is_none() && m.get("directional").is_none());
    // The default, `auto`: the demo has no normal maps, so no L1 either (and
    // the same light maps).
    let auto = dir.path().join("auto");
    bake_ok(&path, &auto, &args);
    assert!(!auto.join("lightmap-0-dir.exr").exists());
    let m = json(&auto.join("bake.json"));
    assert_eq!(
        (m["settings"]["directional"].as_str(), m.get("directional")),
        (Some("auto"), None)
    );
    assert_eq!(
        std::fs::read(none.join("lightmap-0.exr")).unwrap(),
        std::fs::read(auto.join("lightmap-0.exr")).unwrap()
    );
    for (mode, layers) in [("sh", 3), ("mono-sh", 1)] {
        let out = dir.path().join(mode);
        let mut a = args.to_vec();
        a.extend(["--directional", mode]);
        let bake = bake_ok(&path, &out, &a);
        for i in 0..bake.atlases.len() {
            let f = format!("lightmap-{i}.exr");
            assert_eq!(
                std::fs::read(none.join(&f)).unwrap(),
                std::fs::read(out.join(&f)).unwrap(),
                "{mode}: {f} differs from the plain bake"
            );
            let (w, h, l1) = kiln_scene::io::read_exr_rgba(&out.join(format!("lightmap-{i}-dir.exr"))).unwrap();
            let a = &bake.atlases[i];
            assert_eq!((w, h), (a.width, a.height * layers));
            assert!(l1.iter().flatten().all(|v| v.is_finite()));
            // |L1| ≤ L0 per channel: a mean of vectors no longer than their weights.
            let d = a.directional.as_ref().unwrap();
            let mut worst = 0.0f32;
            for (t, l0) in a.texels.iter().enumerate().filter(|(_, t)| t[3] == 1.0) {
                let l1: [Vec3; 3] = match d.mode {
                    kiln_runtime::DirectionalMode::Sh => std::array::from_fn(|c| {
                        Vec3::new(
                            d.texels[t][c],
                            d.texels[w * a.height + t][c],
                            d.texels[2 * w * a.height + t][c],
                        )
                    }),
                    kiln_runtime::DirectionalMode::MonoSh => kiln_runtime::mono_l1(
                        [l0[0], l0[1], l0[2]],
                        Vec3::new(d.texels[t][0], d.texels[t][1], d.texels[t][2]),
                    ),
                };
                for c in 0..3 {
                    worst = worst.max(l1[c].length() - l0[c] * (1.0 + 1e-5));
                }
            }
            assert!(worst <= 1e-6, "{mode}: |L1| exceeds L0 by {worst}");
        }
        let m = json(&out.join("bake.json"));
        assert_eq!(
            (&m["settings"]["directional"], &m["directional"]),
            (&mode.into(), &mode.into())
        );
        assert_eq!(m["atlases"][0]["directional"], "lightmap-0-dir.exr");
        let g = json(&out.join("demo.gltf"));
        assert_eq!(g["extras"]["kiln_lightmaps"]["atlases"][0]["directional"]["mode"], mode);
        let node = g["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| !n["extras"]["kiln_lightmap"].is_null())
            .unwrap();
        assert_eq!(node["extras"]["kiln_lightmap"]["directional"]["layers"], layers);
        validate(&out.join("demo.gltf"));
    }
}

#[test]
fn dark_texels_stay_finite_and_the_l1_files_are_checked() {
    // No light at all: L0 = 0 everywhere, so every division in the mono-sh
    // reading (L1 / luminance) and in the reconstruction meets 0. The maps and
    // the rendered image are finite (and black). `kiln check` covers the L1
    // image: a flipped byte fails it; a second bake with the same settings is
    // up to date, one with another mode is not.
    let dir = tempfile::tempdir().unwrap();
    let scene = open_plane(dir.path(), None, 8);
    for mode in ["mono-sh", "sh"] {
        let out = dir.path().join(mode);
        let args = ["--resolution", "8", "--samples", "8", "--directional", mode];
        bake_ok(&scene, &out, &args);
        let (gpu, cpu, _) = render_tilted(&out, Some(40.0), true);
        assert_eq!(
            (gpu, cpu),
            (Vec3::ZERO, Vec3::ZERO),
            "{mode}: a dark bake renders black"
        );
        let check = |what: &str| {
            kiln()
                .args(["check"])
                .arg(&out)
                .output()
                .map(|o| {
                    eprintln!("{mode} {what}: {}", String::from_utf8_lossy(&o.stdout));
                    o.status.success()
                })
                .unwrap()
        };
        assert!(check("as baked"));
        let manifest = out.join("bake.json");
        let stamp = || std::fs::metadata(&manifest).unwrap().modified().unwrap();
        let before = stamp();
        std::thread::sleep(std::time::Duration::from_millis(20));
        bake_ok(&scene, &out, &args);
        assert_eq!(stamp(), before, "{mode}: the same settings are up to date");
        let l1 = out.join("lightmap-0-dir.exr");
        let mut bytes = std::fs::read(&l1).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        std::fs::write(&l1, &bytes).unwrap();
        assert!(
            !check("with a flipped byte in the L1 image"),
            "{mode}: check sees the edited L1 file"
        );
    }
    // Another mode into the same directory replaces the bake: 3 layers now.
    let out = dir.path().join("mono-sh");
    bake_ok(
        &scene,
        &out,
        &["--resolution", "8", "--samples", "8", "--directional", "sh"],
    );
    let (_, h, _) = kiln_scene::io::read_exr_rgba(&out.join("lightmap-0-dir.exr")).unwrap();
    assert_eq!(h, 24);
}

#[test]
fn normal_mapped_panels_shade_like_the_geometry_column_under_baked_light() {
    // The Khronos NormalTangentMirrorTest: per row, a hemisphere of real
    // geometry and three flat panels whose normal maps draw the same
    // hemisphere (one with plain UVs, one mirrored in V, one in U: the
    // supplied tangents must be honoured). Baked with `sh` under a sky and a
    // sun from the upper left and drawn with no realtime light, every panel's
    // bump must be lit like the geometry beside it: on each of its four
    // slopes (± x, ± y, 0.06 from the centre of a bump of radius 0.1) the
    // difference of opposite slopes, over the centre's value, has the
    // geometry's sign and 0.5–2× its size (measured: 0.69–1.45×). With `--no-directional`
    // the panels are flat (< 10 % of the geometry's difference): the control.
    let dir = tempfile::tempdir().unwrap();
    let scene = mirror_test_with_sun(dir.path(), Vec3::new(0.55, -0.45, -0.7));
    let out = dir.path().join("out");
    let args = ["--resolution", "256", "--samples", "64", "--sky", "0.25,0.3,0.4"];
    let mut a = args.to_vec();
    a.extend(["--directional", "sh"]);
    bake_ok(&scene, &out, &a);
    let data = SceneData::load_baked(&out.join("mirror-sun.gltf")).unwrap();
    // Its 8-bit PNGs stay 8-bit in the runtime, and the base colour's level 0
    // is the file's own bytes (no decode and re-encode on the way to the GPU).
    assert!(
        data.images
            .iter()
            .all(|i| matches!(i.texels, ImageTexels::Rgba8 { .. }))
    );
    let base = &data.images[data.materials[0].base_color_texture.unwrap()];
    let png = image::open(dir.path().join("NormalTangentMirrorTest_BaseColor.png"))
        .unwrap()
        .to_rgba8();
    assert_eq!(kiln_runtime::mips::level0(base, Role::Color), png.into_raw());
    // The default, `auto`, sees the normal-mapped material: mono-sh.
    let auto = dir.path().join("auto");
    let bake = bake_ok(&scene, &auto, &["--resolution", "64", "--samples", "8"]);
    let mode = bake.atlases[0].directional.as_ref().map(|d| d.mode);
    assert_eq!(mode, Some(kiln_runtime::DirectionalMode::MonoSh));
    assert_eq!(bake.manifest["directional"], "mono-sh");
    let (w, h) = (512, 384);
    let camera = Camera::look_at(Vec3::new(0.0, -0.08, 4.0), Vec3::new(0.0, -0.08, 0.0), 0.7, 0.1, 10.0);
    let render = |directional: bool| {
        let frame = FrameParams {
            camera,
            aspect: w as f32 / h as f32,
            light: None,
            exposure: 1.0,
            directional,
            punctual: Vec::new(),
        };
        Headless::new()
            .unwrap()
            .render(&data, &frame, w, h, Filtering::default())
            .unwrap()
    };
    let (on, off) = (render(true), render(false));
    let vp = camera.view_proj(w as f32 / h as f32);
    // Luminance at a world point on the board (3×3 pixels around it).
    let lum = |img: &[[f32; 4]], p: Vec3| {
        let c = vp.project_point3(p);
        let (x, y) = (
            ((c.x + 1.0) * 0.5 * w as f32) as i64,
            ((1.0 - c.y) * 0.5 * h as f32) as i64,
        );
        let mut s = 0.0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let t = img[((y + dy) * w as i64 + x + dx) as usize];
                s += 0.2126 * t[0] + 0.7152 * t[1] + 0.0722 * t[2];
            }
        }
        s / 9.0
    };
    // (x, y) differences of opposite slopes over the centre's value.
    let slopes = |img: &[[f32; 4]], c: Vec3| {
        let (dx, dy) = (Vec3::X * 0.06, Vec3::Y * 0.06);
        let mid = lum(img, c).max(1e-6);
        (
            (lum(img, c + dx) - lum(img, c - dx)) / mid,
            (lum(img, c + dy) - lum(img, c - dy)) / mid,
        )
    };
    let mut report = Vec::new();
    for geometry_x in [-1.28f32, 0.30] {
        for row in [-0.8f32, -0.4, 0.0, 0.4, 0.8] {
            // Geometry: the top of the hemisphere at z = 0.08; panels: flat at z = 0.
            let (gx, gy) = slopes(&on, Vec3::new(geometry_x, row, 0.04));
            assert!(
                gx < -0.1 && gy > 0.1,
                "the sun from the upper left lights the geometry so: {gx} {gy}"
            );
            for (k, name) in [(1.0, "Normal"), (2.0, "V Mirror"), (3.0, "U Mirror")] {
                let c = Vec3::new(geometry_x + k * 0.325, row, 0.0);
                let (px, py) = slopes(&on, c);
                let (fx, fy) = slopes(&off, c);
                report.push(format!(
                    "{name} at ({:.2}, {row}): directional ({px:+.3}, {py:+.3}), geometry ({gx:+.3}, {gy:+.3}), L0 only ({fx:+.3}, {fy:+.3})",
                    c.x
                ));
                let (rx, ry) = (px / gx, py / gy);
                let ok = (0.5..2.0).contains(&rx)
                    && (0.5..2.0).contains(&ry)
                    && fx.abs() < 0.1 * gx.abs()
                    && fy.abs() < 0.1 * gy.abs();
                assert!(ok, "{}", report.last().unwrap());
            }
        }
    }
    eprintln!("{}", report.join("\n"));
    // The picture: L0 only (left) and directional (right).
    let mut both = vec![[0.0f32; 4]; (2 * w * h) as usize];
    for y in 0..h as usize {
        for x in 0..w as usize {
            both[y * 2 * w as usize + x] = off[y * w as usize + x];
            both[y * 2 * w as usize + w as usize + x] = on[y * w as usize + x];
        }
    }
    kiln_runtime::offscreen::write_image(
        &test_output_dir().join("normal-tangent-mirror-directional.png"),
        2 * w,
        h,
        &both,
    )
    .unwrap();
}

#[test]
fn a_broken_l1_image_is_a_clear_error_in_the_runtime() {
    // The runtime validates the L1 image before using it: one of the wrong
    // size, one holding NaN, and a missing one are errors naming the file,
    // from `kiln preview` too (exit 1, nothing written), never a panic.
    let dir = tempfile::tempdir().unwrap();
    let scene = open_plane(dir.path(), None, 8);
    let out = dir.path().join("out");
    bake_ok(
        &scene,
        &out,
        &[
            "--resolution",
            "8",
            "--samples",
            "4",
            "--sky",
            "1,1,1",
            "--directional",
            "sh",
        ],
    );
    let l1 = out.join("lightmap-0-dir.exr");
    let good = std::fs::read(&l1).unwrap();
    let exr = |w: u32, h: u32, v: f32| kiln_bake::io::image::exr_bytes(w, h, &vec![[v; 4]; (w * h) as usize]).unwrap();
    for (bytes, says) in [
        (Some(exr(8, 8, 0.0)), "not 3 layers"),
        (Some(exr(8, 24, f32::NAN)), "NaN or Inf"),
        (None, "cannot read"),
    ] {
        match &bytes {
            Some(b) => std::fs::write(&l1, b).unwrap(),
            None => std::fs::remove_file(&l1).unwrap(),
        }
        let err = SceneData::load_baked(&out.join("plane.gltf")).unwrap_err().to_string();
        assert!(err.contains("lightmap-0-dir.exr") && err.contains(says), "{err}");
        let img = dir.path().join("view.png");
        let o = kiln()
            .arg("preview")
            .arg(out.join("plane.gltf"))
            .arg("--out")
            .arg(&img)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(1) && stderr.contains(says), "{stderr}");
        assert!(!img.exists());
    }
    std::fs::write(&l1, good).unwrap();
    assert!(SceneData::load_baked(&out.join("plane.gltf")).is_ok());
}
