//! `kiln-replay [SCENE] [--resolution N] [--samples N] [--repeat N] [--sky R,G,B]
//! [--estimator path|cache] [--denoise on|off]`: a light-map bake's throughput
//! against the tracer's on exactly the same rays (issue 11's "bake throughput
//! ≥ 80 % of the raw tracer's on the same rays"). See [`replay`].

use kiln_bake::{LightmapSettings, NoProgress, bake_lightmap};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Run `f` `repeat` times (at least once): its last result and the median time in seconds.
fn timed<T>(repeat: usize, mut f: impl FnMut() -> T) -> (T, f64) {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        last = Some(f());
        times.push(t.elapsed().as_secs_f64());
    }
    (last.expect("at least one run"), median(times))
}

const USAGE: &str = "usage: kiln-replay [SCENE] [--resolution N] [--samples N] [--repeat N] [--sky R,G,B] [--estimator path|cache] [--denoise on|off]";

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        eprintln!("{USAGE}");
        return;
    }
    replay(&args);
}

/// A bad command line: the message and the usage on stderr, exit status 2.
fn bad_args(msg: impl std::fmt::Display) -> ! {
    eprintln!("kiln-replay: {msg}\n{USAGE}");
    std::process::exit(2);
}

/// A flag's parsed value, or [`bad_args`].
fn parsed<T: std::str::FromStr>(v: String, what: &str) -> T {
    v.parse()
        .unwrap_or_else(|_| bad_args(format!("expected {what}, got {v}")))
}

/// `kiln-replay [SCENE] [--resolution N] [--samples N] [--repeat N] [--sky R,G,B]
/// [--estimator path|cache] [--denoise on|off]`: the bake's throughput against
/// the tracer's on the same rays. Bakes SCENE once recording every query the
/// tracer answers ([`kiln_bake::trace::log`]), then `--repeat` times unrecorded
/// (median trace time), then replays the recorded queries through a tracer
/// built over the same triangles, on the same threads, each checked against
/// the answer the bake got (so the two traced the same rays through the same
/// tree). Prints rays per second per thread of both and their ratio.
fn replay(args: &[String]) {
    use rayon::prelude::*;
    let mut scene_path = "fixtures/demo/demo.gltf".to_string();
    let mut settings = LightmapSettings {
        resolution: 128,
        samples: 16,
        ..Default::default()
    };
    let mut repeat = 3usize;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--resolution" => settings.resolution = parsed(val(), "--resolution N"),
            "--samples" => settings.samples = parsed(val(), "--samples N"),
            "--repeat" => repeat = parsed(val(), "--repeat N"),
            "--sky" => {
                let v = val();
                let c: Vec<f32> = v.split(',').map(|c| parsed(c.to_string(), "--sky R,G,B")).collect();
                let [r, g, b] = c[..] else {
                    bad_args(format!("expected --sky R,G,B, got {v}"))
                };
                settings.sky = [r, g, b];
            }
            "--estimator" => {
                settings.estimator = match val().as_str() {
                    "path" => kiln_bake::Estimator::Path,
                    "cache" => kiln_bake::Estimator::Cache,
                    e => bad_args(format!("expected --estimator path|cache, got {e}")),
                }
            }
            "--denoise" => {
                settings.denoise = match val().as_str() {
                    "on" => true,
                    "off" => false,
                    e => bad_args(format!("expected --denoise on|off, got {e}")),
                }
            }
            s if s.starts_with('-') => bad_args(format!("unknown argument {s}")),
            s => scene_path = s.to_string(),
        }
    }
    let scene = kiln_scene::load(scene_path.as_ref()).unwrap_or_else(|e| {
        eprintln!("kiln-replay: {e}");
        std::process::exit(1);
    });
    let threads = rayon::current_num_threads() as f64;
    // 1. The bake's own rays, recorded.
    kiln_bake::trace::log::start();
    let recorded = bake_lightmap(&scene, &settings, &NoProgress).expect("bake");
    let rays = kiln_bake::trace::log::take();
    // 2. The bake unrecorded: trace stage time and its rays.
    let mut trace_s = Vec::new();
    for _ in 0..repeat.max(1) {
        let b = bake_lightmap(&scene, &settings, &NoProgress).expect("bake");
        assert_eq!(b.stats.rays, recorded.stats.rays, "the bake is deterministic");
        trace_s.push(b.timings.trace);
    }
    let trace_s = median(trace_s);
    // 3. The same queries through the tracer alone (the bake's BVH: the
    // triangles of the instances that cast shadows, in the bake frame).
    let geom = kiln_bake::texel::geometry::Geometry::build(&scene);
    let tracer = kiln_bake::lightmap::alpha::scene_tracer(&scene, &geom);
    let answer = |r: &kiln_bake::trace::log::LoggedRay| {
        if r.occlusion {
            tracer.occluded(r.origin, r.dir, r.tmax) as u32
        } else {
            tracer.closest_hit(r.origin, r.dir, r.tmax).map_or(u32::MAX, |h| h.tri)
        }
    };
    let mismatched = rays.par_iter().filter(|r| answer(r) != r.answer).count();
    let (_, replay_s) = timed(repeat, || {
        rays.par_chunks(4096)
            .map(|c| c.iter().map(|r| answer(r) as u64).sum::<u64>())
            .sum::<u64>()
    });
    let occlusion = rays.iter().filter(|r| r.occlusion).count();
    let bake_rate = rays.len() as f64 / trace_s / 1e6 / threads;
    let raw_rate = rays.len() as f64 / replay_s / 1e6 / threads;
    println!(
        "{scene_path}: {}², {} paths, {threads} threads: {} queries ({occlusion} occlusion; the bake counts {} rays), {mismatched} answered differently on replay",
        settings.resolution,
        settings.samples,
        rays.len(),
        recorded.stats.rays
    );
    println!(
        "bake trace stage {trace_s:.3} s ({bake_rate:.2}/thread Mqueries/s), the same queries replayed {replay_s:.3} s ({raw_rate:.2}/thread): the bake runs at {:.0} % of the tracer's throughput (medians of {repeat})",
        100.0 * bake_rate / raw_rate
    );
}
