//! `kiln bake normal` end to end: analytic height fields, high→low bakes of
//! spheres, the written low-poly glTF, and bad input.

use crate::common::*;
use glam::{DVec3, Vec3};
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
    // A search distance that would find nothing is an error, not a map of misses.
    let h = high.to_str().unwrap();
    assert_fails_cleanly(
        &["--high", h, "--low", h, "--out", o, "--max-distance", "0"],
        &out,
        &["--max-distance", "positive"],
    );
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

/// The analytic normal of `sine:fx,fy` at texel (x, y) of an n² map: the field
/// h = ½ + ½ sin(2π·fx·u) sin(2π·fy·v) at the texel centre, written out again here.
fn procedural_sine_normal(x: u32, y: u32, n: u32, f: (f64, f64), size: f64, scale: f64) -> Vec3 {
    let (u, v) = ((x as f64 + 0.5) / n as f64, (y as f64 + 0.5) / n as f64);
    let (a, b) = (2.0 * std::f64::consts::PI * f.0, 2.0 * std::f64::consts::PI * f.1);
    let (hu, hv) = (
        0.5 * a * (a * u).cos() * (b * v).sin(),
        0.5 * b * (a * u).sin() * (b * v).cos(),
    );
    let k = scale / size;
    // x right = u·size, y up = −v·size: n = normalize(−k·∂h/∂u, +k·∂h/∂v, 1).
    DVec3::new(-k * hu, k * hv, 1.0).normalize().as_vec3()
}

#[test]
fn procedural_sine_matches_its_analytic_normal_and_beats_the_height_map_route() {
    // 512², 8×8 periods, 2 cm of relief over 1 m: slopes up to 0.5 rad. The
    // procedural map is the analytic gradient rounded to 16 bits (mean error
    // ~0.001°); the same field through its 16-bit --height-out and --height
    // carries the height's rounding into a finite difference, and so is worse.
    let d = tempfile::tempdir().unwrap();
    let (map, hmap, via) = (d.path().join("n.png"), d.path().join("h.png"), d.path().join("via.png"));
    let common = ["--size", "1", "--height-scale", "0.02", "--bits", "16"];
    let mut args = vec!["--procedural", "sine:fx=8,fy=8", "--resolution", "512", "--out"];
    args.push(map.to_str().unwrap());
    args.extend(["--height-out", hmap.to_str().unwrap()]);
    args.extend(common);
    run_ok(&args);
    let mut args = vec!["--height", hmap.to_str().unwrap(), "--out", via.to_str().unwrap()];
    args.extend(common);
    run_ok(&args);
    let mean_error = |p: &Path| {
        let (w, h, n) = decode(p);
        assert_eq!((w, h), (512, 512));
        let sum: f64 = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                angle(
                    n[(y * w + x) as usize],
                    procedural_sine_normal(x, y, 512, (8.0, 8.0), 1.0, 0.02),
                )
            })
            .sum();
        sum / (w * h) as f64
    };
    let (exact, route) = (mean_error(&map), mean_error(&via));
    eprintln!("sine: procedural {exact:.5}° mean, via a 16-bit height map {route:.5}°");
    assert!(exact < 0.01, "procedural sine: {exact}° mean");
    assert!(
        route > exact,
        "the height-map route ({route}°) is no worse than the analytic map ({exact}°)"
    );
    // --y-down flips green; --format xy writes B = 0; --mips writes down to 1×1.
    let (down, xy) = (d.path().join("down.png"), d.path().join("xy.png"));
    run_ok(&[
        "--procedural",
        "sine:fx=2,fy=3",
        "--resolution",
        "64",
        "--y-down",
        "--out",
        down.to_str().unwrap(),
    ]);
    run_ok(&[
        "--procedural",
        "sine:fx=2,fy=3",
        "--resolution",
        "64",
        "--format",
        "xy",
        "--mips",
        "--out",
        xy.to_str().unwrap(),
    ]);
    let (a, b) = (
        image::open(&down).unwrap().to_rgb8(),
        image::open(&xy).unwrap().to_rgb8(),
    );
    for (p, q) in a.pixels().zip(b.pixels()) {
        assert_eq!(p[0], q[0]);
        assert!(
            (p[1] as i32 + q[1] as i32 - 256).abs() <= 1,
            "green flips: {} vs {}",
            p[1],
            q[1]
        );
        assert_eq!(q[2], 0);
    }
    assert!(d.path().join("xy.mip6.png").exists() && !d.path().join("xy.mip7.png").exists());
}

/// Mean angle between column `a` and column `b` of a w×h normal map.
fn column_difference(n: &[Vec3], w: usize, h: usize, a: usize, b: usize) -> f64 {
    (0..h).map(|y| angle(n[y * w + a], n[y * w + b])).sum::<f64>() / h as f64
}

