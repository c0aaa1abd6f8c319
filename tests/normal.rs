//! `kiln bake normal` end to end: analytic height fields, high→low bakes of
//! spheres, the written low-poly glTF, and bad input.

use crate::common::*;
use glam::{DVec3, Vec3};
use kiln_fixtures::{Prim, Scene};
use std::path::Path;

fn run(args: &[&str]) -> std::process::Output {
    kiln()
        .args(["bake", "normal", "--quiet"])
        .args(args)
        .output()
        .expect("kiln runs")
}

fn run_ok(args: &[&str]) {
    let o = run(args);
    assert!(
        o.status.success(),
        "kiln failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Decode a normal-map PNG (8 or 16 bit) to unit vectors.
fn decode(path: &Path) -> (u32, u32, Vec<Vec3>) {
    let img = image::open(path).unwrap().to_rgb16();
    let (w, h) = img.dimensions();
    let n = img
        .pixels()
        .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 65535.0 * 2.0 - 1.0)
        .map(|v| v.normalize())
        .collect();
    (w, h, n)
}

fn angle(a: Vec3, b: Vec3) -> f64 {
    let (a, b) = (a.as_dvec3(), b.as_dvec3());
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

/// 16-bit PNG of h = ½ + ½ sin(2πx/p) sin(2πy/p).
fn sine_png(path: &Path, n: u32, p: f64) {
    let w = 2.0 * std::f64::consts::PI / p;
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(n, n, |x, y| {
        image::Luma([((0.5 + 0.5 * (w * x as f64).sin() * (w * y as f64).sin()) * 65535.0).round() as u16])
    });
    img.save(path).unwrap();
}

fn sine_normal(x: f64, y: f64, n: f64, p: f64, d: f64, y_down: bool) -> Vec3 {
    let w = 2.0 * std::f64::consts::PI / p;
    let (gx, gr) = (
        0.5 * w * (w * x).cos() * (w * y).sin(),
        0.5 * w * (w * x).sin() * (w * y).cos(),
    );
    let k = d * n; // size 1
    DVec3::new(-k * gx, if y_down { -k * gr } else { k * gr }, 1.0)
        .normalize()
        .as_vec3()
}

#[test]
fn height_map_to_normal_map_matches_the_analytic_normals() {
    // The reference field through the CLI, 16-bit in and out: the default
    // kernel's mean error stays under 0.05° (library: 0.001°, plus 16-bit output
    // quantisation ≤ 0.0015°); Sobel lands near its 1.07°; --y-down flips green.
    let d = tempfile::tempdir().unwrap();
    let h = d.path().join("h.png");
    sine_png(&h, 256, 16.0);
    let mean_err = |out: &Path, y_down: bool| {
        let (w, _, n) = decode(out);
        let mut s = 0.0;
        for (i, v) in n.iter().enumerate() {
            s += angle(
                *v,
                sine_normal(
                    (i % w as usize) as f64,
                    (i / w as usize) as f64,
                    256.0,
                    16.0,
                    0.01,
                    y_down,
                ),
            );
        }
        s / n.len() as f64
    };
    let out = d.path().join("n.png");
    run_ok(&[
        "--height",
        h.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--height-scale",
        "0.01",
        "--bits",
        "16",
    ]);
    let e = mean_err(&out, false);
    assert!(e < 0.05, "accurate: {e}°");
    let sob = d.path().join("sobel.png");
    run_ok(&[
        "--height",
        h.to_str().unwrap(),
        "--out",
        sob.to_str().unwrap(),
        "--height-scale",
        "0.01",
        "--bits",
        "16",
        "--kernel",
        "sobel",
    ]);
    let e = mean_err(&sob, false);
    assert!((e / 1.073 - 1.0).abs() < 0.05, "sobel: {e}°");
    let dx = d.path().join("dx.png");
    run_ok(&[
        "--height",
        h.to_str().unwrap(),
        "--out",
        dx.to_str().unwrap(),
        "--height-scale",
        "0.01",
        "--bits",
        "16",
        "--y-down",
    ]);
    let e = mean_err(&dx, true);
    assert!(e < 0.05, "y-down: {e}°");
}

#[test]
fn flat_height_gives_exactly_128_128_255_and_mips_and_xy_are_written() {
    let d = tempfile::tempdir().unwrap();
    let h = d.path().join("flat.png");
    image::GrayImage::from_pixel(64, 32, image::Luma([77]))
        .save(&h)
        .unwrap();
    let out = d.path().join("flat_n.png");
    run_ok(&[
        "--height",
        h.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mips",
        "--wrap",
        "clamp",
    ]);
    let img = image::open(&out).unwrap();
    assert!(matches!(img, image::DynamicImage::ImageRgb8(_)), "8-bit RGB by default");
    assert!(img.to_rgb8().pixels().all(|p| p.0 == [128, 128, 255]));
    // MIP levels 32×16 … 1×1, each flat too.
    for (k, (w, hh)) in [(32, 16), (16, 8), (8, 4), (4, 2), (2, 1), (1, 1)].iter().enumerate() {
        let m = image::open(d.path().join(format!("flat_n.mip{}.png", k + 1)))
            .unwrap()
            .to_rgb8();
        assert_eq!(m.dimensions(), (*w, *hh));
        assert!(m.pixels().all(|p| p.0 == [128, 128, 255]));
    }
    assert!(!d.path().join("flat_n.mip7.png").exists());
    // xy: R, G as in xyz, B = 0.
    let s = d.path().join("s.png");
    sine_png(&s, 64, 16.0);
    let (a, b) = (d.path().join("xyz.png"), d.path().join("xy.png"));
    run_ok(&[
        "--height",
        s.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--height-scale",
        "0.05",
    ]);
    run_ok(&[
        "--height",
        s.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--height-scale",
        "0.05",
        "--format",
        "xy",
    ]);
    let (a, b) = (image::open(&a).unwrap().to_rgb8(), image::open(&b).unwrap().to_rgb8());
    assert!(
        a.pixels()
            .zip(b.pixels())
            .all(|(p, q)| p[0] == q[0] && p[1] == q[1] && q[2] == 0)
    );
}

fn sphere_scene(r: f32, seg: u32, rings: u32) -> Scene {
    let mut s = Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mut p = Prim {
        material: m,
        ..Default::default()
    };
    p.sphere(Vec3::ZERO, r, seg, rings);
    let mesh = s.mesh("sphere", vec![p]);
    s.node("sphere", mesh, Vec3::ZERO);
    s
}

#[test]
fn high_to_low_sphere_through_the_cli_with_every_output() {
    let d = tempfile::tempdir().unwrap();
    let high = write_scene(&sphere_scene(1.0, 192, 96), d.path(), "high.gltf");
    let low = write_scene(&sphere_scene(1.0, 24, 12), d.path(), "low.glb");
    let out = d.path().join("sphere_n.png");
    let (disp, ao, miss) = (
        d.path().join("disp.exr"),
        d.path().join("ao.png"),
        d.path().join("miss.png"),
    );
    run_ok(&[
        "--high",
        high.to_str().unwrap(),
        "--low",
        low.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resolution",
        "128",
        "--space",
        "object",
        "--samples",
        "1",
        "--bits",
        "16",
        "--write-mesh",
        "--height-out",
        disp.to_str().unwrap(),
        "--ao-out",
        ao.to_str().unwrap(),
        "--miss-mask",
        miss.to_str().unwrap(),
    ]);
    // Object space on a sphere: the map holds the outward direction of each texel's
    // surface point. With the fixture's lat–long UVs, texel (x, y) lies at
    // φ = 2π(x+½)/128, θ = π(y+½)/128 (the low-poly is inscribed, so the exact point
    // differs by < 0.5° of arc from that direction). Mean error < 0.5°.
    let (w, _, n) = decode(&out);
    let mut s = 0.0;
    let mut c = 0;
    for (i, v) in n.iter().enumerate() {
        let (x, y) = ((i % w as usize) as f32, (i / w as usize) as f32);
        let (th, ph) = (
            std::f32::consts::PI * (y + 0.5) / 128.0,
            2.0 * std::f32::consts::PI * (x + 0.5) / 128.0,
        );
        if !(0.2..2.94).contains(&th) {
            continue; // pole rows: texels straddle the fan of degenerate-UV triangles
        }
        let exact = Vec3::new(th.sin() * ph.cos(), th.cos(), -th.sin() * ph.sin());
        s += angle(*v, exact);
        c += 1;
    }
    assert!(s / (c as f64) < 0.5, "object-space mean error {}°", s / c as f64);
    // Every side output exists; nothing missed; AO of a lone convex sphere is 1.
    let m = image::open(&miss).unwrap().to_luma8();
    assert!(m.pixels().all(|p| p[0] == 0), "no misses");
    let a = image::open(&ao).unwrap().to_luma8();
    assert!(
        a.pixels().all(|p| p[0] == 255),
        "a convex sphere does not occlude itself"
    );
    assert!(disp.exists());
    // The written low-poly carries TANGENT and passes the Khronos validator.
    let gl = d.path().join("sphere_n.gltf");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&gl).unwrap()).unwrap();
    assert!(doc["meshes"][0]["primitives"][0]["attributes"]["TANGENT"].is_u64());
    validate(&gl);
}

