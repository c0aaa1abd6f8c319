//! `kiln-bench reflections [SCENE] [--sizes 64,128,256,512,1024] [--repeat N]
//! [--frames N --rounds N]`
//!
//! Reflection probes: per face size, the time to capture level 0 (rays over
//! every texel, the finished light maps read at the hits) and to prefilter the
//! GGX MIP chain, for one probe at the centre of SCENE's bounds (default: the
//! bundled demo; its light maps baked small, 128² at 16 samples, as they only
//! feed the capture), medians of `--repeat` bakes; then the runtime's cost:
//! the scene pass with the probe and the bundled metal balls (reflecting it)
//! against the same frame without reflection probes, medians of `--rounds`
//! interleaved rounds of `--frames` frames.

use crate::median;
use crate::{OrUsage, bad_args};
use kiln_bake::lightmap::reflection::{ReflectionProbeSpec, ReflectionSettings};
use kiln_bake::{LightmapSettings, NoProgress, bake_lightmap};

pub fn run(args: &[String]) {
    let mut scene_path = "fixtures/demo/demo.gltf".to_string();
    let mut sizes = vec![64u32, 128, 256, 512, 1024];
    let (mut repeat, mut frames, mut rounds) = (3usize, 20u32, 3usize);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--sizes" => sizes = val().split(',').map(|v| v.parse().or_usage("--sizes N,N")).collect(),
            "--repeat" => repeat = val().parse().or_usage("--repeat N"),
            "--frames" => frames = val().parse().or_usage("--frames N"),
            "--rounds" => rounds = val().parse().or_usage("--rounds N"),
            s => scene_path = s.to_string(),
        }
    }
    let scene = kiln_scene::load(scene_path.as_ref()).unwrap_or_else(|e| bad_args(e));
    let (lo, hi) = scene.world_bounds().expect("a scene with geometry");
    let centre = ((lo + hi) * 0.5).as_vec3().to_array();
    println!(
        "{scene_path}: one probe at {centre:?}, {} threads, medians of {repeat}",
        rayon::current_num_threads()
    );
    println!("| face | levels | rays | capture | per Mray | prefilter | per face texel |");
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    let bake_at = |size: u32| bake_lightmap(&scene, &settings(centre, size), &NoProgress).expect("the bake runs");
    for &size in &sizes {
        let (mut capture, mut prefilter) = (Vec::new(), Vec::new());
        let mut last = None;
        for _ in 0..repeat.max(1) {
            let b = bake_at(size);
            let r = b.reflections.expect("a reflection probe");
            capture.push(r.capture_s);
            prefilter.push(r.prefilter_s);
            last = Some(r);
        }
        let r = last.expect("at least one bake");
        let (c, p) = (median(capture), median(prefilter));
        let texels = 6.0 * (size as f64).powi(2);
        println!(
            "| {size}² | {} | {} | {:.3} s | {:.3} s | {:.3} s | {:.2} µs |",
            r.file.probes[0].levels,
            r.rays,
            c,
            c / (r.rays as f64 / 1e6),
            p,
            p / texels * 1e6
        );
    }
    frame_cost(&scene, &scene_path, centre, (frames, rounds));
}

/// Small light maps (they only feed the capture) and one probe at `centre`.
fn settings(centre: [f32; 3], size: u32) -> LightmapSettings {
    LightmapSettings {
        resolution: 128,
        samples: 16,
        reflections: Some(ReflectionSettings {
            probes: vec![ReflectionProbeSpec {
                position: centre,
                size: Some(size),
                parallax_box: None,
            }],
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The scene pass with the probe and the balls, against it without the probe.
fn frame_cost(scene: &kiln_scene::Scene, scene_path: &str, centre: [f32; 3], (frames, rounds): (u32, usize)) {
    use kiln_runtime::scene::SceneData;
    let dir = tempfile::tempdir().expect("a temporary directory");
    let out = dir.path().join("bake");
    let bake = bake_lightmap(scene, &settings(centre, 128), &NoProgress).expect("the bake runs");
    kiln_bake::lightmap::output::write(scene, &bake, &out).expect("the bake writes");
    let stem = std::path::Path::new(scene_path).file_stem().expect("a file name");
    let gltf = out.join(stem).with_extension("gltf");
    let mut with = SceneData::load_baked(&gltf).expect("the baked glTF loads");
    let balls = kiln_scene::load("fixtures/demo/balls.glb".as_ref()).expect("fixtures/demo/balls.glb");
    let balls = SceneData::from_scene(&balls, &[], Vec::new());
    let c = glam::Vec3::from_array(centre);
    with.add_dynamic(balls, glam::Mat4::from_translation(c));
    let mut without = with.clone();
    without.reflections = None;
    let gpu = kiln_runtime::offscreen::Headless::new().expect("a wgpu adapter");
    let (w, h) = (960u32, 720u32);
    let aspect = w as f32 / h as f32;
    let frame = kiln_runtime::gpu::FrameParams {
        camera: kiln_runtime::camera::Camera::framing(&with, aspect, None, None, None),
        aspect,
        light: None,
        punctual: Vec::new(),
        exposure: 1.0,
        directional: true,
    };
    let [a, b] = crate::scene_passes(&gpu, [&without, &with], &frame, (w, h), (frames, rounds));
    println!(
        "scene pass ({}, {w}×{h}, {frames} frames × {rounds} rounds): without reflection probes {:.2} ms, with {:.2} ms: {:.3}×",
        gpu.adapter,
        a * 1e3,
        b * 1e3,
        b / a
    );
}
