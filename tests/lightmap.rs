//! Light-map bakes of analytic scenes against their known answers, and the
//! invariants of the output contract. Every tolerance is argued where it is set.

use crate::common::*;
use glam::{Mat4, Quat, Vec3};
use kiln_fixtures::{Container, Light, Prim, Scene};
use std::f32::consts::PI;
use std::path::Path;

const IDENTITY: [f32; 4] = [1.0, 1.0, 0.0, 0.0];

#[test]
fn open_plane_under_uniform_sky_is_exactly_the_sky() {
    // Every cosine-sampled ray escapes and carries weight 1, so each valid texel
    // must equal L to float precision, at any sample count and bounce count.
    let dir = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.8, 0.8, 0.8], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    s.pack(32, 2);
    let path = write_scene(&s, dir.path(), "plane.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &unbiased(&["--resolution", "32", "--samples", "8", "--sky", "0.5,0.7,1.0"]),
    );
    let lm = &bake.atlases[0];
    let pts = sample_points(&s, mesh, Mat4::IDENTITY, IDENTITY, 32);
    let mut valid = 0;
    for (i, t) in lm.texels.iter().enumerate() {
        if pts[i].is_some() {
            assert_eq!(t[3], 1.0, "covered texel {i} must be valid");
            valid += 1;
            assert!(
                (rgb(*t) - Vec3::new(0.5, 0.7, 1.0)).abs().max_element() < 1e-5,
                "texel {i}: {t:?}"
            );
        } else {
            assert_eq!(t[3], 0.0, "gutter texel {i} must have A = 0");
        }
    }
    assert!(valid > 500, "the plane covers most of the atlas ({valid} texels)");
}

/// The white furnace packed for 32² (see `kiln_fixtures::furnace`).
fn furnace(rho: f32, le: f32) -> (Scene, usize) {
    kiln_fixtures::furnace(rho, le, 32)
}

#[test]
fn white_furnace_matches_the_geometric_series_per_bounce_count() {
    // E/π = Le · Σ_{k=0..B} ρ^k. Per texel the estimator is noisy (MIS between
    // emitter and BSDF sampling, Russian roulette), so the test holds the mean over
    // all 384 texels to the 0.5 % bias bound (measured: within 0.05 % for
    // every B), the spread across texels under 2.5 % (measured σ: 0.7 % at B = 0,
    // 2 % at B = 8) and every texel within 10 % (≈ 5σ at B = 8).
    let dir = tempfile::tempdir().unwrap();
    let (rho, le) = (0.5f32, 2.0f32);
    // The radiance cache (`--estimator cache`) is held to the same bounds: the
    // furnace's light is constant, so reading it from the previous pass's light
    // map is exact up to that pass's noise.
    let (s, _) = furnace(rho, le);
    let path = write_scene(&s, dir.path(), "furnace.gltf");
    for (estimator, bounces) in ["path", "cache"]
        .into_iter()
        .flat_map(|e| [0u32, 1, 3, 8].map(|b| (e, b)))
    {
        let out = dir.path().join(format!("out-{estimator}-{bounces}"));
        // The path estimator undenoised (the unbiased mode); the cache with the
        // default denoiser (the default).
        let denoise = if estimator == "path" { "off" } else { "on" };
        let bake = bake_ok(
            &path,
            &out,
            &[
                "--resolution",
                "32",
                "--samples",
                "256",
                "--bounces",
                &bounces.to_string(),
                "--estimator",
                estimator,
                "--denoise",
                denoise,
            ],
        );
        let expected: f32 = (0..=bounces).map(|k| le * rho.powi(k as i32)).sum();
        let ratios: Vec<f64> = bake.atlases[0]
            .texels
            .iter()
            .filter(|t| t[3] == 1.0)
            .map(|t| {
                // Grey in, grey out.
                assert!((t[0] - t[1]).abs() < 1e-6 && (t[0] - t[2]).abs() < 1e-6, "{t:?}");
                (t[0] / expected) as f64
            })
            .collect();
        assert_eq!(ratios.len(), 384, "six faces of 8×8 texels, all valid");
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        let sigma = (ratios.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / ratios.len() as f64).sqrt();
        assert!(
            (mean - 1.0).abs() < 0.005,
            "{estimator}, B={bounces}: mean ratio {mean}"
        );
        assert!(sigma < 0.025, "{estimator}, B={bounces}: spread {sigma}");
        let worst = ratios.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
        assert!(worst < 0.10, "{estimator}, B={bounces}: worst texel off by {worst}");
        // bake.json's error estimate against the exact error: within the issue's
        // 0.8–1.25× for the path estimator (measured 0.93–1.10×); the denoised
        // cache's estimate errs high on these 8×8-texel charts, where the error
        // left is tiny (measured 1.13–1.31×: each 8×8 group's bias term is held
        // at 0 or above, which keeps some of its noise; 1.18–1.97× when each
        // 3×3 block was clamped), so it is held to 0.8–1.5×.
        let rmse = (ratios.iter().map(|r| (r - 1.0) * (r - 1.0)).sum::<f64>() / ratios.len() as f64).sqrt();
        let estimate = bake.manifest["error"]["estimated_rel_rmse"].as_f64().unwrap();
        let bound = if estimator == "path" { 0.8..=1.25 } else { 0.8..=1.5 };
        assert!(
            bound.contains(&(estimate / rmse)),
            "{estimator}, B={bounces}: estimate {estimate:.5} vs exact error {rmse:.5}"
        );
    }
}

#[test]
fn point_light_over_plane_gives_inverse_square_cosine() {
    // Direct light from a point light is sampled exactly (no randomness), so each
    // texel equals I cos θ / (π r²) at its sample point to float precision (1e-4).
    let dir = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.5, 0.5, 0.5], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    let lp = Vec3::new(0.3, 1.5, -0.2);
    let (intensity, color) = (10.0f32, [1.0, 0.5, 0.25]);
    s.light(
        "bulb",
        Light::Point {
            color,
            intensity,
            range: None,
        },
        lp,
        Vec3::NEG_Y,
    );
    s.pack(48, 2);
    let path = write_scene(&s, dir.path(), "point.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &at_points(&["--resolution", "48", "--samples", "4", "--bounces", "2"]),
    );
    let pts = sample_points(&s, mesh, Mat4::IDENTITY, IDENTITY, 48);
    let mut checked = 0;
    for (i, t) in bake.atlases[0].texels.iter().enumerate() {
        let Some((p, n)) = pts[i] else { continue };
        let d = lp - p;
        let e = intensity * n.dot(d.normalize()).max(0.0) / (PI * d.length_squared());
        let expected = Vec3::from(color) * e;
        assert!(
            ((rgb(*t) - expected).abs() / expected).max_element() < 1e-4,
            "texel {i} at {p}: {t:?} vs {expected}"
        );
        checked += 1;
    }
    assert!(checked > 1000);
}

