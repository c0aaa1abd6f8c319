//! Skipping what a scene does not need: each skip is shown to skip work and to
//! leave the result unchanged against not skipping. The scenes are lit by
//! punctual lights with no bounces, so each texel is exact next-event estimation
//! (no randomness) and "unchanged" means bit-identical or equal to the analytic
//! answer to float precision (1e-4 relative).

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Light, Prim, Scene};
use serde_json::{Value, json};
use std::f32::consts::PI;
use std::path::Path;

const IDENTITY: [f32; 4] = [1.0, 1.0, 0.0, 0.0];
const RES: u32 = 64;

const SUN: Light = Light::Directional {
    color: [1.0; 3],
    intensity: 3.0,
};

fn sun_dir() -> Vec3 {
    Vec3::new(0.2, -1.0, 0.1)
}

fn manifest(out: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap()
}

/// Point-sampled texels (`--footprint off`), so that each texel is next-event
/// estimation at one point: exact, and exactly 0 in shadow or outside a cone.
const ARGS: [&str; 8] = [
    "--resolution",
    "64",
    "--samples",
    "4",
    "--bounces",
    "0",
    "--footprint",
    "off",
];

#[test]
fn a_node_without_a_light_map_still_casts_its_shadow() {
    // The block with extras.kiln.lightmap = false (and, separately, a bake with
    // `--only plane`) gets no texels; the plane's texels are bit-identical to a
    // bake where the block has its own light map: it still occludes.
    let dir = tempfile::tempdir().unwrap();
    let (all, plane_mesh, _) = plane_and_block(None, SUN, Vec3::Y * 5.0, sun_dir(), RES);
    let (skip, _, _) = plane_and_block(
        Some(json!({"kiln": {"lightmap": false}})),
        SUN,
        Vec3::Y * 5.0,
        sun_dir(),
        RES,
    );
    let p_all = write_scene(&all, dir.path(), "all.gltf");
    let p_skip = write_scene(&skip, dir.path(), "skip.gltf");
    let (o_all, o_skip, o_only) = (dir.path().join("all"), dir.path().join("skip"), dir.path().join("only"));
    let b_all = bake_ok(&p_all, &o_all, &ARGS);
    let b_skip = bake_ok(&p_skip, &o_skip, &ARGS);
    let b_only = bake_ok(&p_all, &o_only, &[&ARGS[..], &["--only", "plane"]].concat());

    let pts = sample_points(&all, plane_mesh, Mat4::IDENTITY, IDENTITY, RES);
    let (mut lit, mut shadowed) = (0, 0);
    for (i, p) in pts.iter().enumerate() {
        if p.is_some() {
            let (a, b) = (b_all.atlases[0].texels[i], b_skip.atlases[0].texels[i]);
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "plane texel {i}");
            if a[3] == 1.0 {
                if a[0] == 0.0 { shadowed += 1 } else { lit += 1 }
            }
        }
    }
    assert!(
        shadowed > 50 && lit > 1000,
        "the block's shadow is on the plane: {shadowed} shadowed, {lit} lit"
    );
    // The skipped block has no valid texels: only the plane's remain.
    let valid = |b: &kiln_runtime::Bake| b.atlases[0].texels.iter().filter(|t| t[3] == 1.0).count();
    assert_eq!(valid(&b_skip), lit + shadowed);
    assert!(valid(&b_all) > valid(&b_skip) + 100, "the block had texels of its own");
    // Work skipped, and said so.
    let (m_all, m_skip, m_only) = (manifest(&o_all), manifest(&o_skip), manifest(&o_only));
    let rays = |m: &Value| m["stats"]["rays"].as_u64().unwrap();
    assert!(rays(&m_skip) < rays(&m_all));
    assert_eq!(m_skip["instances"].as_array().unwrap().len(), 1);
    assert_eq!(m_skip["skipped"]["receivers"][0]["name"], "block");
    assert_eq!(
        m_skip["skipped"]["receivers"][0]["reason"],
        "extras.kiln.lightmap is false"
    );
    assert_eq!(m_only["skipped"]["receivers"][0]["reason"], "not named by --only");
    // --only gives the same light map as the extras flag.
    assert_eq!(
        std::fs::read(o_only.join("lightmap-0.exr")).unwrap(),
        std::fs::read(o_skip.join("lightmap-0.exr")).unwrap()
    );
    assert_eq!(b_only.atlases.len(), 1);
    // The lightmapped glTF has no light-map reference on the skipped node.
    let g: Value = serde_json::from_slice(&std::fs::read(o_skip.join("skip.gltf")).unwrap()).unwrap();
    assert!(g["nodes"][1]["extras"]["kiln_lightmap"].is_null());
    assert!(!g["nodes"][0]["extras"]["kiln_lightmap"].is_null());
}