#[test]
fn fbm_and_cells_maps_tile() {
    // Wrap-around: the last column next to the first (and the bottom row next to
    // the top) differ no more than neighbouring interior columns (rows) do. The
    // control: columns half a map apart differ several times more, so the
    // measure would see a seam.
    let d = tempfile::tempdir().unwrap();
    for spec in [
        "fbm:octaves=5,frequency=4,seed=1",
        "cells:count=32,seed=2",
        "fbm:octaves=3,frequency=3,lacunarity=3,gain=0.7,seed=9",
    ] {
        let out = d.path().join("t.png");
        run_ok(&[
            "--procedural",
            spec,
            "--resolution",
            "256",
            "--height-scale",
            "0.05",
            "--bits",
            "16",
            "--out",
            out.to_str().unwrap(),
        ]);
        let (w, h, n) = decode(&out);
        let (w, h) = (w as usize, h as usize);
        let transposed: Vec<Vec3> = (0..w * h).map(|i| n[(i % h) * w + i / h]).collect();
        for (what, m) in [("columns", &n), ("rows", &transposed)] {
            let interior: Vec<f64> = (0..w - 1).map(|x| column_difference(m, w, h, x, x + 1)).collect();
            let max = interior.iter().copied().fold(0.0, f64::max);
            let mean = interior.iter().sum::<f64>() / interior.len() as f64;
            let wrap = column_difference(m, w, h, w - 1, 0);
            let far = column_difference(m, w, h, 0, w / 2);
            eprintln!(
                "{spec} {what}: wrap {wrap:.3}°, interior mean {mean:.3}° max {max:.3}°, half a map apart {far:.3}°"
            );
            assert!(
                wrap <= max,
                "{spec}: the {what} seam differs by {wrap}°, neighbours by at most {max}°"
            );
            assert!(
                far > 3.0 * mean,
                "{spec}: the control does not differ ({far}° vs {mean}°)"
            );
        }
    }
}

#[test]
fn procedural_bakes_are_deterministic_up_to_date_and_reject_bad_specs() {
    let d = tempfile::tempdir().unwrap();
    let (a, b, he) = (d.path().join("a.png"), d.path().join("b.png"), d.path().join("h.exr"));
    let spec = "cells:count=16,seed=5";
    run_ok(&[
        "--procedural",
        spec,
        "--resolution",
        "128",
        "--samples",
        "4",
        "--out",
        a.to_str().unwrap(),
        "--height-out",
        he.to_str().unwrap(),
    ]);
    run_ok(&[
        "--procedural",
        spec,
        "--resolution",
        "128",
        "--samples",
        "4",
        "--out",
        b.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same spec, same bits on any thread count"
    );
    let h = kiln_runtime::Lightmap::load(&he).unwrap();
    assert!(h.texels.iter().all(|t| (0.0..=1.0).contains(&t[0]) && t[3] == 1.0));
    let o = kiln()
        .args([
            "bake",
            "normal",
            "--procedural",
            spec,
            "--resolution",
            "128",
            "--samples",
            "4",
            "--out",
        ])
        .arg(&a)
        .arg("--height-out")
        .arg(&he)
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("up to date"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let bad = d.path().join("bad.png");
    for (spec, says) in [
        ("noise:octaves=3", "unknown generator 'noise'"),
        ("fbm:octaves=40", "octaves=40 is outside 1..=16"),
        ("bricks:rows=5", "rows=5 is odd"),
        ("cells:count=-1", "count=-1 is not a whole number"),
        ("sine:fz=3", "sine has no parameter 'fz'"),
    ] {
        assert_fails_cleanly(
            &["--procedural", spec, "--out", bad.to_str().unwrap()],
            &bad,
            &[
                says,
                "fbm:octaves=5,frequency=4",
                "cells:count=32",
                "bricks:rows=8",
                "sine:fx=8",
            ],
        );
    }
    assert_fails_cleanly(
        &["--procedural", "sine", "--samples", "3", "--out", bad.to_str().unwrap()],
        &bad,
        &["--samples must be a square number"],
    );
    assert_fails_cleanly(
        &[
            "--procedural",
            "sine",
            "--height-out",
            "h.tif",
            "--out",
            bad.to_str().unwrap(),
        ],
        &bad,
        &["--height-out h.tif: must end in .png (16-bit grey) or .exr"],
    );
    assert_fails_cleanly(
        &[
            "--procedural",
            "sine",
            "--kernel",
            "sobel",
            "--out",
            bad.to_str().unwrap(),
        ],
        &bad,
        &["cannot be used with"],
    );
    assert!(!d.path().join("bad.bake.json").exists());
    // Detail finer than the samples is baked, with a warning: the default bevel
    // (0.02 of a row of 1/8) spans 0.64 texels of a 256² map, 2.56 with 4×4 samples.
    let warn = |samples: &str| {
        let o = kiln()
            .args([
                "bake",
                "normal",
                "--procedural",
                "bricks",
                "--resolution",
                "256",
                "--samples",
                samples,
                "--out",
            ])
            .arg(&a)
            .output()
            .unwrap();
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).contains("a bevel spans 0.64 sample points")
    };
    assert!(warn("1") && !warn("16"));
}