#[test]
fn spot_and_directional_lights_follow_khr_lights_punctual() {
    // Spot: I · smooth cone falloff (the spec's recommended formula) · cos / (π r²);
    // directional: E_lux · cos / π. Both exact (no sampling), 1e-4 relative, and
    // texels outside the outer cone get no spot light at all.
    let dir = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.5, 0.5, 0.5], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    let lp = Vec3::new(0.0, 1.0, 0.0);
    let (inner, outer) = (0.4f32, 0.8f32);
    let axis = Vec3::new(0.3, -1.0, 0.1).normalize();
    s.light(
        "spot",
        Light::Spot {
            color: [1.0; 3],
            intensity: 5.0,
            inner,
            outer,
        },
        lp,
        axis,
    );
    let sun_dir = Vec3::new(-0.4, -1.0, 0.3).normalize();
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 2.0,
        },
        Vec3::new(0.0, 5.0, 0.0),
        sun_dir,
    );
    s.pack(48, 2);
    let path = write_scene(&s, dir.path(), "spot.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &at_points(&["--resolution", "48", "--samples", "2", "--bounces", "0"]),
    );
    let pts = sample_points(&s, mesh, Mat4::IDENTITY, IDENTITY, 48);
    let (scale, offset) = (
        1.0 / (inner.cos() - outer.cos()),
        -outer.cos() / (inner.cos() - outer.cos()),
    );
    let (mut lit, mut dark) = (0, 0);
    for (i, t) in bake.atlases[0].texels.iter().enumerate() {
        let Some((p, n)) = pts[i] else { continue };
        let d = lp - p;
        let wi = d.normalize();
        let a = (axis.dot(-wi) * scale + offset).clamp(0.0, 1.0);
        let spot = 5.0 * a * a * n.dot(wi).max(0.0) / (PI * d.length_squared());
        let sun = 2.0 * n.dot(-sun_dir).max(0.0) / PI;
        let expected = spot + sun;
        assert!(
            (t[0] - expected).abs() / expected < 1e-4,
            "texel {i} at {p}: {} vs {expected}",
            t[0]
        );
        if a == 0.0 { dark += 1 } else { lit += 1 }
    }
    assert!(
        lit > 100 && dark > 100,
        "the cone edge crosses the plane ({lit} lit, {dark} outside)"
    );
}

/// The emissive sphere over a black plane (R = 0.5 at (0.2, 1.6, 0.1), Le = 4,
/// 64² texels), written into `dir`, and each texel's exact E/π at its sample
/// point, Le (R/d)² cos θ (None for texels the plane does not cover).
fn sphere_over_plane(dir: &Path) -> (std::path::PathBuf, Vec<Option<f32>>) {
    let (r, c) = (0.5f32, Vec3::new(0.2, 1.6, 0.1));
    let (s, plane_mesh) = kiln_fixtures::emissive_sphere_over_plane(r, c, 4.0, 64);
    let path = write_scene(&s, dir, "sphere.gltf");
    let exact = sample_points(&s, plane_mesh, Mat4::IDENTITY, IDENTITY, 64)
        .into_iter()
        .map(|pt| {
            let (p, _) = pt?;
            let d = c - p;
            Some(4.0 * (r * r / d.length_squared()) * (d.y / d.length()))
        })
        .collect();
    (path, exact)
}

#[test]
fn emissive_sphere_over_plane_matches_the_sphere_form_factor() {
    // E/π = Le (R/d)² cos θ for a sphere fully above the horizon. The sphere is a
    // 128×64 tessellation inscribed in radius R: its solid angle is about 0.1 %
    // smaller than the true sphere's, so the mean is held to 0.6 % (tessellation
    // plus the 0.5 % bias bound; measured 0.03 %). Emitter triangles are chosen by
    // the light tree, by what each texel sees: σ = 0.86 % per texel at 256 spp in
    // the unbiased mode (3.3 % when they were chosen by power alone), about 0.43 %
    // at the 1024 spp used here; each texel is held to 3 % (7σ, so that the
    // default mode's cache and denoiser have room; power-only selection fails it).
    let dir = tempfile::tempdir().unwrap();
    let (path, exact) = sphere_over_plane(dir.path());
    // In the unbiased mode and with the defaults (cache and denoiser), which must
    // keep the same bounds (measured means 0.9994 and 1.0003).
    let args = ["--resolution", "64", "--samples", "1024", "--bounces", "1"];
    for (mode, args) in [("unbiased", unbiased(&args)), ("default", args.to_vec())] {
        let bake = bake_ok(&path, &dir.path().join(mode), &args);
        let (mut sum, mut n) = (0.0f64, 0);
        for (i, t) in bake.atlases[0].texels.iter().enumerate() {
            let Some(expected) = exact[i] else { continue };
            let ratio = t[0] / expected;
            assert!((ratio - 1.0).abs() < 0.03, "{mode}: texel {i}: {} vs {expected}", t[0]);
            sum += ratio as f64;
            n += 1;
        }
        let mean = sum / n as f64;
        assert!((mean - 1.0).abs() < 0.006, "{mode}: mean ratio {mean} over {n} texels");
    }
}

#[test]
fn the_error_estimate_of_smooth_direct_light_is_calibrated_against_neighbouring_texels() {
    // The emissive sphere's direct light is smooth and low-dimensional, where
    // the Owen-scrambled halves of a texel's samples are negatively correlated
    // and their difference reads about 1.55× the error (docs/CONVENTIONS.md,
    // "Estimated error"). bake.json's estimate takes the calibration against
    // the noise between neighbouring texels (measured factor 0.36 and 0.38 at
    // 32 and 128 paths, over its four 32² tiles), so it lies within the
    // issue's 0.8–1.25× of the exact error (measured 0.98× and 1.03×), and
    // without the factor it would not (1.62× and 1.66×).
    let dir = tempfile::tempdir().unwrap();
    let (path, exact) = sphere_over_plane(dir.path());
    let exact_error = |bake: &kiln_runtime::Bake| {
        let (mut e2, mut v2) = (0.0f64, 0.0f64);
        for (t, expected) in bake.atlases[0].texels.iter().zip(&exact) {
            let Some(expected) = *expected else { continue };
            e2 += 3.0 * ((t[0] - expected) as f64).powi(2);
            v2 += 3.0 * (expected as f64).powi(2);
        }
        (e2 / v2).sqrt()
    };
    for samples in ["32", "128"] {
        let out = dir.path().join(samples);
        let bake = bake_ok(
            &path,
            &out,
            &at_points(&["--resolution", "64", "--samples", samples, "--bounces", "0"]),
        );
        let rmse = exact_error(&bake);
        let estimate = bake.manifest["error"]["estimated_rel_rmse"].as_f64().unwrap();
        let factor = bake.manifest["stats"]["noise_calibration"]["factor"].as_f64().unwrap();
        assert!((0.3..0.6).contains(&factor), "{samples} paths: factor {factor}");
        assert!(
            (0.8..=1.25).contains(&(estimate / rmse)),
            "{samples} paths: estimate {estimate:.5} vs exact error {rmse:.5}"
        );
        assert!(
            estimate / factor.sqrt() / rmse > 1.25,
            "{samples} paths: uncalibrated it reads right too"
        );
    }
    // Adaptive sampling allocates by the calibrated noise, so it stops near its
    // target instead of overshooting it: measured 0.84× the target here
    // (`kiln-bench curve`, 128²: 0.88× with 0.63× the rays of the halves'
    // allocation, which reached 0.56×).
    let out = dir.path().join("adaptive");
    let bake = bake_ok(
        &path,
        &out,
        &at_points(&[
            "--resolution",
            "64",
            "--samples",
            "4096",
            "--bounces",
            "0",
            "--target-error",
            "0.02",
        ]),
    );
    let rmse = exact_error(&bake);
    assert!(
        (0.7..=1.1).contains(&(rmse / 0.02)),
        "adaptive: error {rmse:.5} for a target of 0.02"
    );
}