#[test]
fn a_black_emitter_gets_no_texels_and_changes_nothing_else() {
    // A black emissive block (a lamp modelled as pure emission, base colour 0)
    // reflects no light: the runtime shows its emission alone. It gets no texels
    // and is reported, and the plane's light map is bit-identical to a bake where
    // the block is skipped by extras.kiln.lightmap = false; the block still casts
    // its shadow and emits (3 bounces, so its light reaches the plane).
    let dir = tempfile::tempdir().unwrap();
    let scene = |extras: Option<Value>| {
        let (mut s, _, _) = plane_and_block(extras, SUN, Vec3::Y * 5.0, sun_dir(), RES);
        let black = s.material("black lamp", [0.0; 3], [2.0; 3]);
        let block = s.meshes.iter().position(|(n, _)| n == "block").unwrap();
        s.meshes[block].1[0].material = black;
        s
    };
    let (auto, flagged) = (scene(None), scene(Some(json!({"kiln": {"lightmap": false}}))));
    let (p_auto, p_flag) = (
        write_scene(&auto, dir.path(), "auto.gltf"),
        write_scene(&flagged, dir.path(), "flag.gltf"),
    );
    let args = ["--resolution", "64", "--samples", "16", "--bounces", "3"];
    let (o_auto, o_flag) = (dir.path().join("auto"), dir.path().join("flag"));
    let b_auto = bake_ok(&p_auto, &o_auto, &args);
    bake_ok(&p_flag, &o_flag, &args);
    assert_eq!(
        std::fs::read(o_auto.join("lightmap-0.exr")).unwrap(),
        std::fs::read(o_flag.join("lightmap-0.exr")).unwrap(),
        "the plane's light map"
    );
    let m = manifest(&o_auto);
    assert_eq!(m["skipped"]["receivers"][0]["name"], "block");
    assert_eq!(
        m["skipped"]["receivers"][0]["reason"],
        "emissive with a black base colour: reflects no light"
    );
    assert_eq!(m["instances"].as_array().unwrap().len(), 1);
    assert_eq!(b_auto.atlases.len(), 1);
}

#[test]
fn an_emitter_whose_reflection_is_negligible_gets_no_texels_and_changes_nothing_else() {
    // A bright emissive block (base colour 0.8, emission 200) on a black plane
    // under the sun, with a black sky: the light it reflects is the sun's on
    // its top and sides, at most 0.8 × 3/π ≈ 0.76 (the black plane sends none
    // back), under 1 % of its emission, so the emitter pilot gives it no texels
    // and says so. The plane's light map (E/π, 3 bounces) is bit-identical to
    // a bake where extras.kiln.lightmap = false skips the block: hits on it
    // trace on as full paths either way. The same block emitting 2 reflects
    // ~38 % of that and keeps its texels; on a white plane the block at 200
    // does too, as its own light comes back off the floor (18 % measured).
    let dir = tempfile::tempdir().unwrap();
    let scene = |emission: f32, floor: f32, extras: Option<Value>| {
        let (mut s, plane_mesh, _) = plane_and_block(extras, SUN, Vec3::Y * 5.0, sun_dir(), RES);
        let lamp = s.material("lamp", [0.8; 3], [emission; 3]);
        let black = s.material("floor", [floor; 3], [0.0; 3]);
        let block = s.meshes.iter().position(|(n, _)| n == "block").unwrap();
        s.meshes[block].1[0].material = lamp;
        s.meshes[plane_mesh].1[0].material = black;
        s
    };
    let scenes = [
        ("bright", scene(200.0, 0.0, None)),
        ("flag", scene(200.0, 0.0, Some(json!({"kiln": {"lightmap": false}})))),
        ("dim", scene(2.0, 0.0, None)),
        ("white", scene(200.0, 0.8, None)),
    ];
    let args = ["--resolution", "64", "--samples", "16", "--bounces", "3"];
    let outs: Vec<_> = scenes
        .iter()
        .map(|(name, s)| {
            let out = dir.path().join(name);
            bake_ok(&write_scene(s, dir.path(), &format!("{name}.gltf")), &out, &args);
            out
        })
        .collect();
    assert!(
        std::fs::read(outs[0].join("lightmap-0.exr")).unwrap()
            == std::fs::read(outs[1].join("lightmap-0.exr")).unwrap(),
        "the plane's light map differs from the bake without the block's"
    );
    let m = manifest(&outs[0]);
    assert_eq!(m["skipped"]["receivers"][0]["name"], "block");
    let reason = m["skipped"]["receivers"][0]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("emissive, reflecting at most 0.") && reason.contains("% of its own emission"),
        "{reason}"
    );
    assert_eq!(m["instances"].as_array().unwrap().len(), 1);
    assert!(m["timings_s"]["pilot"].as_f64().unwrap() > 0.0);
    // The dim emitter and the one over a white floor keep their light maps.
    for out in &outs[2..] {
        let m = manifest(out);
        assert_eq!(
            m["skipped"]["receivers"].as_array().unwrap().len(),
            0,
            "{}",
            m["skipped"]
        );
        assert_eq!(m["instances"].as_array().unwrap().len(), 2);
    }
}