#[test]
fn self_bake_through_the_cli_is_flat_everywhere() {
    let d = tempfile::tempdir().unwrap();
    let s = write_scene(&sphere_scene(1.0, 32, 16), d.path(), "s.gltf");
    let out = d.path().join("flat.png");
    run_ok(&[
        "--high",
        s.to_str().unwrap(),
        "--low",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resolution",
        "64",
    ]);
    let img = image::open(&out).unwrap().to_rgb8();
    assert!(
        img.pixels().all(|p| p.0 == [128, 128, 255]),
        "tangent-space self-bake is flat, gutters included"
    );
}

fn assert_fails_cleanly(args: &[&str], out: &Path, needles: &[&str]) {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted: {args:?}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
    assert!(!out.exists(), "{} was written", out.display());
    let dir = out.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("kiln-tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn bad_normal_inputs_fail_cleanly_and_write_nothing() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("n.png");
    let o = out.to_str().unwrap();
    assert_fails_cleanly(
        &["--height", "/no/such.png", "--out", o],
        &out,
        &["/no/such.png", "cannot read"],
    );
    let junk = d.path().join("junk.png");
    std::fs::write(&junk, b"\x89PNG not really").unwrap();
    assert_fails_cleanly(
        &["--height", junk.to_str().unwrap(), "--out", o],
        &out,
        &["junk.png", "cannot decode"],
    );
    let nan = d.path().join("nan.exr");
    let mut px = vec![[0.5f32; 4]; 16];
    px[3][0] = f32::NAN;
    kiln_bake::io::image::write_exr(&nan, 4, 4, &px).unwrap();
    assert_fails_cleanly(
        &["--height", nan.to_str().unwrap(), "--out", o],
        &out,
        &["nan.exr", "NaN"],
    );
    let high = write_scene(&sphere_scene(1.0, 16, 8), d.path(), "high.gltf");
    let mut no_uv = sphere_scene(1.0, 16, 8);
    no_uv.meshes[0].1[0].uv0.clear();
    let no_uv = write_scene(&no_uv, d.path(), "no_uv.gltf");
    assert_fails_cleanly(
        &[
            "--high",
            high.to_str().unwrap(),
            "--low",
            no_uv.to_str().unwrap(),
            "--out",
            o,
        ],
        &out,
        &["no_uv.gltf", "primitive 0", "TEXCOORD_0"],
    );
    let mut no_n = sphere_scene(1.0, 16, 8);
    no_n.meshes[0].1[0].normals.clear();
    let no_n = write_scene(&no_n, d.path(), "no_n.gltf");
    assert_fails_cleanly(
        &[
            "--high",
            high.to_str().unwrap(),
            "--low",
            no_n.to_str().unwrap(),
            "--out",
            o,
        ],
        &out,
        &["no_n.gltf", "NORMAL"],
    );
    assert_fails_cleanly(&["--high", high.to_str().unwrap(), "--out", o], &out, &["--low"]);
}

#[test]
fn unchanged_normal_bakes_are_up_to_date_and_edits_rebake() {
    // Height and mesh modes record their inputs, settings and outputs in
    // <out stem>.bake.json; a rerun with nothing changed writes nothing, says
    // "up to date" and takes well under a second. Editing an input, changing a
    // setting, deleting an output or --force bakes again.
    let d = tempfile::tempdir().unwrap();
    let h = d.path().join("h.png");
    sine_png(&h, 64, 16.0);
    let out = d.path().join("n.png");
    let args = [
        "--height",
        h.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mips",
    ];
    run_ok(&args);
    assert!(d.path().join("n.bake.json").is_file());
    let stamp = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let before = stamp(&out);
    std::thread::sleep(std::time::Duration::from_millis(20));
    let rerun = |extra: &[&str]| {
        let t = std::time::Instant::now();
        let o = kiln().args(["bake", "normal"]).args(args).args(extra).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            String::from_utf8_lossy(&o.stdout).contains("up to date"),
            t.elapsed().as_secs_f64(),
        )
    };
    let (skipped, secs) = rerun(&[]);
    assert!(skipped && secs < 1.0, "up to date in {secs} s");
    assert_eq!(stamp(&out), before, "nothing rewritten");
    assert!(!rerun(&["--force"]).0);
    assert!(!rerun(&["--kernel", "sobel"]).0, "a changed setting rebakes");
    assert!(rerun(&["--kernel", "sobel"]).0);
    std::fs::remove_file(d.path().join("n.mip3.png")).unwrap();
    assert!(!rerun(&["--kernel", "sobel"]).0, "a missing output rebakes");
    sine_png(&h, 64, 8.0);
    assert!(!rerun(&["--kernel", "sobel"]).0, "an edited height map rebakes");

    // Mesh mode: the scenes' files are the inputs.
    let s = write_scene(&sphere_scene(1.0, 32, 16), d.path(), "s.gltf");
    let mout = d.path().join("m.png");
    let margs = [
        "--high",
        s.to_str().unwrap(),
        "--low",
        s.to_str().unwrap(),
        "--out",
        mout.to_str().unwrap(),
        "--resolution",
        "64",
    ];
    run_ok(&margs);
    let o = kiln().args(["bake", "normal"]).args(margs).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("up to date"));
    std::fs::write(d.path().join("s.bin"), b"changed").unwrap();
    let o = kiln().args(["bake", "normal"]).args(margs).output().unwrap();
    assert!(
        !o.status.success() || !String::from_utf8_lossy(&o.stdout).contains("up to date"),
        "an edited buffer is not up to date"
    );
}
