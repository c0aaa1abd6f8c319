//! `kiln-bench scale`: how a light-map bake's time and memory grow with
//! triangles and with texels (docs/SCALE.md), measured with a counting
//! allocator: the heap's current and peak bytes (what Kiln allocates; the
//! process's resident size adds the binary and the allocator's slack).
//!
//! Scenes: a bumpy sphere r·(1 + 0.05·sin 24φ·sin 24θ) of 2·N·(N/2 − 1)
//! triangles with an authored TEXCOORD_1 (its latitude–longitude UVs, so no
//! unwrap), under a white sky: every bounce ray tests the sphere's own
//! crevices. Rows over triangles bake 256² at 16 spp, 3 bounces; rows over
//! texels bake the 102k-triangle sphere at 8 spp, 1 bounce.

use crate::bad_args;
use kiln_bake::{LightmapSettings, NoProgress};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// The system allocator, counting live and peak bytes.
pub struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    let now = LIVE.fetch_add(n, Ordering::Relaxed) + n;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call forwards to `System` unchanged; only counters are added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            LIVE.fetch_sub(l.size(), Ordering::Relaxed);
            grew(new);
        }
        q
    }
}

fn live() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// Restart the peak at the live bytes; returns them.
fn reset_peak() -> usize {
    let now = live();
    PEAK.store(now, Ordering::Relaxed);
    now
}

fn peak() -> usize {
    PEAK.load(Ordering::Relaxed)
}

/// The bumpy sphere of `seg` segments with its TEXCOORD_1, written as GLB into
/// `dir` and loaded.
fn sphere(dir: &std::path::Path, seg: u32) -> kiln_scene::Scene {
    super::sphere_scene_with(dir, &format!("sphere-{seg}"), seg, Some((0.05, 24.0, 24.0)), true).0
}

const MB: f64 = 1024.0 * 1024.0;

/// One bake's measurements.
struct Measured {
    seconds: f64,
    bvh_s: f64,
    trace_s: f64,
    /// Peak heap above what was live before the bake.
    peak: usize,
    texels: u64,
    rays: u64,
}

fn bake(scene: &kiln_scene::Scene, settings: &LightmapSettings) -> Measured {
    let base = reset_peak();
    let t = Instant::now();
    let b = kiln_bake::bake_lightmap(scene, settings, &NoProgress).expect("bake");
    Measured {
        seconds: t.elapsed().as_secs_f64(),
        bvh_s: b.timings.bvh,
        trace_s: b.timings.trace,
        peak: peak() - base,
        texels: b.atlases.iter().map(|a| a.stats.covered_texels).sum(),
        rays: b.stats.rays,
    }
}

pub fn run(args: &[String]) {
    let (mut max_seg, mut max_res) = (1024u32, 2048u32);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut v = || {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| bad_args(format!("{a} needs a number")))
        };
        match a.as_str() {
            "--max-segments" => max_seg = v(),
            "--max-resolution" => max_res = v(),
            other => bad_args(format!("unknown argument {other}")),
        }
    }
    let dir = tempfile::tempdir().expect("temp dir");
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "triangles,scene_mb,geometry_bvh_bytes_per_tri,bake_s,bvh_s,trace_s,peak_mb,texels,rays,trace_mrays_per_s"
    );
    for seg in [100u32, 320, 1024].into_iter().filter(|s| *s <= max_seg) {
        let before = live();
        let scene = sphere(dir.path(), seg);
        let scene_b = live() - before;
        let tris: usize = scene.meshes[0].primitives[0].triangles.len();
        // Geometry and BVH alone, as the bake builds them (then dropped).
        let before = live();
        let geom = kiln_bake::texel::geometry::Geometry::build(&scene);
        let tracer = kiln_bake::trace::Tracer::build(&geom.positions);
        let gb = live() - before;
        drop((tracer, geom));
        let settings = LightmapSettings {
            resolution: 256,
            samples: 16,
            sky: [1.0; 3],
            ..Default::default()
        };
        let m = bake(&scene, &settings);
        println!(
            "{tris},{:.1},{:.0},{:.2},{:.2},{:.2},{:.1},{},{},{:.2}",
            scene_b as f64 / MB,
            gb as f64 / tris as f64,
            m.seconds,
            m.bvh_s,
            m.trace_s,
            m.peak as f64 / MB,
            m.texels,
            m.rays,
            m.rays as f64 / m.trace_s / 1e6
        );
    }
    println!("resolution,texels,bake_s,trace_s,peak_mb,peak_bytes_per_atlas_texel,rays");
    let scene = sphere(dir.path(), 320.min(max_seg));
    for res in [256u32, 512, 1024, 2048, 4096].into_iter().filter(|r| *r <= max_res) {
        let settings = LightmapSettings {
            resolution: res,
            samples: 8,
            bounces: 1,
            sky: [1.0; 3],
            ..Default::default()
        };
        let m = bake(&scene, &settings);
        println!(
            "{res},{},{:.2},{:.2},{:.1},{:.0},{}",
            m.texels,
            m.seconds,
            m.trace_s,
            m.peak as f64 / MB,
            m.peak as f64 / (res as f64 * res as f64),
            m.rays
        );
    }
}