#[test]
fn a_node_that_casts_no_shadows_lets_all_light_through() {
    // With cast_shadows = false every plane texel is the unoccluded answer
    // E/π = I cos θ / π (exact NEE), while the block's own lit top still receives.
    let dir = tempfile::tempdir().unwrap();
    let (s, plane_mesh, _) = plane_and_block(
        Some(json!({"kiln": {"cast_shadows": false}})),
        SUN,
        Vec3::Y * 5.0,
        sun_dir(),
        RES,
    );
    let path = write_scene(&s, dir.path(), "s.gltf");
    let out = dir.path().join("out");
    let b = bake_ok(&path, &out, &ARGS);
    let cos = -sun_dir().normalize().y;
    let expected = 3.0 * cos / PI;
    let pts = sample_points(&s, plane_mesh, Mat4::IDENTITY, IDENTITY, RES);
    let mut n = 0;
    for (i, p) in pts.iter().enumerate() {
        let t = b.atlases[0].texels[i];
        if p.is_some() && t[3] == 1.0 {
            assert!(
                (t[0] / expected - 1.0).abs() < 1e-4,
                "texel {i}: {} vs {expected}",
                t[0]
            );
            n += 1;
        }
    }
    assert!(n > 1500, "{n} plane texels");
    let m = manifest(&out);
    assert_eq!(m["skipped"]["non_casters"][0]["name"], "block");
    // The block's top face (facing the sun) is lit by it at the same cosine.
    let top = b.atlases[0]
        .texels
        .iter()
        .filter(|t| t[3] == 1.0 && (t[0] / expected - 1.0).abs() < 1e-4)
        .count();
    assert!(top > n + 20, "the block's top receives the sun too ({top} vs {n})");
}

fn point_light_plane(range: Option<f32>, extra: Option<(Light, Vec3)>) -> (Scene, usize) {
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    s.light(
        "bulb",
        Light::Point {
            color: [1.0; 3],
            intensity: 2.0,
            range,
        },
        Vec3::new(0.3, 0.5, -0.2),
        Vec3::NEG_Y,
    );
    if let Some((l, p)) = extra {
        s.light("extra", l, p, Vec3::NEG_Y);
    }
    s.pack(RES, 2);
    (s, mesh)
}