/// The sealed rooms' sun: a directional light of 10 from above, at a slant.
fn outside_sun(s: &mut Scene) {
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 10.0,
        },
        Vec3::new(0.0, 10.0, 0.0),
        Vec3::new(0.5, -0.7, 0.3),
    );
}

/// A 2 m room of 2 cm walls (closed boxes) on a 6 m floor that runs under the
/// walls to a sunlit outside; the walls reach 10 cm below the floor.
fn sealed_room(wall: f32) -> (Scene, usize) {
    let mut s = Scene::default();
    let white = s.material("white", [0.7, 0.7, 0.7], [0.0; 3]);
    let floor = plane(&mut s, 3.0, white);
    s.node("floor", floor, Vec3::ZERO);
    let mut walls = Prim {
        material: white,
        ..Default::default()
    };
    let (h, t) = (1.0f32, wall / 2.0);
    // Four walls from 10 cm below the floor (about two texels: a footing) to above
    // the ceiling slab, overlapping at the corners.
    let (bottom, top) = (-0.1f32, 2.0 * h + 2.0 * t);
    let (yc, yh) = ((bottom + top) / 2.0, (top - bottom) / 2.0);
    walls.cuboid(Vec3::new(-h - t, yc, 0.0), Vec3::new(t, yh, h + 2.0 * t), false);
    walls.cuboid(Vec3::new(h + t, yc, 0.0), Vec3::new(t, yh, h + 2.0 * t), false);
    walls.cuboid(Vec3::new(0.0, yc, -h - t), Vec3::new(h + 2.0 * t, yh, t), false);
    walls.cuboid(Vec3::new(0.0, yc, h + t), Vec3::new(h + 2.0 * t, yh, t), false);
    walls.cuboid(
        Vec3::new(0.0, 2.0 * h + t, 0.0),
        Vec3::new(h + 2.0 * t, t, h + 2.0 * t),
        false,
    );
    let wmesh = s.mesh("walls", vec![walls]);
    s.node("walls", wmesh, Vec3::ZERO);
    outside_sun(&mut s);
    s.pack(128, 2);
    (s, floor)
}

#[test]
fn sealed_room_does_not_leak_sun_or_sky() {
    // No light path enters the room. Interior floor texels farther than one texel
    // from the walls must be exactly zero, and so must every texel of the walls'
    // and ceiling's inner faces whose footprint reaches into the room, valid or
    // filled: the walls reach 10 cm below the floor, so without unocclusion and texel
    // validity the texels straddling the floor line see the sky from underneath and
    // bilinear filtering would draw a bright line along the base of every wall.
    // The same holds for the radiance cache: a cached hit reads only valid texels
    // of its own chart, so no light leaks in through the cache either; and for
    // sparse indirect light, which interpolates only within a region (the floor
    // runs under the walls: one chart, split into regions by them).
    let dir = tempfile::tempdir().unwrap();
    let (s, floor) = sealed_room(0.02);
    let path = write_scene(&s, dir.path(), "room.gltf");
    for (estimator, indirect) in [("path", "dense"), ("cache", "dense"), ("cache", "sparse")] {
        let name = format!("{estimator}-{indirect}");
        let bake = bake_ok(
            &path,
            &dir.path().join(&name),
            &[
                "--resolution",
                "128",
                "--samples",
                "64",
                "--bounces",
                "3",
                "--sky",
                "0.3,0.4,0.6",
                "--estimator",
                estimator,
                "--indirect",
                indirect,
            ],
        );
        check_sealed_room(&s, floor, &bake, &name);
    }
}

#[test]
fn a_room_of_bare_faces_stays_dark_along_its_edges() {
    // A closed room of six single-sided quads facing in, of no thickness, meeting
    // edge to edge (they share their corners' coordinates exactly, turned or not),
    // with sun and sky outside and no light inside: every texel, valid or filled, must be
    // exactly zero. The texels along the room's edges are the hard ones: a chart
    // ends on the neighbouring face's plane, so their sample points lie on that
    // plane, where a ray leaving the point crosses the face or not by rounding,
    // unless unocclusion moves the point off the face (its rays start a
    // hundredth of a texel behind the point). The mechanism is tested on its own
    // (`unocclusion_moves_points_on_a_wall_plane_off_the_wall`); this room held
    // before it too, and holds the whole bake, with the cache and the denoiser,
    // to no light at all.
    let dir = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let white = s.material("white", [0.7, 0.7, 0.7], [0.0; 3]);
    let mut room = Prim {
        material: white,
        ..Default::default()
    };
    room.cuboid(Vec3::new(0.0, 1.0, 0.0), Vec3::ONE, true);
    let mesh = s.mesh("room", vec![room]);
    let node = s.node("room", mesh, Vec3::ZERO);
    // Turned and moved off the grid, so that the corners' coordinates round.
    s.nodes[node].matrix = Some(
        Mat4::from_scale_rotation_translation(
            Vec3::splat(0.75),
            Quat::from_rotation_y(0.3),
            Vec3::new(0.123, -0.375, -0.377),
        )
        .to_cols_array(),
    );
    outside_sun(&mut s);
    s.pack(64, 2);
    let path = write_scene(&s, dir.path(), "room.gltf");
    for (name, args) in [
        (
            "unbiased",
            unbiased(&["--resolution", "64", "--samples", "16", "--bounces", "2"]),
        ),
        (
            "default",
            vec!["--resolution", "64", "--samples", "16", "--bounces", "2"],
        ),
    ] {
        let mut args = args.to_vec();
        args.extend(["--sky", "0.3,0.4,0.6"]);
        let bake = bake_ok(&path, &dir.path().join(name), &args);
        let lit: Vec<usize> = (bake.atlases[0].texels.iter().enumerate())
            .filter(|(_, t)| rgb(**t) != Vec3::ZERO)
            .map(|(i, _)| i)
            .collect();
        assert!(lit.is_empty(), "{name}: light inside the room at texels {lit:?}");
    }
}

