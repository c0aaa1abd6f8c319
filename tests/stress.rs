//! Numerical stress and the speed/accuracy trade-offs: adaptive sampling against
//! fixed sampling, geometry that breaks naive bakers, very bright emitters, and
//! fireflies. Tolerances are argued where they are set.

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Prim, Scene};
use serde_json::Value;
use std::path::Path;

fn manifest(out: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap()
}

#[test]
fn adaptive_sampling_beats_fixed_sampling_on_the_demo() {
    // The bundled demo at 64², 3 bounces, against a 1024-spp bake with another seed.
    // Compared by Monte Carlo efficiency, error² × rays (lower is better: the
    // error adaptive sampling would reach at fixed sampling's rays), since
    // where a target error lands in rays depends on the layout. Fixed 128 spp:
    // 1,975,364 rays, relative RMSE 0.0509. Adaptive (--target-error 0.05, cap
    // 1024): 2,079,750 rays, 0.0485, efficiency ratio 0.956. (Before the sphere's
    // repacked charts took the authored density, 4,635 valid texels instead of
    // 3,129: 2,914,371 rays and 0.0509 against 2,843,032 and 0.0497, 0.930.) The
    // demo's noise is nearly uniform, which leaves allocation little to gain; the
    // benchmark's sphere scene gains ~30 %. Both runs are deterministic, so the
    // comparison is exact, not statistical; the ratio is held to 0.97.
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/demo/demo.gltf"));
    // Sampling alone: the unbiased estimator, not denoised, point-sampled texels.
    // (With footprints the demo's texels are noisier at edges and more alike in
    // noise: adaptive reached 0.0518 against fixed 0.0532 at a rays ratio of 0.997.)
    let base = [
        "--resolution",
        "64",
        "--bounces",
        "3",
        "--estimator",
        "path",
        "--denoise",
        "off",
        "--footprint",
        "off",
    ];
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let b = bake_ok(scene, &out, &[&base[..], extra].concat());
        (b, manifest(&out)["stats"]["rays"].as_u64().unwrap())
    };
    let (reference, _) = run("ref", &["--samples", "1024", "--seed", "1"]);
    let (fixed, fixed_rays) = run("fixed", &["--samples", "128"]);
    let (adaptive, adaptive_rays) = run("adaptive", &["--samples", "1024", "--target-error", "0.05"]);
    let (e_fixed, e_adaptive) = (rel_rmse(&fixed, &reference), rel_rmse(&adaptive, &reference));
    let ratio = (e_adaptive * e_adaptive * adaptive_rays as f64) / (e_fixed * e_fixed * fixed_rays as f64);
    assert!(
        ratio <= 0.97,
        "adaptive {e_adaptive:.4} with {adaptive_rays} rays vs fixed {e_fixed:.4} with {fixed_rays} (efficiency ratio {ratio:.3})"
    );
    // The bake's own error estimate is close to the measured error (which also
    // carries the reference's noise, ~1/√8 of the bake's), and bake.json says what
    // adaptivity saved.
    let m = manifest(&dir.path().join("adaptive"));
    let est = m["error"]["estimated_rel_rmse"].as_f64().unwrap();
    assert!(
        est > 0.8 * e_adaptive && est < 1.25 * e_adaptive,
        "estimate {est} vs measured {e_adaptive}"
    );
    assert!(m["skipped"]["samples_saved"].as_u64().unwrap() > 0);
    assert!(m["skipped"]["converged_texels"].as_u64().unwrap() > 0);
}