#[test]
fn lights_out_of_range_are_culled_without_a_shadow_ray() {
    // Beyond KHR_lights_punctual `range` the light's window is exactly 0, so
    // culling there changes nothing: texels out of range are exactly 0, texels in
    // range match I cos θ · window / (π r²), and the rays saved are exactly the
    // culls reported.
    let dir = tempfile::tempdir().unwrap();
    let range = 1.0f32;
    let (s, mesh) = point_light_plane(Some(range), None);
    let (s_inf, _) = point_light_plane(None, None);
    let (p, p_inf) = (
        write_scene(&s, dir.path(), "r.gltf"),
        write_scene(&s_inf, dir.path(), "inf.gltf"),
    );
    let (o, o_inf) = (dir.path().join("r"), dir.path().join("inf"));
    let b = bake_ok(&p, &o, &ARGS);
    bake_ok(&p_inf, &o_inf, &ARGS);
    let lp = Vec3::new(0.3, 0.5, -0.2);
    let pts = sample_points(&s, mesh, Mat4::IDENTITY, IDENTITY, RES);
    let (mut out_of_range, mut inside) = (0u64, 0);
    for (i, pt) in pts.iter().enumerate() {
        let Some((q, _)) = pt else { continue };
        let d = lp - *q;
        let r = d.length();
        let t = b.atlases[0].texels[i];
        if r >= range * 1.001 {
            assert_eq!(t[0], 0.0, "texel {i} at {r} is out of range");
            out_of_range += 1;
        } else if r < range * 0.999 {
            let window = (1.0 - (r / range).powi(4)).clamp(0.0, 1.0);
            let e = 2.0 * (d.y / r) * window / (PI * r * r);
            assert!((t[0] / e - 1.0).abs() < 1e-3, "texel {i}: {} vs {e}", t[0]);
            inside += 1;
        }
    }
    assert!(out_of_range > 2000 && inside > 500, "{out_of_range} out, {inside} in");
    let (m, m_inf) = (manifest(&o), manifest(&o_inf));
    let culled = m["skipped"]["light_samples_culled"]["range"].as_u64().unwrap();
    assert!(
        culled >= 4 * out_of_range,
        "{culled} culls for {out_of_range} texels × 4 samples"
    );
    assert_eq!(
        m_inf["stats"]["rays"].as_u64().unwrap() - m["stats"]["rays"].as_u64().unwrap(),
        culled,
        "every cull is one shadow ray not traced"
    );
    assert_eq!(m_inf["skipped"]["light_samples_culled"]["range"], 0);
}

#[test]
fn spot_cones_and_lights_behind_the_surface_are_culled() {
    // A spot light's outer cone: texels outside are exactly 0, and each of them
    // culls the light once per sample (4). A light under the plane is behind every
    // texel. A light whose range reaches no surface is dropped before the bake,
    // leaving the light map bit-identical.
    let dir = tempfile::tempdir().unwrap();
    let spot = Light::Spot {
        color: [1.0; 3],
        intensity: 5.0,
        inner: 0.2,
        outer: 0.3,
    };
    let (s, _) = point_light_plane(Some(1e-3), Some((spot, Vec3::new(0.0, 1.0, 0.0))));
    let p = write_scene(&s, dir.path(), "spot.gltf");
    let o = dir.path().join("spot");
    let b = bake_ok(&p, &o, &ARGS);
    let m = manifest(&o);
    let zero = b.atlases[0]
        .texels
        .iter()
        .filter(|t| t[3] == 1.0 && t[0] == 0.0)
        .count() as u64;
    let lit = b.atlases[0].texels.iter().filter(|t| t[3] == 1.0 && t[0] > 0.0).count() as u64;
    assert!(zero > 1000 && lit > 50, "{zero} outside the cone, {lit} inside");
    assert_eq!(m["skipped"]["light_samples_culled"]["cone"].as_u64().unwrap(), 4 * zero);
    // The 1 mm bulb reaches no surface: dropped, named, and the result is unchanged.
    assert_eq!(m["skipped"]["lights"][0]["name"], "bulb");
    assert_eq!(m["skipped"]["lights"][0]["reason"], "its range reaches no surface");
    let mut s2 = s.clone();
    s2.lights.remove(0);
    s2.nodes.retain(|n| n.name != "bulb");
    for n in s2.nodes.iter_mut() {
        if let Some(l) = n.light.as_mut() {
            *l -= 1;
        }
    }
    let p2 = write_scene(&s2, dir.path(), "spot-only.gltf");
    let o2 = dir.path().join("spot-only");
    bake_ok(&p2, &o2, &ARGS);
    assert_eq!(
        std::fs::read(o.join("lightmap-0.exr")).unwrap(),
        std::fs::read(o2.join("lightmap-0.exr")).unwrap()
    );

    // A light below the plane: culled as behind at every texel and sample.
    let below = Light::Point {
        color: [1.0; 3],
        intensity: 1.0,
        range: None,
    };
    let (s3, _) = point_light_plane(Some(1e-3), Some((below, Vec3::new(0.0, -1.0, 0.0))));
    let p3 = write_scene(&s3, dir.path(), "below.gltf");
    let o3 = dir.path().join("below");
    let b3 = bake_ok(&p3, &o3, &ARGS);
    let covered = manifest(&o3)["stats"]["texels"].as_u64().unwrap();
    assert_eq!(
        manifest(&o3)["skipped"]["light_samples_culled"]["behind"]
            .as_u64()
            .unwrap(),
        4 * covered
    );
    assert!(b3.atlases[0].texels.iter().all(|t| t[0] == 0.0));
}