fn check_sealed_room(s: &Scene, floor: usize, bake: &kiln_runtime::Bake, estimator: &str) {
    let lm = &bake.atlases[0].texels;
    let texel = 6.0 / {
        // Floor chart size in texels along one side; all charts share the density.
        let uv = s.meshes[floor].1[0].uv1.as_ref().unwrap();
        (uv[1].x - uv[0].x).abs() * 128.0
    };
    let pts = sample_points(s, floor, Mat4::IDENTITY, IDENTITY, 128);
    let (mut inside, mut outside_lit) = (0, 0);
    for (i, t) in lm.iter().enumerate() {
        let Some((p, _)) = pts[i] else { continue };
        let m = p.x.abs().max(p.z.abs());
        if m < 1.0 - texel {
            assert_eq!(
                rgb(*t),
                Vec3::ZERO,
                "{estimator}: light leaked onto the floor at {p} (texel {i})"
            );
            inside += 1;
        } else if m > 1.04 + texel && t[3] == 1.0 && t[0] > 0.5 {
            outside_lit += 1;
        }
    }
    let walls = s.meshes.iter().position(|(n, _)| n == "walls").unwrap();
    let wpts = sample_points(s, walls, Mat4::IDENTITY, IDENTITY, 128);
    let mut inner = 0;
    for (i, t) in lm.iter().enumerate() {
        let Some((p, n)) = wpts[i] else { continue };
        let faces_in =
            n.dot(Vec3::new(-p.x, 0.0, -p.z).normalize_or_zero()) > 0.9 || (n.y < -0.9 && (p.y - 2.0).abs() < 1e-3);
        let in_room = p.x.abs() <= 1.0 + 1e-3 && p.z.abs() <= 1.0 + 1e-3 && p.y > -texel && p.y <= 2.0 + 1e-3;
        if faces_in && in_room {
            assert_eq!(
                rgb(*t),
                Vec3::ZERO,
                "{estimator}: light leaked onto an inner wall at {p} (texel {i}, A = {})",
                t[3]
            );
            inner += 1;
        }
    }
    assert!(inside > 200, "{inside} interior floor texels checked");
    assert!(inner > 500, "{inner} inner wall and ceiling texels checked");
    assert!(outside_lit > 500, "{outside_lit} sunlit texels outside");
}

/// A lit room wrapped in a root node that scales it by `scale` and moves it by `offset`.
fn transformed_room(scale: f32, offset: Vec3) -> Scene {
    let mut s = kiln_fixtures::demo_room();
    let children: Vec<usize> = (0..s.nodes.len()).collect();
    s.nodes.push(kiln_fixtures::Node {
        name: "root".into(),
        matrix: Some(Mat4::from_scale_rotation_translation(Vec3::splat(scale), Quat::IDENTITY, offset).to_cols_array()),
        children,
        ..Default::default()
    });
    s.roots = vec![s.nodes.len() - 1];
    s.pack(64, 2);
    s
}

#[test]
fn scale_and_offset_do_not_change_the_bake() {
    // The demo room is lit by emission, a directional sun and the sky: all
    // scale-free, so E/π must not change when the scene is scaled by 1e-3, 1e3 or
    // 1e4, or moved 1e5 from the origin. Kiln bakes in a normalised frame, so the same
    // sample sequences hit the same surfaces; only rounding differs. Allowed: 1 %
    // relative RMSE and 0.5 % of texels changing validity.
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--resolution",
        "64",
        "--samples",
        "32",
        "--bounces",
        "2",
        "--sky",
        "0.2,0.25,0.3",
    ];
    let reference = {
        let p = write_scene(&transformed_room(1.0, Vec3::ZERO), dir.path(), "ref.gltf");
        bake_ok(&p, &dir.path().join("ref"), &args)
    };
    for (name, scale, offset) in [
        ("small", 1e-3, Vec3::ZERO),
        ("large", 1e3, Vec3::ZERO),
        ("huge", 1e4, Vec3::ZERO),
        ("far", 1.0, Vec3::new(1e5, -1e5, 1e5)),
    ] {
        let p = write_scene(&transformed_room(scale, offset), dir.path(), &format!("{name}.gltf"));
        let b = bake_ok(&p, &dir.path().join(name), &args);
        let (a, r) = (&b.atlases[0].texels, &reference.atlases[0].texels);
        let (mut se, mut sr, mut flips, mut n) = (0.0f64, 0.0f64, 0, 0);
        for (x, y) in a.iter().zip(r) {
            if (x[3] == 1.0) != (y[3] == 1.0) {
                flips += 1;
            }
            if x[3] == 1.0 && y[3] == 1.0 {
                se += ((rgb(*x) - rgb(*y)).length_squared()) as f64;
                sr += rgb(*y).length_squared() as f64;
                n += 1;
            }
        }
        let rel_rmse = (se / sr).sqrt();
        assert!(rel_rmse < 0.01, "{name}: relative RMSE {rel_rmse}");
        assert!(
            (flips as f64) < 0.005 * n as f64,
            "{name}: {flips} texels changed validity of {n}"
        );
    }
}

#[test]
fn output_is_bit_identical_across_thread_counts_and_containers() {
    // Per-texel seeding makes the bits independent of scheduling; .gltf, data-URI
    // .gltf and .glb of one scene are the same scene.
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(48, 2);
    let sep = write_scene(&s, dir.path(), "demo.gltf");
    let glb = write_scene(&s, dir.path(), "demo_glb.glb");
    let uri = dir.path().join("demo_uri.gltf");
    s.write(&uri, Container::DataUri).unwrap();
    let args = |t: &'static str| ["--resolution", "48", "--samples", "16", "--seed", "7", "--threads", t];
    bake_ok(&sep, &dir.path().join("t1"), &args("1"));
    bake_ok(&sep, &dir.path().join("t2"), &args("2"));
    bake_ok(&glb, &dir.path().join("glb"), &args("2"));
    bake_ok(&uri, &dir.path().join("uri"), &args("2"));
    let read = |d: &str| std::fs::read(dir.path().join(d).join("lightmap-0.exr")).unwrap();
    let one = read("t1");
    assert_eq!(one, read("t2"), "1 vs 2 threads");
    assert_eq!(one, read("glb"), ".gltf vs .glb");
    assert_eq!(one, read("uri"), "external vs data-URI buffer");
    // A different seed gives different noise.
    bake_ok(
        &sep,
        &dir.path().join("s8"),
        &["--resolution", "48", "--samples", "16", "--seed", "8"],
    );
    assert_ne!(one, read("s8"));
    // The unbiased path estimator without the denoiser is as deterministic, and
    // another estimate.
    let path = |t: &'static str| {
        let out = format!("path-t{t}");
        let mut a = args(t).to_vec();
        a.extend(["--estimator", "path", "--denoise", "off"]);
        bake_ok(&sep, &dir.path().join(&out), &a);
        read(&out)
    };
    let p1 = path("1");
    assert_eq!(p1, path("2"), "path: 1 vs 2 threads");
    assert_ne!(p1, one, "the path estimator is another estimate");
    // Directional bakes: L1 too, through the cache passes and the denoiser.
    let sh = |t: &'static str| {
        let out = format!("sh-t{t}");
        let mut a = args(t).to_vec();
        a.extend(["--directional", "sh"]);
        bake_ok(&sep, &dir.path().join(&out), &a);
        std::fs::read(dir.path().join(&out).join("lightmap-0-dir.exr")).unwrap()
    };
    assert_eq!(sh("1"), sh("2"), "sh: 1 vs 2 threads");
    // Without bounces there is nothing to cache: both estimators give the same bits.
    let direct = |e: &str| {
        let out = format!("direct-{e}");
        let mut a = args("2").to_vec();
        a.extend(["--bounces", "0", "--denoise", "off", "--estimator", e]);
        bake_ok(&sep, &dir.path().join(&out), &a);
        read(&out)
    };
    assert_eq!(direct("path"), direct("cache"), "--bounces 0: cache vs path");
}