/// A closed furnace box (faces inward) with junk inside, every surface emitting
/// Le with albedo ρ, double-sided junk.
fn broken_furnace(rho: f32, le: f32) -> Scene {
    let mut s = Scene::default();
    let m = s.material("furnace", [rho; 3], [le; 3]);
    let j = s.material("junk", [rho; 3], [le; 3]);
    s.materials[j].double_sided = true;
    let mut walls = Prim {
        material: m,
        ..Default::default()
    };
    walls.cuboid(Vec3::ZERO, Vec3::splat(1.0), true);
    let mut junk = Prim {
        material: j,
        ..Default::default()
    };
    // Two interpenetrating plates crossing in an X.
    junk.quad(Vec3::ZERO, Vec3::new(0.6, 0.6, 0.0), Vec3::Z * 0.6);
    junk.quad(Vec3::ZERO, Vec3::new(0.6, -0.6, 0.0), Vec3::Z * 0.6);
    // A face coplanar with (and overlapping) the floor, and a wall poking through a plate.
    junk.quad(Vec3::new(0.3, -1.0, 0.3), Vec3::X * 0.4, Vec3::NEG_Z * 0.4);
    junk.quad(Vec3::new(-0.5, 0.0, 0.0), Vec3::Y * 0.5, Vec3::Z * 0.5);
    let base = junk.positions.len() as u32;
    // A sliver (aspect 1e-5) and a near-degenerate triangle (area ~1e-13).
    junk.positions.extend([
        Vec3::new(-0.8, 0.5, -0.5),
        Vec3::new(0.8, 0.5, -0.5),
        Vec3::new(0.0, 0.5 + 1e-5, -0.5),
        Vec3::new(0.1, -0.3, 0.2),
        Vec3::new(0.1 + 1e-6, -0.3, 0.2),
        Vec3::new(0.1, -0.3 + 1e-7, 0.2),
    ]);
    junk.normals.extend([Vec3::Z; 6]);
    junk.indices
        .extend([base, base + 1, base + 2, base + 3, base + 4, base + 5]);
    let wm = s.mesh("walls", vec![walls]);
    let jm = s.mesh("junk", vec![junk]);
    s.node("walls", wm, Vec3::ZERO);
    s.node("junk", jm, Vec3::ZERO);
    s.pack(64, 2);
    s
}

#[test]
fn geometry_that_breaks_naive_bakers_keeps_the_furnace_answer() {
    // In a closed furnace every surface point sees only surfaces emitting Le with
    // albedo ρ, whatever lies inside: E/π = Le·Σ₀³ρᵏ at every texel with 3
    // bounces. Interpenetrating plates, a coplanar duplicate face, a sliver and a
    // near-degenerate triangle must not change it: no NaN or Inf, mean within 0.5 %
    // (the bias bound of the plain furnace test), and no texel more than 15 % above
    // (about 5σ at 256 spp: no energy gain anywhere) — for both estimators, denoised
    // or not. The unbiased mode is held to 0.5 % (measured 1.0042: the junk itself
    // costs that much); the cache and the denoiser add at most 0.1 % to it
    // (measured 1.0046–1.0050), so they are held to 0.6 % (the cache read past a hit
    // without texels had gained 1.4 %).
    let dir = tempfile::tempdir().unwrap();
    let (rho, le) = (0.5f32, 1.0f32);
    let s = broken_furnace(rho, le);
    let path = write_scene(&s, dir.path(), "broken.gltf");
    for (estimator, denoise) in [("path", "off"), ("cache", "off"), ("path", "on"), ("cache", "on")] {
        let out = dir.path().join(format!("{estimator}-{denoise}"));
        let b = bake_ok(
            &path,
            &out,
            &[
                "--resolution",
                "64",
                "--samples",
                "256",
                "--bounces",
                "3",
                "--estimator",
                estimator,
                "--denoise",
                denoise,
            ],
        );
        let expected: f32 = (0..=3).map(|k| le * rho.powi(k)).sum();
        let texels = &b.atlases[0].texels;
        assert!(texels.iter().all(|t| t.iter().all(|v| v.is_finite())), "no NaN or Inf");
        let valid: Vec<f32> = texels.iter().filter(|t| t[3] == 1.0).map(|t| t[0] / expected).collect();
        assert!(valid.len() > 1500, "{} valid texels", valid.len());
        let mean = valid.iter().map(|&r| r as f64).sum::<f64>() / valid.len() as f64;
        let worst = valid.iter().cloned().fold(0.0f32, f32::max);
        let bound = if estimator == "path" && denoise == "off" {
            0.005
        } else {
            0.006
        };
        assert!((mean - 1.0).abs() < bound, "{estimator}/{denoise}: mean ratio {mean}");
        assert!(worst < 1.15, "{estimator}/{denoise}: a texel gained energy: {worst}×");
        let m = manifest(&out);
        assert_eq!(m["stats"]["dropped_samples"], 0);
    }
}

