//! Kiln bakes in three.js, in a real browser: tools/threejs/render.mjs draws the
//! demo bake with `applyKilnLightmaps` (tools/threejs/kiln-lightmaps.js) in
//! headless Chromium (SwiftShader WebGL), from the camera `kiln preview` uses,
//! and the two pictures must agree over the pixels both cover: 8-bit mean
//! absolute difference ≤ 2 and 99th percentile ≤ 8 (of each pixel's largest
//! channel difference), for the EXR atlas and its RGBM and KTX2 copies, and
//! for a directional bake of the NormalTangentMirrorTest. The
//! tolerance covers what legitimately differs between two rasterisers:
//! edge pixels (no MSAA in either, different coverage rules), half-float
//! filtering in WebGL against Kiln's Rgba16Float, and 8-bit rounding. On
//! failure the diff image goes to target/test-output/threejs-<encoding>-diff.png.

use crate::common::*;
use glam::Vec3;
use std::path::{Path, PathBuf};

const VIEW: [&str; 6] = ["0,1.5,5.6", "0,1.5,0", "49", "480", "360", "0.01"];

fn three(gltf: &Path, out: &Path, encoding: &str, lambert: bool) {
    three_from(gltf, out, &VIEW, &["--encoding", encoding], lambert)
}

/// render.mjs from `view` (camera, look, fov, width, height, near) with `extra` flags.
fn three_from(gltf: &Path, out: &Path, view: &[&str; 6], extra: &[&str], lambert: bool) {
    let tools = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/threejs");
    let chromium = std::env::var_os("CHROMIUM").map_or(PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    assert!(
        chromium.exists()
            && tools.join("node_modules/three").is_dir()
            && tools.join("node_modules/puppeteer-core").is_dir(),
        "the three.js test needs Debian's chromium ({}) and `npm ci --prefix tools/threejs`: `bash .ci/run` installs both",
        chromium.display()
    );
    let script = tools.join("render.mjs");
    let mut c = std::process::Command::new("node");
    c.arg(&script).arg("--gltf").arg(gltf).arg("--out").arg(out);
    c.args([
        "--camera", view[0], "--look", view[1], "--fov", view[2], "--width", view[3], "--height", view[4],
    ]);
    c.args(extra);
    if lambert {
        c.arg("--lambert");
    }
    let o = c.output().expect("node runs (bash .ci/run installs it)");
    assert!(
        o.status.success(),
        "render.mjs ({extra:?}): {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The demo baked into `d/bake` with `args`, and its `kiln preview` from
/// [`VIEW`]: (the bake's glTF, the preview PNG).
fn bake_and_preview(d: &Path, args: &[&str]) -> (PathBuf, PathBuf) {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    bake_ok(&demo, &d.join("bake"), args);
    let (gltf, preview) = (d.join("bake/demo.gltf"), d.join("preview.png"));
    kiln_preview(&gltf, &preview);
    (gltf, preview)
}

fn kiln_preview(gltf: &Path, out: &Path) {
    kiln_preview_from(gltf, out, &VIEW, &[])
}

/// (mean absolute difference over covered channels, 99th percentile of each
/// covered pixel's largest channel difference, covered pixels), and the diff image.
fn compare(a: &image::RgbaImage, b: &image::RgbaImage) -> (f64, u8, usize, image::RgbImage) {
    assert_eq!(a.dimensions(), b.dimensions());
    let mut diff = image::RgbImage::new(a.width(), a.height());
    let (mut sum, mut n, mut worst) = (0u64, 0usize, Vec::new());
    for (x, y, pa) in a.enumerate_pixels() {
        let pb = b.get_pixel(x, y);
        if pa[3] < 255 || pb[3] < 255 {
            continue;
        }
        let d: [u8; 3] = std::array::from_fn(|k| pa[k].abs_diff(pb[k]));
        sum += d.iter().map(|&v| v as u64).sum::<u64>();
        n += 1;
        worst.push(*d.iter().max().unwrap());
        diff.put_pixel(x, y, image::Rgb(d.map(|v| v.saturating_mul(16))));
    }
    worst.sort_unstable();
    let p99 = worst
        .get((worst.len().saturating_sub(1)) * 99 / 100)
        .copied()
        .unwrap_or(255);
    (sum as f64 / (3 * n.max(1)) as f64, p99, n, diff)
}

#[test]
fn the_demo_bake_in_three_js_matches_kiln_preview() {
    let d = tempfile::tempdir().unwrap();
    let (gltf, preview) = bake_and_preview(
        d.path(),
        &["--resolution", "256", "--samples", "16", "--encoding", "rgbm,ktx2"],
    );
    // The demo draws one mesh at two nodes with different scale_offset: the
    // helper's per-node transform is what puts the second box's light right.
    let g: serde_json::Value = serde_json::from_slice(&std::fs::read(&gltf).unwrap()).unwrap();
    let node = |name: &str| {
        g["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["name"] == name)
            .unwrap()
            .clone()
    };
    let (a, b) = (node("short_box_a"), node("short_box_b"));
    assert_eq!(a["mesh"], b["mesh"]);
    assert_ne!(
        a["extras"]["kiln_lightmap"]["scale_offset"],
        b["extras"]["kiln_lightmap"]["scale_offset"]
    );
    let reference = rgba(&preview);
    let mut report = Vec::new();
    for encoding in ["exr", "rgbm", "ktx2"] {
        let shot = d.path().join(format!("three-{encoding}.png"));
        three(&gltf, &shot, encoding, true);
        let (mad, p99, n, diff) = compare(&reference, &rgba(&shot));
        report.push(format!("{encoding}: MAD {mad:.2}, p99 {p99}, {n} pixels"));
        if !(mad <= 2.0 && p99 <= 8 && n > 100_000) {
            diff.save(test_output_dir().join(format!("threejs-{encoding}-diff.png")))
                .unwrap();
            std::fs::copy(&shot, test_output_dir().join(format!("threejs-{encoding}.png"))).unwrap();
            std::fs::copy(&preview, test_output_dir().join("threejs-preview.png")).unwrap();
            panic!("three.js ({encoding}) differs from kiln preview: MAD {mad:.2}, p99 {p99}, {n} covered pixels");
        }
    }
    // three.js's own MeshStandardMaterial (no --lambert) takes its Fresnel share
    // out of the light map's diffuse and adds part back as multi-scattered
    // specular: measured, not held to the Lambertian tolerance.
    let shot = d.path().join("three-standard.png");
    three(&gltf, &shot, "exr", false);
    let (mad, p99, n, _) = compare(&reference, &rgba(&shot));
    report.push(format!(
        "exr with MeshStandardMaterial: MAD {mad:.2}, p99 {p99}, {n} pixels"
    ));
    eprintln!("three.js vs kiln preview: {}", report.join("; "));
    // Side by side for a person: kiln preview left, three.js (EXR) right.
    let three_exr = rgba(&d.path().join("three-exr.png"));
    let (w, h) = reference.dimensions();
    let mut both = image::RgbImage::new(2 * w, h);
    for (x, y, p) in both.enumerate_pixels_mut() {
        let q = if x < w {
            reference.get_pixel(x, y)
        } else {
            three_exr.get_pixel(x - w, y)
        };
        // Over black: uncovered pixels are transparent in both.
        *p = image::Rgb([0, 1, 2].map(|k| (q[k] as u32 * q[3] as u32 / 255) as u8));
    }
    both.save(test_output_dir().join("threejs-vs-preview.png")).unwrap();
}

#[test]
fn the_three_js_helper_leaves_unbaked_nodes_alone_and_gives_each_instance_its_own_map() {
    // Baked with --only room,short_box_a: short_box_b draws the same mesh (and
    // material) as short_box_a but has no kiln_lightmap. Kiln's runtime draws it
    // unlit (black: no realtime light); three.js must too, so the helper may not
    // change the shared material in place, and must skip nodes without the extras.
    let d = tempfile::tempdir().unwrap();
    let (gltf, preview) = bake_and_preview(
        d.path(),
        &["--resolution", "128", "--samples", "8", "--only", "room", "short_box_a"],
    );
    let g: serde_json::Value = serde_json::from_slice(&std::fs::read(&gltf).unwrap()).unwrap();
    let b = g["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == "short_box_b")
        .unwrap();
    assert!(b["extras"].get("kiln_lightmap").is_none(), "short_box_b is not baked");
    let shot = d.path().join("three.png");
    three(&gltf, &shot, "exr", true);
    let (mad, p99, n, diff) = compare(&rgba(&preview), &rgba(&shot));
    if !(mad <= 2.0 && p99 <= 8) {
        diff.save(test_output_dir().join("threejs-only-diff.png")).unwrap();
        panic!("three.js differs from kiln preview with unbaked nodes: MAD {mad:.2}, p99 {p99}, {n} pixels");
    }
}

#[test]
fn a_directional_bake_in_three_js_matches_kiln_preview() {
    // The NormalTangentMirrorTest baked with `sh` and with `mono-sh` under a
    // sky and a sun, no realtime light: three.js (applyKilnLightmaps patching
    // its light-map chunk, Lambert) against `kiln preview` from the front, to
    // the demo's tolerance. The control: three.js reading L0 alone
    // (`--no-directional`) is far off, because the normal-mapped panels are
    // flat without L1.
    let d = tempfile::tempdir().unwrap();
    let scene = mirror_test_with_sun(d.path(), glam::Vec3::new(0.55, -0.45, -0.7));
    let view = ["0,-0.08,4", "0,-0.08,0", "40", "480", "360", "0.01"];
    let mut report = Vec::new();
    for mode in ["sh", "mono-sh"] {
        let out = d.path().join(mode);
        bake_ok(
            &scene,
            &out,
            &[
                "--resolution",
                "256",
                "--samples",
                "32",
                "--sky",
                "0.25,0.3,0.4",
                "--directional",
                mode,
            ],
        );
        let gltf = out.join("mirror-sun.gltf");
        let preview = d.path().join(format!("preview-{mode}.png"));
        kiln_preview_from(&gltf, &preview, &view, &[]);
        let shot = d.path().join(format!("three-{mode}.png"));
        three_from(&gltf, &shot, &view, &[], true);
        let (mad, p99, n, diff) = compare(&rgba(&shot), &rgba(&preview));
        report.push(format!("{mode}: MAD {mad:.2}, p99 {p99}, {n} pixels"));
        if mad > 2.0 || p99 > 8 {
            diff.save(test_output_dir().join(format!("threejs-{mode}-diff.png")))
                .unwrap();
            std::fs::copy(&shot, test_output_dir().join(format!("threejs-{mode}.png"))).unwrap();
            std::fs::copy(&preview, test_output_dir().join(format!("threejs-{mode}-preview.png"))).unwrap();
            panic!("three.js ({mode}) differs from kiln preview: {}", report.join("; "));
        }
        let flat = d.path().join(format!("three-{mode}-l0.png"));
        three_from(&gltf, &flat, &view, &["--no-directional"], true);
        let (mad_l0, p99_l0, _, _) = compare(&rgba(&flat), &rgba(&preview));
        report.push(format!("{mode}, three.js without L1: MAD {mad_l0:.2}, p99 {p99_l0}"));
        assert!(
            p99_l0 > 3 * p99.max(4),
            "without L1 three.js must differ: {}",
            report.join("; ")
        );
    }
    eprintln!("{}", report.join("\n"));
}

#[test]
fn a_mixed_sun_drawn_by_three_js_over_baked_indirect_light_matches_the_baked_sun() {
    // The consistency test of mixed lighting in a real engine: three.js draws a
    // mixed sun with its own PCF shadow map over the baked-indirect light map;
    // the picture must match the fully baked light map (the sun in the bake) on
    // the lit pixels: relative difference 2 % mean and 5 % at the 95th
    // percentile (the bound), and the sun–shadow boundary within 1.5
    // pixels (the pixels whose class differs lie next to the baked image's
    // boundary).
    let d = tempfile::tempdir().unwrap();
    let args = ["--resolution", "128", "--samples", "64", "--denoise", "off"];
    bake_baked_and_mixed(d.path(), mixed_sun_scene, &args);
    let view: [&str; 6] = ["0,5,4", "0,0,0", "40", "480", "360", "0.1"];
    let shot = |bake: &str, lights: bool, out: &str| {
        let p = d.path().join(out);
        let extra: &[&str] = if lights { &["--lights"] } else { &[] };
        three_from(
            &d.path().join(bake).join(format!("{bake}.gltf")),
            &p,
            &view,
            extra,
            true,
        );
        rgba(&p)
    };
    let b = shot("baked", false, "baked.png");
    let m = shot("mixed", true, "mixed.png");
    let i = shot("mixed", false, "indirect.png");
    for f in ["baked", "mixed", "indirect"] {
        std::fs::copy(
            d.path().join(format!("{f}.png")),
            test_output_dir().join(format!("threejs-mixed-sun-{f}.png")),
        )
        .unwrap();
    }
    let c = mixed_consistency(&b, &m, &i, MIXED_SUN_DIRECT);
    eprintln!("mixed sun in three.js: {c:?}");
    c.assert_within_bounds();
}

#[test]
fn a_three_js_light_probe_takes_kiln_sh_as_it_is() {
    // A light-probe node 0.6 above a plane of albedo 0.5 under a uniform sky
    // with a red wall behind it; three.js lights a Lambert sphere of albedo 0.8
    // at the node with THREE.LightProbe(the node's 27 numbers), and each pixel
    // must be 0.8·E(n)/π with E = kiln_scene's SH irradiance at the sphere's
    // normal there: the same order, normalisation and convolution. 8-bit:
    // mean ≤ 1 level, every pixel ≤ 3 (silhouette pixels, within 1.5 px of
    // the edge, left out).
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::Scene::default();
    let grey = s.material("grey", [0.5; 3], [0.0; 3]);
    let red = s.material("red", [0.8, 0.1, 0.1], [0.0; 3]);
    let m = plane(&mut s, 6.0, grey);
    s.node("floor", m, Vec3::ZERO);
    let mut wall = kiln_fixtures::Prim {
        material: red,
        ..Default::default()
    };
    wall.quad(Vec3::new(0.0, 1.5, -1.5), Vec3::X * 3.0, Vec3::Y * 1.5);
    let w = s.mesh("wall", vec![wall]);
    s.node("wall", w, Vec3::ZERO);
    let centre = Vec3::new(0.2, 0.6, 0.1);
    s.nodes.push(kiln_fixtures::Node {
        name: "ball".into(),
        translation: centre,
        extras: Some(serde_json::json!({"kiln": {"probe": "light"}})),
        ..Default::default()
    });
    s.pack(64, 2);
    let scene = write_scene(&s, d.path(), "room.gltf");
    let args = [
        "--resolution",
        "64",
        "--samples",
        "16",
        "--sky",
        "1,1,1",
        "--probes",
        "--probe-samples",
        "8192",
    ];
    bake_ok(&scene, &d.path().join("b"), &args);
    let probes = kiln_runtime::scene::ProbeData::load(&d.path().join("b/probes.json")).unwrap();
    let sh = probes.file.points[0].sh;
    // A light that a wrong order or normalisation would show: twice as bright
    // from above as from below, and red from the wall's side.
    let e = |n: Vec3| kiln_scene::probes::sh_irradiance(&sh, n);
    assert!(
        e(Vec3::Y).y > 1.5 * e(Vec3::NEG_Y).y,
        "{} {}",
        e(Vec3::Y),
        e(Vec3::NEG_Y)
    );
    assert!(e(Vec3::NEG_Z).x > 1.1 * e(Vec3::NEG_Z).y, "{}", e(Vec3::NEG_Z));
    let (camera, look) = (Vec3::new(1.2, 1.3, 2.2), centre);
    let r = 0.35f32;
    let view = [
        &format!("{},{},{}", camera.x, camera.y, camera.z)[..],
        &format!("{},{},{}", look.x, look.y, look.z)[..],
        "30",
        "200",
        "160",
        "0.05",
    ];
    let out = d.path().join("three.png");
    let probe = format!("{},{},{},{r}", centre.x, centre.y, centre.z);
    three_from(&d.path().join("b/room.gltf"), &out, &view, &["--probe", &probe], false);
    std::fs::copy(&out, test_output_dir().join("threejs-light-probe.png")).unwrap();
    let img = rgba(&out);
    let cam = kiln_runtime::camera::Camera::look_at(camera, look, 30f32.to_radians(), 0.05, 100.0);
    let (mut n, mut sum, mut worst) = (0usize, 0.0f64, 0u8);
    for (x, y, p) in img.enumerate_pixels() {
        let dir = cam.ray(x as f32 + 0.5, y as f32 + 0.5, img.width(), img.height());
        // The ray against the sphere; skip misses and pixels near the silhouette.
        let oc = camera - centre;
        let b = oc.dot(dir);
        let off_axis = (oc.length_squared() - b * b).max(0.0).sqrt();
        let pixel = 2.0 * 15f32.to_radians().tan() * oc.length() / img.height() as f32;
        if off_axis > r - 1.5 * pixel {
            continue;
        }
        let hit = camera + dir * (-b - (r * r - off_axis * off_axis).sqrt());
        let normal = (hit - centre).normalize();
        let e = kiln_scene::probes::sh_irradiance(&sh, normal);
        let want: [u8; 3] = std::array::from_fn(|k| {
            (kiln_scene::texture::linear_to_srgb(0.8 * e[k] / std::f32::consts::PI) * 255.0).round() as u8
        });
        let diff = (0..3).map(|k| p[k].abs_diff(want[k])).max().unwrap();
        sum += diff as f64;
        worst = worst.max(diff);
        n += 1;
    }
    let mean = sum / n as f64;
    eprintln!("three.js light probe: {n} sphere pixels, mean {mean:.3} levels, worst {worst}");
    assert!(n > 3000, "the sphere covers the picture ({n})");
    assert!(mean <= 1.0 && worst <= 3, "mean {mean:.3}, worst {worst}");
}