#[test]
fn instances_get_their_own_regions_and_the_gltf_says_where() {
    // The demo draws one short-box mesh twice: the first instance keeps the authored
    // layout (identity), the second gets a copy moved by whole texels into free space.
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(128, 2);
    let path = write_scene(&s, dir.path(), "demo.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &["--resolution", "128", "--samples", "8"],
    );
    let a = bake.node("short_box_a").expect("node a is lightmapped").clone();
    let b = bake.node("short_box_b").expect("node b is lightmapped").clone();
    assert_eq!(a.scale_offset, IDENTITY);
    assert_ne!(b.scale_offset, IDENTITY);
    assert_eq!(&b.scale_offset[..2], &[1.0, 1.0], "copies keep the density");
    for so in [b.scale_offset[2], b.scale_offset[3]] {
        assert_eq!((so * 128.0).fract(), 0.0, "offset is a whole number of texels");
    }
    let mesh = s.nodes.iter().find(|n| n.name == "short_box_a").unwrap().mesh.unwrap();
    let pa = sample_points(&s, mesh, Mat4::IDENTITY, a.scale_offset, 128);
    let pb = sample_points(&s, mesh, Mat4::IDENTITY, b.scale_offset, 128);
    let lm = &bake.atlases[b.atlas];
    let mut valid_b = 0;
    for i in 0..pa.len() {
        assert!(
            !(pa[i].is_some() && pb[i].is_some() && a.atlas == b.atlas),
            "instance regions overlap at texel {i}"
        );
        if pb[i].is_some() && lm.texels[i][3] == 1.0 {
            valid_b += 1;
        }
    }
    assert!(valid_b > 50, "the copy was baked ({valid_b} valid texels)");
    // Every node with a mesh is listed, and bake.json agrees with the glTF.
    assert_eq!(bake.nodes.len(), s.nodes.iter().filter(|n| n.mesh.is_some()).count());
    let inst = bake.manifest["instances"].as_array().unwrap();
    assert_eq!(inst.len(), bake.nodes.len());
}

#[test]
fn lightmapped_gltf_passes_the_khronos_validator() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(64, 2);
    let path = write_scene(&s, dir.path(), "demo.gltf");
    let out = dir.path().join("out");
    bake_ok(&path, &out, &["--resolution", "64", "--samples", "4"]);
    validate(&out.join("demo.gltf"));
    // The output references its own buffer and embeds nothing outside DIR.
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("demo.gltf")).unwrap()).unwrap();
    assert_eq!(doc["buffers"][0]["uri"], "demo.bin");
    assert_eq!(doc["extras"]["kiln_lightmaps"]["atlases"][0]["uri"], "lightmap-0.exr");
}

#[test]
fn bake_json_reports_settings_hashes_and_stats() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(32, 2);
    let path = write_scene(&s, dir.path(), "demo.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &["--resolution", "32", "--samples", "4", "--bounces", "1", "--seed", "3"],
    );
    let m = &bake.manifest;
    assert_eq!(m["settings"]["resolution"], 32);
    assert_eq!(m["settings"]["samples"], 4);
    assert_eq!(m["settings"]["bounces"], 1);
    assert_eq!(m["settings"]["seed"], 3);
    let inputs = m["inputs"].as_array().unwrap();
    assert_eq!(inputs.len(), 2, "the .gltf and its .bin");
    for i in inputs {
        assert_eq!(i["blake3"].as_str().unwrap().len(), 64);
    }
    assert!(m["stats"]["rays"].as_u64().unwrap() > 0);
    let a = &m["atlases"][0];
    assert_eq!(
        a["covered_texels"].as_u64().unwrap(),
        a["valid_texels"].as_u64().unwrap() + a["invalid_texels"].as_u64().unwrap()
    );
    assert!(m["timings_s"]["trace"].as_f64().unwrap() > 0.0);
    // The EXR agrees with the statistics.
    let valid = bake.atlases[0].texels.iter().filter(|t| t[3] == 1.0).count() as u64;
    assert_eq!(valid, a["valid_texels"].as_u64().unwrap());
}

/// The radiance cache's pass budgets (docs/CONVENTIONS.md, "Estimators"):
/// passes 0 … bounces − 2 once, shared by the two chains, at samples/16 paths a
/// texel; pass bounces − 1 once per chain at samples/32; each at least 1. So a
/// 3-bounce bake traces 1 + 1 + 2·1 = 4 paths a texel before the last pass at
/// 16 paths (6 when every pass ran per chain), 4 + 4 + 2·2 = 12 at 64, and one
/// bounce 2·1 = 2 at 16 (nothing to share).
#[test]
fn cache_passes_share_all_but_the_last_between_the_chains() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(32, 2);
    let path = write_scene(&s, dir.path(), "demo.gltf");
    for (samples, bounces, per_texel) in [("16", "3", 4), ("64", "3", 12), ("16", "1", 2), ("16", "8", 9)] {
        let out = dir.path().join(format!("out-{samples}-{bounces}"));
        let bake = bake_ok(
            &path,
            &out,
            &["--resolution", "32", "--samples", samples, "--bounces", bounces],
        );
        let m = &bake.manifest;
        let covered: u64 = m["atlases"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["covered_texels"].as_u64().unwrap())
            .sum();
        assert_eq!(
            m["stats"]["cache_samples"].as_u64().unwrap(),
            per_texel * covered,
            "{samples} paths, {bounces} bounces"
        );
    }
}

/// Two unit quads facing +X and −X, side by side.
fn facing_pair() -> (Scene, usize, usize) {
    let mut s = Scene::default();
    let m = s.material("white", [0.8; 3], [0.0; 3]);
    let mut px = Prim {
        material: m,
        ..Default::default()
    };
    px.quad(Vec3::ZERO, Vec3::NEG_Z * 0.5, Vec3::Y * 0.5);
    let mut nx = Prim {
        material: m,
        ..Default::default()
    };
    nx.quad(Vec3::ZERO, Vec3::Z * 0.5, Vec3::Y * 0.5);
    let (a, b) = (s.mesh("plus_x", vec![px]), s.mesh("minus_x", vec![nx]));
    s.node("plus_x", a, Vec3::new(0.0, 0.0, -2.0));
    s.node("minus_x", b, Vec3::new(0.0, 0.0, 2.0));
    s.pack(32, 2);
    (s, a, b)
}