#[test]
fn an_emitter_a_million_times_brighter_stays_finite_and_exact() {
    // A 5 cm sphere of Le = 1e6 beside a 2 m emissive wall of Le = 1 over a black
    // plane, direct light only. Each texel is the sum of two form factors; the
    // sphere's dominates by ~1e3. Emitters are picked by power, so the wall is
    // almost never sampled by light sampling but still found by BSDF sampling with
    // MIS. No NaN or Inf; the mean over texels within 1 % of the analytic sphere
    // term (the wall adds ≤ 0.1 %: it subtends at most 0.36 sr at E/π ≤ 0.12).
    let dir = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let black = s.material("black", [0.0; 3], [0.0; 3]);
    let lamp = s.material("lamp", [0.0; 3], [1e6; 3]);
    let wall = s.material("wall", [0.0; 3], [1.0; 3]);
    let pm = plane(&mut s, 1.0, black);
    s.node("plane", pm, Vec3::ZERO);
    let (r, c) = (0.05f32, Vec3::new(0.0, 1.0, 0.0));
    let mut ball = Prim {
        material: lamp,
        ..Default::default()
    };
    ball.sphere(Vec3::ZERO, r, 64, 32);
    let bm = s.mesh("lamp", vec![ball]);
    s.node("lamp", bm, c);
    let mut w = Prim {
        material: wall,
        ..Default::default()
    };
    w.quad(Vec3::new(0.0, 1.0, -3.0), Vec3::X * 1.0, Vec3::Y * 1.0);
    let wm = s.mesh("wall", vec![w]);
    s.node("wall", wm, Vec3::ZERO);
    s.pack(64, 2);
    let path = write_scene(&s, dir.path(), "bright.gltf");
    let b = bake_ok(
        &path,
        &dir.path().join("out"),
        &["--resolution", "64", "--samples", "256", "--bounces", "0"],
    );
    assert!(b.atlases[0].texels.iter().all(|t| t.iter().all(|v| v.is_finite())));
    let pts = sample_points(&s, pm, Mat4::IDENTITY, [1.0, 1.0, 0.0, 0.0], 64);
    let (mut sum, mut n) = (0.0f64, 0);
    for (i, p) in pts.iter().enumerate() {
        let Some((p, _)) = p else { continue };
        let t = b.atlases[0].texels[i];
        if t[3] != 1.0 {
            continue;
        }
        let d = c - *p;
        let expected = 1e6 * (r * r / d.length_squared()) * (d.y / d.length());
        sum += (t[0] / expected) as f64;
        n += 1;
    }
    let mean = sum / n as f64;
    assert!((mean - 1.0).abs() < 0.01, "mean ratio {mean} over {n} texels");
}

#[test]
fn no_fireflies_at_production_settings() {
    // The demo room at the default 256 spp and 3 bounces, against a converged
    // 2048-spp bake (another seed). A firefly is a texel far above everything
    // around it: here no valid texel exceeds 1.5× the largest converged value in
    // its 3×3 neighbourhood plus 2 % of the atlas mean (measured worst: 1.12× with
    // point-sampled texels, 1.15× with footprints, which first failed here at 5.9×
    // when a rejected footprint point fell back to a leaky corner point at once).
    // Kiln does not clamp (which would bias the mean); sample values stay bounded
    // because every emitter, punctual light and the sky are reached by next-event
    // estimation combined with BSDF sampling by MIS, surfaces are Lambertian (no
    // caustic paths), and Russian roulette's survival probability is the path
    // throughput, so a surviving path's weight never grows above 1/0.95.
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/demo/demo.gltf"));
    let base = ["--resolution", "64", "--bounces", "3"];
    let prod = bake_ok(
        scene,
        &dir.path().join("prod"),
        &[&base[..], &["--samples", "256"]].concat(),
    );
    let conv = bake_ok(
        scene,
        &dir.path().join("conv"),
        &[&base[..], &["--samples", "2048", "--seed", "1"]].concat(),
    );
    let (a, r) = (&prod.atlases[0], &conv.atlases[0]);
    let (w, h) = (a.width as i64, a.height as i64);
    let mean = r
        .texels
        .iter()
        .filter(|t| t[3] == 1.0)
        .map(|t| rgb(*t).max_element() as f64)
        .sum::<f64>()
        / r.texels.iter().filter(|t| t[3] == 1.0).count() as f64;
    let mut worst = 0.0f32;
    for y in 0..h {
        for x in 0..w {
            let t = a.texels[(y * w + x) as usize];
            if t[3] != 1.0 {
                continue;
            }
            let mut m = 0.0f32;
            for yy in (y - 1).max(0)..=(y + 1).min(h - 1) {
                for xx in (x - 1).max(0)..=(x + 1).min(w - 1) {
                    let u = r.texels[(yy * w + xx) as usize];
                    if u[3] == 1.0 {
                        m = m.max(rgb(u).max_element());
                    }
                }
            }
            worst = worst.max(rgb(t).max_element() / (m + 0.02 * mean as f32));
        }
    }
    assert!(worst < 1.5, "a texel is {worst}× its converged neighbourhood");
    eprintln!("worst texel / converged neighbourhood: {worst}");
}
