//! `--indirect sparse` end to end: direct light stays per texel bit for bit,
//! interpolation never crosses charts, a constant field stays exact, the bake is
//! deterministic, and what it cannot combine with is refused.

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Light, Prim, Scene};

/// Two 4×4 floors 20 apart, each in front of a 4-high wall that is not light
/// mapped: floor A's wall reflects red only, floor B's green only, and a white
/// sun lights floors and walls under a black sky. A black, double-sided divider
/// between them (in the sun's plane: it shades neither) hides each floor from
/// the other's wall. So floor A's indirect light has no green and floor B's no
/// red, exactly (every bounce off a floor returns to its own wall, whose albedo
/// lacks that channel), while their direct light is white.
fn two_walls() -> (Scene, [usize; 2]) {
    let mut s = Scene::default();
    let white = s.material("white", [0.7; 3], [0.0; 3]);
    let xs = [-10.0f32, 10.0];
    let floors = xs.map(|x| {
        let mesh = plane(&mut s, 2.0, white);
        s.node(
            if x < 0.0 { "floor-a" } else { "floor-b" },
            mesh,
            Vec3::new(x, 0.0, 0.0),
        );
        mesh
    });
    // The floors alone are light mapped and packed; walls and divider are not.
    s.pack(64, 1);
    let unmapped = |s: &mut Scene, name: &str, material: usize, c: Vec3, u: Vec3, v: Vec3| {
        let mut p = Prim {
            material,
            ..Default::default()
        };
        p.quad(c, u, v);
        let m = s.mesh(name, vec![p]);
        let n = s.node(name, m, Vec3::ZERO);
        s.nodes[n].extras = Some(serde_json::json!({"kiln": {"lightmap": false}}));
    };
    for (x, name, albedo) in [(xs[0], "wall-a", [1.0, 0.0, 0.0]), (xs[1], "wall-b", [0.0, 1.0, 0.0])] {
        let m = s.material(name, albedo, [0.0; 3]);
        unmapped(&mut s, name, m, Vec3::new(x, 2.0, -2.0), Vec3::X * 2.0, Vec3::Y * 2.0);
    }
    let black = s.material("divider", [0.0; 3], [0.0; 3]);
    s.materials[black].double_sided = true;
    unmapped(
        &mut s,
        "divider",
        black,
        Vec3::new(0.0, 500.0, 0.0),
        Vec3::Y * 500.0,
        Vec3::Z * 1000.0,
    );
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 3.0,
        },
        Vec3::new(0.0, 10.0, 10.0),
        Vec3::new(0.0, -1.0, -1.0),
    );
    (s, floors)
}

#[test]
fn direct_light_is_per_texel_and_no_chart_reads_another() {
    // The sparse bake's texels are direct + interpolated indirect. Its direct
    // part is the bounce-free bake's, sample for sample (same samples, seed and
    // sampler dimensions), so on floor A the green channel, which only direct
    // light reaches, equals the bounce-free bake's to float rounding, and on
    // floor B the red one. One weight from the other floor's chart (right beside
    // it in the atlas, one texel of gutter apart) would add the other wall's
    // colour. Meanwhile the indirect light is there: red on A, green on B.
    let d = tempfile::tempdir().unwrap();
    let (s, floors) = two_walls();
    let p = write_scene(&s, d.path(), "walls.gltf");
    let common = ["--resolution", "64", "--samples", "32", "--denoise", "off"];
    let sparse = bake_ok(
        &p,
        &d.path().join("sparse"),
        &[&common[..], &["--bounces", "2", "--indirect", "sparse"]].concat(),
    );
    let direct = bake_ok(
        &p,
        &d.path().join("direct"),
        &[&common[..], &["--bounces", "0"]].concat(),
    );
    let stats = &sparse.manifest["stats"]["sparse"];
    assert!(stats["interpolated"].as_u64().unwrap() > 500, "{stats}");
    for (k, (only_direct, indirect)) in [(1usize, 0usize), (0, 1)].into_iter().enumerate() {
        let name = ["floor-a", "floor-b"][k];
        let node = sparse.node(name).unwrap();
        let pts = sample_points(&s, floors[k], Mat4::IDENTITY, node.scale_offset, 64);
        let (mut n, mut gain) = (0, 0.0f64);
        for (i, _) in pts.iter().enumerate().filter(|(_, p)| p.is_some()) {
            let (a, b) = (sparse.atlases[0].texels[i], direct.atlases[0].texels[i]);
            if a[3] != 1.0 || b[3] != 1.0 {
                continue;
            }
            let (a, b) = (rgb(a).to_array(), rgb(b).to_array());
            assert!(
                (a[only_direct] - b[only_direct]).abs() <= 1e-5 * b[only_direct].max(1e-3),
                "{name} texel {i}: channel {only_direct} {} sparse vs {} direct only",
                a[only_direct],
                b[only_direct]
            );
            gain += (a[indirect] / b[indirect].max(1e-6)) as f64;
            n += 1;
        }
        assert!(n > 200, "{name}: {n} texels compared");
        let gain = gain / n as f64;
        eprintln!("{name}: {n} texels, indirect gain ×{gain:.3}");
        assert!(gain > 1.05, "{name}: indirect light missing (×{gain:.3})");
    }
}