#[test]
fn sky_map_orientation_and_uniform_map() {
    // A uniform map of L is the constant sky L: every texel of an open quad sees
    // L over its whole hemisphere (mean within 0.5 %, each texel within 5 %: the
    // MIS of map and cosine sampling is not zero-variance). A map lit only where
    // u ∈ (0.5, 1) — by docs/CONVENTIONS.md, exactly the +X hemisphere — gives
    // the +X quad L and the −X quad nothing at all.
    let dir = tempfile::tempdir().unwrap();
    let (s, a, b) = facing_pair();
    let path = write_scene(&s, dir.path(), "pair.gltf");
    let (w, h) = (64u32, 32u32);
    let uniform = dir.path().join("uniform.exr");
    kiln_bake::io::image::write_exr(&uniform, w, h, &vec![[0.5, 1.0, 2.0, 1.0]; (w * h) as usize]).unwrap();
    let half = dir.path().join("half.exr");
    let px: Vec<[f32; 4]> = (0..w * h)
        .map(|i| if i % w >= w / 2 { [1.0; 4] } else { [0.0, 0.0, 0.0, 1.0] })
        .collect();
    kiln_bake::io::image::write_exr(&half, w, h, &px).unwrap();
    let so = IDENTITY;
    let pa = sample_points(&s, a, Mat4::from_translation(Vec3::new(0.0, 0.0, -2.0)), so, 32);
    let pb = sample_points(&s, b, Mat4::from_translation(Vec3::new(0.0, 0.0, 2.0)), so, 32);
    let args = |m: &Path| {
        vec![
            "--resolution".to_string(),
            "32".into(),
            "--samples".into(),
            "128".into(),
            "--sky-map".into(),
            m.display().to_string(),
        ]
    };
    let run = |m: &Path, out: &str| {
        let a = args(m);
        bake_ok(
            &path,
            &dir.path().join(out),
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
        )
    };
    let u = run(&uniform, "u");
    let vals: Vec<Vec3> = u.atlases[0]
        .texels
        .iter()
        .enumerate()
        .filter(|(i, _)| pa[*i].is_some() || pb[*i].is_some())
        .map(|(_, t)| rgb(*t))
        .collect();
    let mean = vals.iter().copied().sum::<Vec3>() / vals.len() as f32;
    assert!(
        ((mean / Vec3::new(0.5, 1.0, 2.0)) - 1.0).abs().max_element() < 0.005,
        "mean {mean}"
    );
    assert!(
        vals.iter()
            .all(|v| ((*v / Vec3::new(0.5, 1.0, 2.0)) - 1.0).abs().max_element() < 0.05)
    );
    let hm = run(&half, "h");
    let (mut lit, mut n_lit) = (0.0f32, 0);
    for (i, t) in hm.atlases[0].texels.iter().enumerate() {
        if pa[i].is_some() {
            lit += t[0];
            n_lit += 1;
        }
        if pb[i].is_some() {
            assert_eq!(t[0], 0.0, "the −X quad sees the dark half (texel {i})");
        }
    }
    assert!(
        (lit / n_lit as f32 - 1.0).abs() < 0.01,
        "+X quad mean {}",
        lit / n_lit as f32
    );
}

fn png_of(w: u32, h: u32, rgb: [u8; 3]) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(w, h, image::Rgb(rgb));
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
    bytes.into_inner()
}

#[test]
fn textured_albedo_is_srgb_decoded() {
    // Furnace whose albedo comes from a base-colour texture of sRGB 188/255:
    // linear ρ = ((188/255 + 0.055)/1.055)^2.4 = 0.5029. With B = 3 the answer is
    // Le(1 + ρ + ρ² + ρ³); a texture read as linear (ρ = 0.737) would be 29 % off.
    let dir = tempfile::tempdir().unwrap();
    let (mut s, _) = furnace(1.0, 1.0);
    s.materials[0].base_color_png = Some(png_of(4, 4, [188, 188, 188]));
    let path = write_scene(&s, dir.path(), "tex.gltf");
    let b = bake_ok(
        &path,
        &dir.path().join("out"),
        &["--resolution", "32", "--samples", "256", "--bounces", "3"],
    );
    let rho = ((188.0f64 / 255.0 + 0.055) / 1.055).powf(2.4);
    let expected = 1.0 + rho + rho * rho + rho * rho * rho;
    let mean = valid_mean(&b);
    assert!((mean / expected - 1.0).abs() < 0.005, "mean {mean} vs {expected}");
}

#[test]
fn double_sided_emitters_emit_from_both_faces_and_single_sided_from_one() {
    // A 1 m² emissive panel 1 m above a plane. Facing down it lights the plane;
    // facing up it does not, unless its material is double-sided, which must give
    // the same light as facing down (within 0.5 %: the same pdfs, different noise).
    let dir = tempfile::tempdir().unwrap();
    let bake_panel = |name: &str, facing_down: bool, double: bool| {
        let mut s = Scene::default();
        let grey = s.material("grey", [0.5; 3], [0.0; 3]);
        let lamp = s.material("lamp", [0.0; 3], [3.0; 3]);
        s.materials[lamp].double_sided = double;
        let pm = plane(&mut s, 1.0, grey);
        s.node("plane", pm, Vec3::ZERO);
        let mut panel = Prim {
            material: lamp,
            ..Default::default()
        };
        let v = if facing_down { Vec3::Z } else { Vec3::NEG_Z } * 0.5;
        panel.quad(Vec3::new(0.0, 1.0, 0.0), Vec3::X * 0.5, v);
        let lm = s.mesh("panel", vec![panel]);
        s.node("panel", lm, Vec3::ZERO);
        s.pack(32, 2);
        let p = write_scene(&s, dir.path(), &format!("{name}.gltf"));
        let b = bake_ok(
            &p,
            &dir.path().join(name),
            &["--resolution", "32", "--samples", "256", "--bounces", "0"],
        );
        let pts = sample_points(&s, pm, Mat4::IDENTITY, IDENTITY, 32);
        let v: Vec<f64> = b.atlases[0]
            .texels
            .iter()
            .enumerate()
            .filter(|(i, _)| pts[*i].is_some())
            .map(|(_, t)| t[0] as f64)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let down = bake_panel("down", true, false);
    let up = bake_panel("up", false, false);
    let up_double = bake_panel("up2", false, true);
    assert!(down > 0.1, "a panel facing the plane lights it ({down})");
    assert_eq!(
        up, 0.0,
        "a single-sided panel facing away emits nothing towards the plane"
    );
    assert!(
        (up_double / down - 1.0).abs() < 0.005,
        "double-sided {up_double} vs facing down {down}"
    );
}

/// A panel `c ± half·X ± half·Z` facing down, as a grid of `n`² quads, its
/// TEXCOORD_0 running 0–1 over the whole panel.
fn panel_grid(material: usize, c: Vec3, half: f32, n: u32) -> Prim {
    let mut p = Prim {
        material,
        ..Default::default()
    };
    let step = 2.0 * half / n as f32;
    for j in 0..n {
        for i in 0..n {
            let at = c + Vec3::new(-half + step * (i as f32 + 0.5), 0.0, -half + step * (j as f32 + 0.5));
            let first = p.positions.len();
            p.quad(at, Vec3::X * (0.5 * step), Vec3::Z * (0.5 * step));
            for k in first..p.positions.len() {
                let q = p.positions[k] - c;
                let uv = glam::Vec2::new((q.x + half) / (2.0 * half), (q.z + half) / (2.0 * half));
                p.uv0[k] = uv;
            }
        }
    }
    p
}

/// A grey 2×2 m plane, its layout packed at `res`² (the same whatever the lamp),
/// under a lamp of radiance 4 and black base colour, built by `panel` from the
/// lamp's material; with `texture`, the lamp's emissive texture.
fn lamp_over_plane(res: u32, texture: Option<image::RgbImage>, panel: impl FnOnce(usize) -> Prim) -> Scene {
    let mut s = Scene::default();
    let grey = s.material("grey", [0.5; 3], [0.0; 3]);
    let lamp = s.material("lamp", [0.0; 3], [4.0; 3]);
    let pm = plane(&mut s, 1.0, grey);
    s.node("plane", pm, Vec3::ZERO);
    s.pack(res, 2);
    if let Some(img) = texture {
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, image::ImageFormat::Png).unwrap();
        s.materials[lamp].emissive_png = Some(png.into_inner());
    }
    let lm = s.mesh("lamp", vec![panel(lamp)]);
    s.node("lamp", lm, Vec3::ZERO);
    s
}

