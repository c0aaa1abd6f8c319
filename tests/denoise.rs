//! `--denoise on` end to end: hard shadow edges stay hard, the bake stays
//! deterministic, the error estimate stays conservative. (Chart and invalid-texel
//! separation are exact properties, tested on synthetic atlases in
//! crates/bake/src/lightmap/denoise.rs.)

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Light, Prim, Scene};

/// A 4×4 plane under a sun straight overhead and a grey sky, half of it shadowed
/// by a floating 8×4 board above x < 0: a perfectly hard direct-shadow edge at
/// x = 0 (a directional light has no penumbra) over noisy indirect light.
fn shadowed_plane() -> (Scene, usize) {
    let mut s = Scene::default();
    let m = s.material("white", [0.6; 3], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    let mut board = Prim {
        material: m,
        ..Default::default()
    };
    board.quad(Vec3::new(-2.0, 0.6, 0.0), Vec3::X * 2.0, Vec3::Z * 4.0);
    let bm = s.mesh("board", vec![board]);
    let b = s.node("board", bm, Vec3::ZERO);
    s.nodes[b].extras = Some(serde_json::json!({"kiln": {"lightmap": false}}));
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 3.0,
        },
        Vec3::new(0.0, 5.0, 0.0),
        Vec3::NEG_Y,
    );
    s.pack(64, 2);
    (s, mesh)
}

/// 10–90 % width of the shadow edge, in texels: the plane's texels binned into
/// texel-wide columns of world x, the mean of each, and the distance between the
/// first columns past 10 % and 90 % of the way from the shadowed to the lit level.
fn edge_width(bake: &kiln_runtime::Bake, scene: &Scene, mesh: usize) -> f32 {
    let res = 64;
    let so = bake.node("plane").unwrap().scale_offset;
    let pts = sample_points(scene, mesh, Mat4::IDENTITY, so, res);
    // Texel pitch in world x: the smallest gap between distinct sample x's.
    let mut cols: std::collections::BTreeMap<i32, (f32, u32)> = Default::default();
    let mut step = f32::MAX;
    let xs: Vec<f32> = pts.iter().flatten().map(|(p, _)| p.x).collect();
    let mut sorted = xs.clone();
    sorted.sort_by(f32::total_cmp);
    sorted.dedup();
    for w in sorted.windows(2) {
        if w[1] - w[0] > 1e-4 {
            step = step.min(w[1] - w[0]);
        }
    }
    for (i, p) in pts.iter().enumerate() {
        let Some((p, _)) = p else { continue };
        let t = bake.atlases[0].texels[i];
        let c = cols.entry((p.x / step).round() as i32).or_default();
        c.0 += rgb(t).x;
        c.1 += 1;
    }
    let profile: Vec<(f32, f32)> = cols.iter().map(|(k, (s, n))| (*k as f32, s / *n as f32)).collect();
    let level = |f: &dyn Fn(f32) -> bool| {
        let v: Vec<f32> = profile.iter().filter(|(x, _)| f(*x * step)).map(|(_, v)| *v).collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    let (dark, lit) = (level(&|x| x < -0.5), level(&|x| x > 0.5));
    let cross = |q: f32| {
        profile
            .iter()
            .find(|(_, v)| *v > dark + q * (lit - dark))
            .map(|(x, _)| *x)
            .unwrap()
    };
    cross(0.9) - cross(0.1)
}

#[test]
fn a_hard_shadow_edge_keeps_its_width_and_the_error_estimate_holds() {
    // The unbiased bake at 1024 paths is the reference edge; the denoised 32-path
    // bake must keep its 10–90 % width within one texel (the bound) and
    // land closer to the reference than the noisy 32-path bake it came from. Its
    // reported error estimate must lie within 0.8–1.25× of its measured error
    // (the bound), the reference's own noise (its bake.json estimate,
    // reliable for unfiltered bakes) taken out in quadrature: measured 0.0083
    // against 0.0094.
    let d = tempfile::tempdir().unwrap();
    let (s, mesh) = shadowed_plane();
    let p = write_scene(&s, d.path(), "edge.gltf");
    // The unbiased estimator throughout: this is the denoiser's test.
    let common = [
        "--resolution",
        "64",
        "--bounces",
        "2",
        "--sky",
        "0.3,0.3,0.3",
        "--estimator",
        "path",
    ];
    let reference = bake_ok(
        &p,
        &d.path().join("ref"),
        &[&common[..], &["--samples", "1024", "--seed", "1", "--denoise", "off"]].concat(),
    );
    let noisy = bake_ok(
        &p,
        &d.path().join("noisy"),
        &[&common[..], &["--samples", "32", "--denoise", "off"]].concat(),
    );
    let den = bake_ok(
        &p,
        &d.path().join("den"),
        &[&common[..], &["--samples", "32", "--denoise", "on"]].concat(),
    );
    let (wr, wd) = (edge_width(&reference, &s, mesh), edge_width(&den, &s, mesh));
    eprintln!(
        "edge widths: unbiased {wr}, denoised {wd}, noisy {}",
        edge_width(&noisy, &s, mesh)
    );
    assert!(
        (wd - wr).abs() <= 1.0,
        "10–90 % edge width {wd} texels denoised vs {wr} unbiased"
    );
    let (en, ed) = (rel_rmse(&noisy, &reference), rel_rmse(&den, &reference));
    eprintln!(
        "rel. RMSE: noisy {en:.4}, denoised {ed:.4}; estimate {}",
        den.manifest["error"]["estimated_rel_rmse"]
    );
    assert!(ed < 0.7 * en, "denoised error {ed:.4} vs noisy {en:.4}");
    let estimate = den.manifest["error"]["estimated_rel_rmse"].as_f64().unwrap();
    let ref_noise = reference.manifest["error"]["estimated_rel_rmse"].as_f64().unwrap();
    let measured = (ed * ed - ref_noise * ref_noise).max(0.0).sqrt();
    assert!(
        (0.8..=1.25).contains(&(estimate / measured)),
        "estimate {estimate:.4} vs measured {measured:.4} (reference noise {ref_noise:.4} removed)"
    );
}

#[test]
fn denoised_bakes_are_bit_identical_across_thread_counts() {
    let d = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::demo_room();
    s.pack(48, 2);
    let p = write_scene(&s, d.path(), "demo.gltf");
    let args = |t: &'static str| {
        [
            "--resolution",
            "48",
            "--samples",
            "8",
            "--denoise",
            "on",
            "--threads",
            t,
        ]
    };
    bake_ok(&p, &d.path().join("t1"), &args("1"));
    bake_ok(&p, &d.path().join("t2"), &args("2"));
    let read = |n: &str| std::fs::read(d.path().join(n).join("lightmap-0.exr")).unwrap();
    assert_eq!(read("t1"), read("t2"));
    bake_ok(
        &p,
        &d.path().join("off"),
        &["--resolution", "48", "--samples", "8", "--denoise", "off"],
    );
    assert_ne!(read("t1"), read("off"), "--denoise on changed nothing");
}