#[test]
fn the_furnace_stays_exact_and_sparse_bakes_are_deterministic() {
    // E/π = Le·Σρᵏ everywhere: interpolating a constant (barycentric weights and
    // the corners' plane fits reproduce it) leaves the estimator's bounds of the
    // dense furnace test: mean within 0.5 %, every texel within 10 %.
    let d = tempfile::tempdir().unwrap();
    let (rho, le, bounces) = (0.5f32, 2.0f32, 3);
    let (s, _) = kiln_fixtures::furnace(rho, le, 32);
    let p = write_scene(&s, d.path(), "furnace.gltf");
    let args = |t: &'static str| {
        [
            "--resolution",
            "32",
            "--samples",
            "64",
            "--bounces",
            "3",
            "--indirect",
            "sparse",
            "--threads",
            t,
        ]
    };
    let bake = bake_ok(&p, &d.path().join("t1"), &args("1"));
    let expected: f32 = (0..=bounces).map(|k| le * rho.powi(k)).sum();
    let ratios: Vec<f32> = bake.atlases[0]
        .texels
        .iter()
        .filter(|t| t[3] == 1.0)
        .map(|t| t[0] / expected)
        .collect();
    assert_eq!(ratios.len(), 384);
    let mean = ratios.iter().sum::<f32>() / ratios.len() as f32;
    assert!((mean - 1.0).abs() < 0.005, "mean {mean}");
    assert!(ratios.iter().all(|r| (r - 1.0).abs() < 0.1), "{ratios:?}");
    // Same bits on 2 threads.
    bake_ok(&p, &d.path().join("t2"), &args("2"));
    let read = |n: &str| std::fs::read(d.path().join(n).join("lightmap-0.exr")).unwrap();
    assert_eq!(read("t1"), read("t2"));
}

#[test]
fn what_sparse_does_not_combine_with_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let (s, _) = kiln_fixtures::furnace(0.5, 1.0, 16);
    let p = write_scene(&s, d.path(), "furnace.gltf");
    for (args, says) in [
        (&["--indirect", "sparse", "--target-error", "0.05"][..], "--indirect"),
        (
            &["--indirect", "sparse", "--indirect-spacing", "1"][..],
            "--indirect-spacing",
        ),
        (
            &["--indirect", "sparse", "--indirect-spacing", "17"][..],
            "--indirect-spacing",
        ),
        (&["--indirect", "sparse", "--shard", "1/2"][..], "--indirect"),
    ] {
        let out = d.path().join("out");
        let o = bake(&p, &out, &[&["--resolution", "16"][..], args].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.join("bake.json").exists(), "{args:?} wrote a bake");
    }
}