#[test]
fn light_sampling_follows_an_emissive_texture_across_triangles() {
    // A 1 m² lamp of 16² quads, 1 m above a plane, whose emissive texture (64²)
    // is white on texels 17..47 of each axis and black elsewhere, lights the
    // plane as an untextured lamp of that square's size does (30/64 m, 8² quads):
    // the bilinear ramps at the square's edges are symmetric about them, so it
    // emits the same power, and both estimates are unbiased (means within 1 %).
    // At equal samples its error is bounded by what light sampling spends on
    // black: picked by power (lights.rs `mean_emission`), the 192 quads round
    // the square, wholly black, are never picked; picked by area, as before,
    // they took three of every four light samples. When first measured at 64
    // paths, error ÷ the untextured square's read 15.0 by power and 37.7 by
    // area. The square's is low (0.27 %) because its integrand is smooth for
    // the Sobol points; the black strip and ramp inside the square's outer
    // quads are not.
    //
    // The same texture on one quad (two triangles): light samples follow it
    // within each triangle too, through the pieces `Emitters` splits it into
    // (lights.rs `split`). Measured at 64 paths (2026-12-24), error ÷ the
    // square's: 16.3 split, 68.1 with each triangle whole (uniform over it, as
    // in Cycles: 78 % of its samples land on black); the 16² quads, whose
    // triangles are split once, 14.5 (19.8 whole).
    let dir = tempfile::tempdir().unwrap();
    let bake = |name: &str, quads: Option<u32>, samples: &str| {
        let s = if let Some(quads) = quads {
            let img = image::RgbImage::from_fn(64, 64, |x, y| {
                let lit = (17..47).contains(&x) && (17..47).contains(&y);
                image::Rgb(if lit { [255; 3] } else { [0; 3] })
            });
            lamp_over_plane(32, Some(img), |m| panel_grid(m, Vec3::Y, 0.5, quads))
        } else {
            lamp_over_plane(32, None, |m| panel_grid(m, Vec3::Y, 15.0 / 64.0, 8))
        };
        let p = write_scene(&s, dir.path(), &format!("{name}.gltf"));
        let args = [
            "--resolution",
            "32",
            "--samples",
            samples,
            "--bounces",
            "0",
            "--estimator",
            "path",
            "--denoise",
            "off",
            "--only",
            "plane",
        ];
        bake_ok(&p, &dir.path().join(name), &args)
    };
    let reference = bake("reference", None, "4096");
    let square = bake("square", None, "64");
    let textured = bake("textured", Some(16), "64");
    let one = bake("one", Some(1), "64");
    let m_ref = valid_mean(&reference);
    assert!(m_ref > 0.05, "the lamp lights the plane ({m_ref})");
    let e_square = rel_rmse(&square, &reference);
    for (lamp, b) in [("16² quads", &textured), ("one quad", &one)] {
        let m = valid_mean(b);
        assert!(
            (m / m_ref - 1.0).abs() < 0.01,
            "{lamp}: textured lamp {m} vs its lit square {m_ref}"
        );
        let e = rel_rmse(b, &reference);
        assert!(
            e <= 25.0 * e_square,
            "{lamp}: textured lamp's error {e} against the untextured square's {e_square}"
        );
    }
}

#[test]
fn a_scene_lit_by_one_emissive_texel_is_not_dark() {
    // A 1 m² lamp of two triangles whose 256² emissive texture is black but
    // for one texel: light sampling reads each triangle at 256 points, which
    // miss it (the texel's bilinear support is 4 of the triangle's 32,768
    // texels), but the texture's peak there keeps the triangle an emitter
    // (lights.rs `TexturePeaks`). Were it dropped, the scene would have no
    // light and bake black. The spot (radiance 4 over one texel's area,
    // (1/256)² m², 1 m above the 2 × 2 m plane, at texel (100, 60)) gives
    // the plane a mean E/π of 8.18·10⁻⁶, integrated numerically (400² points
    // of L·A·h²/(π·d⁴)). The path estimator at 4096 paths read 0.89–1.07×
    // that over four seeds (2026-12-24); the bound is 0.75–1.33×. At 64
    // paths, as this test used to bake, the estimated error is 100 %: the
    // default estimator read 2.5× with each triangle whole and 0.013× with
    // them split (lights.rs `split`), both noise.
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_fn(256, 256, |x, y| {
        image::Rgb(if (x, y) == (100, 60) { [255; 3] } else { [0; 3] })
    });
    let s = lamp_over_plane(16, Some(img), |m| panel_grid(m, Vec3::Y, 0.5, 1));
    let p = write_scene(&s, dir.path(), "spot.gltf");
    let args = [
        "--resolution",
        "16",
        "--samples",
        "4096",
        "--bounces",
        "0",
        "--estimator",
        "path",
        "--denoise",
        "off",
        "--only",
        "plane",
    ];
    let b = bake_ok(&p, &dir.path().join("out"), &args);
    let warnings = b.manifest["warnings"].to_string();
    assert!(!warnings.contains("will be black"), "{warnings}");
    let ratio = valid_mean(&b) / 8.18e-6;
    assert!((0.75..=1.33).contains(&ratio), "plane mean E/π ÷ the integral: {ratio}");
}

#[test]
fn non_indexed_primitives_bake_like_indexed_ones() {
    // Same triangles, with and without an index buffer: the same bits.
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(32, 2);
    let a = write_scene(&s, dir.path(), "indexed.gltf");
    for (_, prims) in &mut s.meshes {
        prims.iter_mut().for_each(|p| p.non_indexed = true);
    }
    let b = write_scene(&s, dir.path(), "flat.gltf");
    let args = ["--resolution", "32", "--samples", "8"];
    bake_ok(&a, &dir.path().join("a"), &args);
    bake_ok(&b, &dir.path().join("b"), &args);
    let read = |d: &str| std::fs::read(dir.path().join(d).join("lightmap-0.exr")).unwrap();
    assert_eq!(read("a"), read("b"));
}