#[test]
fn bad_extras_and_unknown_only_names_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _, _) = plane_and_block(
        Some(json!({"kiln": {"lightmap": "no"}})),
        SUN,
        Vec3::Y * 5.0,
        sun_dir(),
        RES,
    );
    let p = write_scene(&s, dir.path(), "bad.gltf");
    let o = bake(&p, &dir.path().join("out"), &ARGS);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.gltf") && err.contains("node 1 'block'") && err.contains("'lightmap' must be true or false"),
        "{err}"
    );
    let (s, _, _) = plane_and_block(None, SUN, Vec3::Y * 5.0, sun_dir(), RES);
    let p = write_scene(&s, dir.path(), "ok.gltf");
    let o = bake(
        &p,
        &dir.path().join("out"),
        &[&ARGS[..], &["--only", "nosuch"]].concat(),
    );
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--only nosuch") && err.contains("plane, block"), "{err}");
    assert!(!dir.path().join("out").exists(), "nothing written");
}

#[test]
fn every_mesh_node_is_light_mapped_or_listed_as_skipped() {
    // Issue 16's diorama nodes: a mesh whose authored TEXCOORD_1 collapsed onto a
    // line (every v equal) covered no texel and its node silently got no light
    // map. It now gets generated UVs, with a warning; and a node whose triangles
    // are all degenerate is listed in `skipped` with its reason. Checked as the
    // invariant: every node with a mesh is in `instances` or in `skipped`.
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let floor = plane(&mut s, 1.0, m);
    s.node("floor", floor, Vec3::ZERO);
    let mut flat = Prim {
        material: m,
        ..Default::default()
    };
    flat.cuboid(Vec3::ZERO, Vec3::splat(0.1), false);
    let flat_mesh = s.mesh("flat_uv1", vec![flat]);
    s.node("flat_uv1", flat_mesh, Vec3::new(0.3, 0.2, 0.0));
    // Three collinear corners: a triangle with no area.
    let dead = Prim {
        positions: vec![Vec3::ZERO, Vec3::X * 0.1, Vec3::X * 0.2],
        normals: vec![Vec3::Y; 3],
        uv0: vec![glam::Vec2::ZERO; 3],
        chart_uv: vec![
            glam::Vec2::new(0.0, 0.0),
            glam::Vec2::new(0.1, 0.0),
            glam::Vec2::new(0.0, 0.1),
        ],
        chart: vec![0; 3],
        indices: vec![0, 1, 2],
        material: m,
        ..Default::default()
    };
    let dead_mesh = s.mesh("degenerate", vec![dead]);
    s.node("degenerate", dead_mesh, Vec3::new(-0.3, 0.2, 0.0));
    s.pack(RES, 2);
    for (name, prims) in &mut s.meshes {
        if name == "flat_uv1" {
            for p in prims.iter_mut() {
                let uv = p.uv1.as_mut().unwrap();
                uv.iter_mut().for_each(|t| t.y = 0.25);
            }
        }
    }
    let path = write_scene(&s, d.path(), "scene.gltf");
    let out = d.path().join("out");
    let b = bake_ok(&path, &out, &["--resolution", "64", "--samples", "4", "--sky", "1,1,1"]);
    let warned = b.manifest["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains("TEXCOORD_1 has no area"));
    assert!(warned, "{:#}", b.manifest["warnings"]);
    let gltf: Value = serde_json::from_slice(&std::fs::read(out.join("scene.gltf")).unwrap()).unwrap();
    let listed = |node: usize| {
        b.manifest["instances"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["node"] == node)
            || b.manifest["skipped"]["receivers"]
                .as_array()
                .unwrap()
                .iter()
                .any(|r| r["node"] == node)
    };
    for (i, n) in gltf["nodes"].as_array().unwrap().iter().enumerate() {
        if n.get("mesh").is_some() {
            assert!(
                listed(i),
                "node {i} ({}) is neither light-mapped nor skipped",
                n["name"]
            );
        }
    }
    let lit = |name: &str| {
        gltf["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n["name"] == name && n["extras"].get("kiln_lightmap").is_some())
    };
    assert!(lit("floor") && lit("flat_uv1"));
    let reason = b.manifest["skipped"]["receivers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == "degenerate")
        .map(|r| r["reason"].as_str().unwrap().to_string());
    assert_eq!(reason.as_deref(), Some("no bakeable triangles (every one degenerate)"));
}

#[test]
fn a_scene_without_light_traces_only_the_first_hits_texel_validity_needs() {
    // The demo room with its sun at zero intensity and its lamp's emission
    // taken away (and the default black sky): nothing can light any texel, so every path stops at
    // its first hit, which the back-face test of texel validity still needs.
    // The light maps are exactly 0, and every texel's validity (alpha) is
    // bit-identical to the lit room's (the boxes standing on the floor hide
    // texels from the sample points).
    let dir = tempfile::tempdir().unwrap();
    let lit = kiln_fixtures::demo_room();
    let mut dark = lit.clone();
    for l in &mut dark.lights {
        if let Light::Directional { intensity, .. } = l {
            *intensity = 0.0;
        }
    }
    for m in &mut dark.materials {
        m.emissive = [0.0; 3];
    }
    let args = ["--resolution", "64", "--samples", "16", "--bounces", "3"];
    let (o_lit, o_dark) = (dir.path().join("lit"), dir.path().join("dark"));
    let b_lit = bake_ok(&write_scene(&lit, dir.path(), "lit.gltf"), &o_lit, &args);
    let b_dark = bake_ok(&write_scene(&dark, dir.path(), "dark.gltf"), &o_dark, &args);
    assert_eq!(b_lit.atlases.len(), b_dark.atlases.len());
    let (mut valid, mut invalid) = (0, 0);
    for (a, b) in b_lit.atlases.iter().zip(&b_dark.atlases) {
        assert_eq!(a.texels.len(), b.texels.len());
        for (i, (l, d)) in a.texels.iter().zip(&b.texels).enumerate() {
            assert_eq!(d[..3], [0.0; 3], "dark texel {i}");
            assert_eq!(l[3].to_bits(), d[3].to_bits(), "texel {i}'s validity");
            if l[3] == 1.0 {
                valid += 1
            } else if l[3] == 0.0 {
                invalid += 1
            }
        }
    }
    assert!(valid > 1000 && invalid > 100, "{valid} valid, {invalid} not");
    // Bounces add nothing: the same rays, and the same bytes, as with none (a
    // pass of first hits alone, no radiance cache).
    let o_zero = dir.path().join("zero");
    bake_ok(
        &dir.path().join("dark.gltf"),
        &o_zero,
        &[&args[..4], &["--bounces", "0"]].concat(),
    );
    let (m_lit, m_dark, m_zero) = (manifest(&o_lit), manifest(&o_dark), manifest(&o_zero));
    let rays = |m: &Value| m["stats"]["rays"].as_u64().unwrap();
    assert_eq!(rays(&m_dark), rays(&m_zero));
    assert_eq!(m_dark["stats"]["cache_samples"], 0);
    for a in 0..b_dark.atlases.len() {
        let exr = |o: &Path| std::fs::read(o.join(format!("lightmap-{a}.exr"))).unwrap();
        assert_eq!(exr(&o_dark), exr(&o_zero), "atlas {a}");
    }
    assert!(rays(&m_dark) < rays(&m_lit));
    assert!(m_dark["warnings"].as_array().unwrap().iter().any(|w| {
        w.as_str()
            .unwrap()
            .contains("the scene's one light is not baked ('sun': zero intensity)")
    }));
}