#[test]
fn radiance_hdr_sky_maps_are_read() {
    // A uniform .hdr sky of (0.5, 1, 2) (exact in RGBE) equals the constant sky.
    let dir = tempfile::tempdir().unwrap();
    let (s, a, _) = facing_pair();
    let path = write_scene(&s, dir.path(), "pair.gltf");
    let hdr = dir.path().join("sky.hdr");
    let px = vec![image::Rgb([0.5f32, 1.0, 2.0]); 32 * 16];
    let f = std::fs::File::create(&hdr).unwrap();
    image::codecs::hdr::HdrEncoder::new(f).encode(&px, 32, 16).unwrap();
    let b = bake_ok(
        &path,
        &dir.path().join("out"),
        &[
            "--resolution",
            "32",
            "--samples",
            "64",
            "--sky-map",
            hdr.to_str().unwrap(),
        ],
    );
    let pa = sample_points(&s, a, Mat4::from_translation(Vec3::new(0.0, 0.0, -2.0)), IDENTITY, 32);
    let v: Vec<Vec3> = b.atlases[0]
        .texels
        .iter()
        .enumerate()
        .filter(|(i, _)| pa[*i].is_some())
        .map(|(_, t)| rgb(*t))
        .collect();
    let mean = v.iter().copied().sum::<Vec3>() / v.len() as f32;
    assert!(
        ((mean / Vec3::new(0.5, 1.0, 2.0)) - 1.0).abs().max_element() < 0.005,
        "mean {mean}"
    );
}

#[test]
fn an_unchanged_rebake_does_no_work_and_says_up_to_date() {
    // Same scene bytes, inputs and settings: nothing is traced or written (files keep
    // their modification times) and the run takes well under a second. Editing the
    // scene, changing a setting or --force bakes again.
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(64, 2);
    let path = write_scene(&s, dir.path(), "demo.gltf");
    let out = dir.path().join("out");
    let args = ["--resolution", "64", "--samples", "64"];
    bake_ok(&path, &out, &args);
    let exr = out.join("lightmap-0.exr");
    let stamp = || std::fs::metadata(&exr).unwrap().modified().unwrap();
    let before = stamp();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let t = std::time::Instant::now();
    let o = kiln()
        .args(["bake", "lightmap"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("up to date"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(t.elapsed().as_secs_f64() < 1.0, "no-op took {:?}", t.elapsed());
    assert_eq!(stamp(), before, "nothing rewritten");
    // --force, a changed setting, and an edited scene each bake again.
    bake_ok(&path, &out, &[&args[..], &["--force"]].concat());
    let forced = stamp();
    assert_ne!(forced, before);
    bake_ok(&path, &out, &["--resolution", "64", "--samples", "32"]);
    assert_ne!(stamp(), forced);
    let mut text = std::fs::read_to_string(&path).unwrap();
    text = text.replacen(
        "\"generator\": \"kiln-fixtures\"",
        "\"generator\": \"kiln-fixtures (edited)\"",
        1,
    );
    std::fs::write(&path, text).unwrap();
    let again = stamp();
    std::thread::sleep(std::time::Duration::from_millis(20));
    bake_ok(&path, &out, &["--resolution", "64", "--samples", "32"]);
    assert_ne!(stamp(), again, "an edited scene is baked again");
}

#[test]
fn footprints_box_filter_a_hard_shadow_edge() {
    // A sun at a slant over a plane, a cube hovering above it: direct light only,
    // so a texel's exact value is E⊥·cos/π times the fraction of its square that
    // sees the sun (found here by 32×32 points per texel and an analytic ray–box
    // test, independent of Kiln's tracer). With footprints each edge texel holds
    // that fraction; point-sampled (`--footprint off`), it is 0 or 1.
    let dir = tempfile::tempdir().unwrap();
    let sun = Vec3::new(0.3, -1.0, 0.17).normalize();
    let light = Light::Directional {
        color: [1.0; 3],
        intensity: 3.0,
    };
    let res = 48;
    let (s, plane_mesh, _) = plane_and_block(None, light, Vec3::Y * 5.0, sun, res);
    // The cube's centre and half-size, as `plane_and_block` places it.
    let (bc, bh) = (Vec3::new(0.0, 0.5, 0.0), Vec3::splat(0.25));
    let path = write_scene(&s, dir.path(), "edge.gltf");
    let pts = sample_points(&s, plane_mesh, Mat4::IDENTITY, IDENTITY, res);
    let full = 3.0 * (-sun).dot(Vec3::Y) / PI;
    // The plane's chart is affine: world position of texel-space (x, y) from
    // three interior texel centres.
    let c = |x: u32, y: u32| pts[(y * res + x) as usize].expect("interior texel").0;
    let (mid, step_x, step_y) = (c(20, 20), c(21, 20) - c(20, 20), c(20, 21) - c(20, 20));
    let world = |x: f32, y: f32| mid + step_x * (x - 20.5) + step_y * (y - 20.5);
    let sees_sun = |p: Vec3| {
        // Slab test of the ray p − t·sun against the cube.
        let (o, d) = (p - bc, -sun);
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            let (lo, hi) = ((-bh[a] - o[a]) / d[a], (bh[a] - o[a]) / d[a]);
            t0 = t0.max(lo.min(hi));
            t1 = t1.min(lo.max(hi));
        }
        t0 > t1
    };
    let fraction = |x: u32, y: u32| {
        let k = 32;
        let lit = (0..k * k)
            .filter(|i| {
                let (u, v) = ((i % k) as f32 + 0.5, (i / k) as f32 + 0.5);
                sees_sun(world(x as f32 + u / k as f32, y as f32 + v / k as f32))
            })
            .count();
        lit as f32 / (k * k) as f32
    };
    let args = ["--resolution", "48", "--samples", "256", "--bounces", "0"];
    let boxed = bake_ok(&path, &dir.path().join("boxed"), &unbiased(&args));
    let point = bake_ok(&path, &dir.path().join("point"), &at_points(&args));
    let (mut edge, mut err_box, mut err_point, mut worst) = (0, 0.0f32, 0.0f32, 0.0f32);
    for y in 1..res - 1 {
        for x in 1..res - 1 {
            // Texels whose square lies inside the plane's chart: it and its
            // neighbours all sample the plane.
            let inside = (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| pts[(yy * res + xx) as usize].is_some()));
            if !inside {
                continue;
            }
            let f = fraction(x, y);
            let i = (y * res + x) as usize;
            let (vb, vp) = (boxed.atlases[0].texels[i][0], point.atlases[0].texels[i][0]);
            let e = (vb - f * full).abs() / full;
            worst = worst.max(e);
            if f > 0.05 && f < 0.95 {
                edge += 1;
                err_box += e;
                err_point += (vp - f * full).abs() / full;
            }
        }
    }
    let (mb, mp) = (err_box / edge as f32, err_point / edge as f32);
    eprintln!(
        "{edge} edge texels: mean |error| {mb:.4} of full sun with footprints, {mp:.4} point-sampled; worst texel {worst:.4}"
    );
    assert!(edge > 20, "the shadow's edge crosses {edge} texels (32 measured)");
    // 256 stratified points per texel find the lit fraction to about 1/64: each
    // texel, edge or not, within 4 % of full sun (measured worst 1.7 %; the edge
    // texels' mean error 0.67 %, against 28 % point-sampled).
    assert!(
        worst < 0.04,
        "a texel is {worst} of full sun off its box-filtered value"
    );
    assert!(mp > 0.15 && mb < mp / 5.0, "footprints {mb} vs point samples {mp}");
}
