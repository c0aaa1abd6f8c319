//! `kiln-bench lightmap [SCENE] [--resolution N] [--reference-samples N] [--ladder a,b,c]`
//!
//! Bakes SCENE (default: the bundled demo) at a ladder of sample counts and prints,
//! per step, bake time, rays/s and relative RMSE against a high-sample reference
//! bake, then raw BVH throughput for the same scene (the bake's own ray mix:
//! diffuse rays from texel sample points, closest hit and occlusion) so the cost
//! outside traversal is visible. Timings are medians of `--repeat` runs (default 3).
//! `kiln-bench raw [SCENE]` runs that raw BVH measurement alone, per thread too.
//! Output: a Markdown table on stdout and, with `--csv FILE`, the same as CSV.

mod curve;
mod reflections;
mod scale;

/// Counts heap bytes for `kiln-bench scale` (two relaxed atomic operations per
/// allocation; nothing in a bake allocates per ray, so the other benchmarks'
/// times do not see it).
#[global_allocator]
static ALLOC: scale::Counting = scale::Counting;

use glam::Vec3;
use kiln_bake::{LightmapSettings, NoProgress, bake_lightmap};
use std::time::Instant;

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Run `f` `repeat` times (at least once): its last result and the median time in seconds.
pub(crate) fn timed<T>(repeat: usize, mut f: impl FnMut() -> T) -> (T, f64) {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        last = Some(f());
        times.push(t.elapsed().as_secs_f64());
    }
    (last.expect("at least one run"), median(times))
}

/// `kiln-bench normal-height [--size N] [--repeat N]`: height → normal per kernel on
/// an N² (default 4096²) 16-bit field; time and Mpx/s, median of `--repeat`.
fn normal_height(args: &[String]) {
    use kiln_bake::normal::height::*;
    let mut n = 4096usize;
    let mut repeat = 3;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--size" => n = it.next().and_then(|v| v.parse().ok()).or_usage("--size N"),
            "--repeat" => repeat = it.next().and_then(|v| v.parse().ok()).or_usage("--repeat N"),
            other => bad_args(format!("unknown argument {other}")),
        }
    }
    let w = 2.0 * std::f64::consts::PI / 16.0;
    let values: Vec<f32> = (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f64, (i / n) as f64);
            (((0.5 + 0.5 * (w * x).sin() * (w * y).sin()) * 65535.0).round() / 65535.0) as f32
        })
        .collect();
    let map = HeightMap {
        width: n,
        height: n,
        values,
    };
    println!(
        "height → normal, {n}×{n} 16-bit, {} threads, median of {repeat}\n",
        rayon::current_num_threads()
    );
    println!("| kernel | time (s) | Mpx/s |");
    println!("|---|---:|---:|");
    for (name, kernel) in [
        ("accurate", Kernel::Accurate),
        ("central", Kernel::Central),
        ("sobel", Kernel::Sobel),
        ("scharr", Kernel::Scharr),
    ] {
        let s = HeightSettings {
            height_scale: 0.01,
            kernel,
            ..Default::default()
        };
        let (_, t) = timed(repeat, || std::hint::black_box(height_to_normals(&map, &s)));
        println!("| {name} | {t:.3} | {:.1} |", (n * n) as f64 / t / 1e6);
    }
    let normals = height_to_normals(
        &map,
        &HeightSettings {
            height_scale: 0.01,
            ..Default::default()
        },
    );
    for bits in [8u32, 16] {
        let t = Instant::now();
        let bytes = kiln_bake::normal::encode::png_bytes(n, n, &normals, bits, kiln_bake::normal::encode::Format::Xyz)
            .expect("encode");
        println!(
            "PNG encode {bits}-bit: {:.3} s ({} MB)",
            t.elapsed().as_secs_f64(),
            bytes.len() / 1_000_000
        );
    }
}

/// A sphere of `seg` × `seg/2` quads, optionally with radial bumps
/// r·(1 + a·sin(kφ·φ)·sin(kθ·θ)), written to `dir` as GLB and loaded back.
/// Returns the scene and its import time.
fn sphere_scene(
    dir: &std::path::Path,
    name: &str,
    seg: u32,
    bumps: Option<(f32, f32, f32)>,
) -> (kiln_scene::Scene, f64) {
    sphere_scene_with(dir, name, seg, bumps, false)
}

/// [`sphere_scene`], with `uv1` an authored TEXCOORD_1: its latitude–longitude
/// UVs inset by 2 % (a light-map layout that needs no unwrap).
fn sphere_scene_with(
    dir: &std::path::Path,
    name: &str,
    seg: u32,
    bumps: Option<(f32, f32, f32)>,
    uv1: bool,
) -> (kiln_scene::Scene, f64) {
    let mut s = kiln_fixtures::Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mut p = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    p.sphere(Vec3::ZERO, 1.0, seg, seg / 2);
    if let Some((a, kp, kt)) = bumps {
        for (q, n) in p.positions.iter_mut().zip(p.normals.iter_mut()) {
            let (th, ph) = (q.y.clamp(-1.0, 1.0).acos(), q.z.atan2(q.x));
            *q *= 1.0 + a * (kp * ph).sin() * (kt * th).sin();
            *n = q.normalize();
        }
    }
    if uv1 {
        p.uv1 = Some(p.uv0.iter().map(|uv| glam::Vec2::splat(0.02) + *uv * 0.96).collect());
    }
    let mesh = s.mesh(name, vec![p]);
    s.node(name, mesh, Vec3::ZERO);
    let path = dir.join(format!("{name}.glb"));
    s.write(&path, kiln_fixtures::Container::Glb).expect("write");
    let t = Instant::now();
    let scene = kiln_scene::load(&path).expect("load");
    (scene, t.elapsed().as_secs_f64())
}

/// A fractal heightfield of `n`×`n` quads (2·n² triangles) over [−1, 1]², heights
/// a sum of five octaves of sines (amplitude 0.15 at the largest), as the
/// terrain of issue 11's Embree figures.
fn terrain_scene(dir: &std::path::Path, n: u32) -> kiln_scene::Scene {
    let mut s = kiln_fixtures::Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mut p = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    let height = |x: f32, z: f32| {
        let (mut h, mut a, mut f) = (0.0f32, 0.15f32, 2.0f32);
        for o in 0..5 {
            let ph = o as f32 * 1.7;
            h += a * (f * x + ph).sin() * (f * 1.3 * z - ph).cos();
            a *= 0.5;
            f *= 2.1;
        }
        h
    };
    let step = 2.0 / n as f32;
    for j in 0..=n {
        for i in 0..=n {
            let (x, z) = (-1.0 + i as f32 * step, -1.0 + j as f32 * step);
            p.positions.push(Vec3::new(x, height(x, z), z));
            let (dx, dz) = (
                height(x + 1e-3, z) - height(x - 1e-3, z),
                height(x, z + 1e-3) - height(x, z - 1e-3),
            );
            p.normals.push(Vec3::new(-dx, 2e-3, -dz).normalize());
            let uv = glam::Vec2::new(i as f32, j as f32) / n as f32;
            p.uv0.push(uv);
            p.chart_uv.push(uv * 2.0);
            p.chart.push(0);
        }
    }
    for j in 0..n {
        for i in 0..n {
            let v = j * (n + 1) + i;
            p.indices.extend([v, v + n + 1, v + 1, v + 1, v + n + 1, v + n + 2]);
        }
    }
    let mesh = s.mesh("terrain", vec![p]);
    s.node("terrain", mesh, Vec3::ZERO);
    let path = dir.join("terrain.glb");
    s.write(&path, kiln_fixtures::Container::Glb).expect("write");
    kiln_scene::load(&path).expect("load")
}

/// Closest-hit rays per second (M), median of `repeat` runs, for a pinhole
/// camera's 1024² primary rays over the scene's bake frame (from above and in
/// front, 60° field of view, in scanline order: coherent, as a renderer's
/// first hits), then for one cosine-distributed diffuse bounce from each of
/// those hits, in the same order.
fn camera_rays(scene: &kiln_scene::Scene, repeat: usize) -> (f64, f64) {
    use kiln_bake::trace::sample::{TexelSampler, cosine_hemisphere, onb};
    use rayon::prelude::*;
    let geom = kiln_bake::texel::geometry::Geometry::build(scene);
    let tracer = kiln_bake::trace::Tracer::build(&geom.positions);
    let (w, h) = (1024u32, 1024u32);
    let eye = Vec3::new(0.0, 0.45, -0.75);
    let fwd = (Vec3::new(0.0, -0.05, 0.1) - eye).normalize();
    let right = fwd.cross(Vec3::Y).normalize();
    let up = right.cross(fwd);
    let tan = (30.0f32).to_radians().tan();
    let primary: Vec<Vec3> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let sx = (2.0 * (x as f32 + 0.5) / w as f32 - 1.0) * tan;
            let sy = (1.0 - 2.0 * (y as f32 + 0.5) / h as f32) * tan;
            (fwd + right * sx + up * sy).normalize()
        })
        .collect();
    let rate = |rays: &[(Vec3, Vec3)]| {
        let mut v = Vec::new();
        for _ in 0..repeat.max(1) {
            let t = Instant::now();
            let hits: usize = rays
                .par_chunks(1024)
                .map(|c| {
                    c.iter()
                        .filter(|(o, d)| tracer.closest_hit(*o, *d, f32::INFINITY).is_some())
                        .count()
                })
                .sum();
            v.push(rays.len() as f64 / t.elapsed().as_secs_f64() / 1e6);
            assert!(hits > 0, "the rays meet the scene");
        }
        median(v)
    };
    let camera: Vec<(Vec3, Vec3)> = primary.iter().map(|&d| (eye, d)).collect();
    let cam = rate(&camera);
    // One bounce from each first hit, in pixel order.
    let bounce: Vec<(Vec3, Vec3)> = camera
        .par_iter()
        .enumerate()
        .filter_map(|(i, &(o, d))| {
            let hit = tracer.closest_hit(o, d, f32::INFINITY)?;
            let (p, n) = geom.surface(hit.tri, hit.b1, hit.b2);
            let ng = geom.shading[hit.tri as usize].ng;
            let (n, ng) = if ng.dot(d) > 0.0 { (-n, -ng) } else { (n, ng) };
            let l = cosine_hemisphere(TexelSampler::new(3, 0, i as u32, 0).get_2d(0, 0));
            let (t, b) = onb(n);
            Some((kiln_bake::trace::offset_ray_origin(p, ng), t * l.x + b * l.y + n * l.z))
        })
        .collect();
    (cam, rate(&bounce))
}

/// `kiln-bench normal-mesh [--segments N] [--resolution R] [--samples S] [--ao A]`:
/// a bumpy sphere of 2·N·(N/2 − 1) triangles (default N = 1024: 1.05M) baked onto
/// a 64×32 low-poly sphere's 2048² layout, with A ambient-occlusion rays per
/// sample (default 0: none).
fn normal_mesh(args: &[String]) {
    use kiln_bake::normal::mesh::*;
    let (mut seg, mut res, mut samples, mut ao) = (1024u32, 2048u32, 1u32, 0u32);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut v = || {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| bad_args(format!("{a} needs a number")))
        };
        match a.as_str() {
            "--segments" => seg = v(),
            "--resolution" => res = v(),
            "--samples" => samples = v(),
            "--ao" => ao = v(),
            other => bad_args(format!("unknown argument {other}")),
        }
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let (high, load_s) = sphere_scene(dir.path(), "high", seg, Some((0.02, 24.0, 24.0)));
    let (low, _) = sphere_scene(dir.path(), "low", 64, None);
    let tris: usize = high.meshes[0].primitives[0].triangles.len();
    let t = Instant::now();
    let b = bake_from_mesh(
        &high,
        &low,
        None,
        &MeshSettings {
            resolution: res,
            samples,
            ao_samples: ao,
            ..Default::default()
        },
        &NoProgress,
    )
    .expect("bake");
    let bake_s = t.elapsed().as_secs_f64();
    println!(
        "high→low: {tris} high-poly triangles (import {load_s:.2} s) onto {res}² ({} texels covered, {} missed), {samples} spp, {} threads: {bake_s:.2} s total (BVH build included), {} rays, {:.2} Mrays/s",
        b.covered_count,
        b.miss_count,
        rayon::current_num_threads(),
        b.rays,
        b.rays as f64 / bake_s / 1e6
    );
}

/// `kiln-bench unwrap [--segments N] [--resolution R]`: generate light-map UVs for
/// a bumpy sphere of 2·N·(N/2 − 1) triangles (default N = 320: 101,760) and print
/// time and layout quality, median time of `--repeat` (default 3).
fn unwrap_bench(args: &[String]) {
    let (mut seg, mut res, mut repeat) = (320u32, 2048u32, 3usize);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut v = || {
            it.next()
                .and_then(|v| v.parse::<u32>().ok())
                .unwrap_or_else(|| bad_args(format!("{a} needs a number")))
        };
        match a.as_str() {
            "--segments" => seg = v(),
            "--resolution" => res = v(),
            "--repeat" => repeat = v() as usize,
            other => bad_args(format!("unknown argument {other}")),
        }
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) = sphere_scene(dir.path(), "bumpy", seg, Some((0.05, 7.0, 5.0)));
    let tris = scene.meshes[0].primitives[0].triangles.len();
    let settings = LightmapSettings {
        resolution: res,
        ..Default::default()
    };
    let (plan, secs) = timed(repeat, || kiln_bake::plan_layout(&scene, &settings).expect("unwrap"));
    let q = &plan.quality;
    println!(
        "unwrap: {tris} triangles into {res}², {} threads: {:.2} s (median of {repeat}; unwrap {:.2} s, raster {:.2} s)",
        rayon::current_num_threads(),
        secs,
        plan.timings.unwrap,
        plan.timings.raster
    );
    println!(
        "| charts | used % | L2 stretch mean | L2 stretch max | density spread | padding (texels) | overlaps |\n|---:|---:|---:|---:|---:|---:|---:|\n| {} | {:.1} | {:.3} | {:.3} | {:.3} | {} | {} |",
        q.charts, q.utilization_percent, q.stretch_mean, q.stretch_max, q.density_spread, q.padding_texels, q.overlaps
    );
}

/// Raw BVH throughput on `scene`: 2M cosine-distributed rays from triangle
/// centroids (the bake's first-bounce mix), closest hit and occlusion, Mrays/s of
/// each of `repeat` runs, and the triangle count.
fn raw_bvh(scene: &kiln_scene::Scene, repeat: usize) -> (Vec<f64>, Vec<f64>, usize) {
    let geom = kiln_bake::texel::geometry::Geometry::build(scene);
    let tracer = kiln_bake::trace::Tracer::build(&geom.positions);
    let n = 2_000_000u32;
    let origins: Vec<(Vec3, Vec3)> = (0..n)
        .map(|i| {
            let tri = (kiln_bake::trace::sample::mix64(i as u64) % geom.len() as u64) as u32;
            let (p, nrm) = geom.surface(tri, 1.0 / 3.0, 1.0 / 3.0);
            let ng = geom.shading[tri as usize].ng;
            let s = kiln_bake::trace::sample::TexelSampler::new(7, 0, i, 0);
            let l = kiln_bake::trace::sample::cosine_hemisphere(s.get_2d(0, 0));
            let (t, b) = kiln_bake::trace::sample::onb(nrm);
            (
                kiln_bake::trace::offset_ray_origin(p, ng),
                t * l.x + b * l.y + nrm * l.z,
            )
        })
        .collect();
    use rayon::prelude::*;
    let mut closest = Vec::new();
    let mut occl = Vec::new();
    for _ in 0..repeat {
        let t = Instant::now();
        let hits: usize = origins
            .par_iter()
            .filter(|(o, d)| tracer.closest_hit(*o, *d, f32::INFINITY).is_some())
            .count();
        closest.push(n as f64 / t.elapsed().as_secs_f64() / 1e6);
        let t = Instant::now();
        let blocked: usize = origins
            .par_iter()
            .filter(|(o, d)| tracer.occluded(*o, *d, f32::INFINITY))
            .count();
        occl.push(n as f64 / t.elapsed().as_secs_f64() / 1e6);
        assert_eq!(hits, blocked, "closest-hit and occlusion agree on what is hit");
    }
    (closest, occl, geom.len())
}

/// `kiln-bench raw [SCENE | --terrain N] [--repeat N]`: [`raw_bvh`] alone, with
/// Mrays/s per thread; `--terrain N` traces a generated heightfield of 2·N²
/// triangles instead (N = 708: 1.0M, the size of issue 11's Embree figures)
/// and adds a camera's primary rays ([`camera_rays`]).
fn raw(args: &[String]) {
    let mut scene_path = "fixtures/demo/demo.gltf".to_string();
    let mut repeat = 5usize;
    let mut terrain: Option<u32> = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--repeat" => repeat = it.next().and_then(|v| v.parse().ok()).or_usage("--repeat N"),
            "--terrain" => terrain = Some(it.next().and_then(|v| v.parse().ok()).or_usage("--terrain N")),
            s => scene_path = s.to_string(),
        }
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = match terrain {
        Some(n) => {
            scene_path = format!("terrain of {} triangles", 2 * n as u64 * n as u64);
            terrain_scene(dir.path(), n)
        }
        None => kiln_scene::load(scene_path.as_ref()).unwrap_or_else(|e| {
            eprintln!("kiln-bench: {e}");
            std::process::exit(1);
        }),
    };
    let t = Instant::now();
    let (closest, occl, tris) = raw_bvh(&scene, repeat);
    let threads = rayon::current_num_threads() as f64;
    let (c, o) = (median(closest), median(occl));
    println!(
        "{scene_path}: {tris} triangles, {threads} threads: closest hit {c:.2} Mrays/s ({:.2}/thread), occlusion {o:.2} ({:.2}/thread), median of {repeat}; {:.1} s with BVH builds",
        c / threads,
        o / threads,
        t.elapsed().as_secs_f64()
    );
    if terrain.is_some() {
        let (cam, bounce) = camera_rays(&scene, repeat);
        println!(
            "camera: 1024² primary rays, closest hit {cam:.2} Mrays/s ({:.2}/thread); one diffuse bounce from each first hit, in pixel order: {bounce:.2} ({:.2}/thread); medians of {repeat}",
            cam / threads,
            bounce / threads
        );
    }
}

/// `kiln-bench encodings [SCENE] [--resolution N] [--samples N]`: bake once, then
/// per compact encoding the bytes per texel and the error it adds to the EXR:
/// relative RMSE over valid texels, the largest error relative to its texel's
/// largest channel, and in the dark
/// (valid texels below 1 % of the 99th-percentile luminance, where RGBM bands)
/// the median and 99th percentile of that error, and the texels decoded to black.
fn encodings(args: &[String]) {
    use kiln_bake::io::compact;
    let mut scene_path = "fixtures/demo/demo.gltf".to_string();
    let (mut res, mut samples) = (256u32, 64u32);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut v = || {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| bad_args(format!("{a} N")))
        };
        match a.as_str() {
            "--resolution" => res = v(),
            "--samples" => samples = v(),
            s => scene_path = s.to_string(),
        }
    }
    let scene = kiln_scene::load(scene_path.as_ref()).unwrap_or_else(|e| bad_args(e));
    let settings = kiln_bake::LightmapSettings {
        resolution: res,
        samples,
        ..Default::default()
    };
    let bake = kiln_bake::bake_lightmap(&scene, &settings, &kiln_bake::NoProgress).expect("bake");
    let lum = |t: [f32; 3]| 0.2126 * t[0] + 0.7152 * t[1] + 0.0722 * t[2];
    println!("{scene_path}, {res}², {samples} spp; errors of RGB against the f32 EXR over valid texels");
    println!("encoding  bytes/texel  rel RMSE   max rel   dark p50   dark p99    dark  crushed to 0");
    for a in &bake.atlases {
        let exr = kiln_bake::io::image::exr_bytes(a.width, a.height, &a.rgba).expect("exr");
        let n = a.rgba.len() as f64;
        let valid: Vec<usize> = (0..a.rgba.len()).filter(|&i| a.rgba[i][3] > 0.0).collect();
        let mut l: Vec<f32> = valid
            .iter()
            .map(|&i| lum([a.rgba[i][0], a.rgba[i][1], a.rgba[i][2]]))
            .collect();
        l.sort_by(f32::total_cmp);
        let p99 = l[(l.len() as f64 * 0.99) as usize];
        let max = a.rgba.iter().flat_map(|t| [t[0], t[1], t[2]]).fold(0.0f32, f32::max);
        let range = compact::rgbm_range(max);
        let ktx2 = compact::ktx2_rgba16f(a.width, a.height, &a.rgba).expect("ktx2");
        let rows: Vec<(&str, usize, Vec<[f32; 3]>)> = vec![
            ("exr", exr.len(), a.rgba.iter().map(|t| [t[0], t[1], t[2]]).collect()),
            (
                "rgbm",
                compact::rgbm_png(a.width, a.height, &a.rgba, range)
                    .expect("rgbm")
                    .len(),
                a.rgba
                    .iter()
                    .map(|t| compact::rgbm_decode(compact::rgbm_encode([t[0], t[1], t[2]], range), range))
                    .collect(),
            ),
            ("ktx2", ktx2.len(), {
                let (_, _, px) = compact::read_ktx2_rgba16f(&ktx2).expect("ktx2");
                px.iter().map(|p| [p[0], p[1], p[2]]).collect()
            }),
        ];
        for (name, bytes, dec) in rows {
            let (mut se, mut ss, mut max_rel, mut dark) = (0.0f64, 0.0f64, 0.0f64, 0usize);
            let (mut dark_rels, mut crushed) = (Vec::new(), 0usize);
            for &i in &valid {
                let t = a.rgba[i];
                let is_dark = lum([t[0], t[1], t[2]]) < 0.01 * p99;
                dark += is_dark as usize;
                // Relative to the texel's largest channel (a channel far below
                // the others may round to 0 without a visible change).
                let peak = t[0].max(t[1]).max(t[2]) as f64;
                crushed += (peak > 0.0 && dec[i] == [0.0; 3]) as usize;
                let mut texel_rel = 0.0f64;
                for k in 0..3 {
                    let e = (dec[i][k] - t[k]) as f64;
                    se += e * e;
                    ss += (t[k] as f64).powi(2);
                    if peak > 0.0 {
                        let r = e.abs() / peak;
                        max_rel = max_rel.max(r);
                        texel_rel = texel_rel.max(r);
                    }
                }
                if is_dark {
                    dark_rels.push(texel_rel);
                }
            }
            dark_rels.sort_by(f64::total_cmp);
            let pct = |q: f64| {
                dark_rels
                    .get(((dark_rels.len() as f64 - 1.0) * q) as usize)
                    .copied()
                    .unwrap_or(0.0)
                    * 100.0
            };
            println!(
                "{name:8}  {:11.3}  {:8.5} %  {:7.3} %  {:8.3} %  {:8.3} %  {dark:6}  {crushed}",
                bytes as f64 / n,
                (se / ss).sqrt() * 100.0,
                max_rel * 100.0,
                pct(0.5),
                pct(0.99),
            );
        }
        println!("(RGBM range {range}; 99th-percentile luminance {p99:.4})");
    }
}

/// `kiln-bench preview`: frame time of the runtime pass (what `kiln preview`
/// draws) on each baked glTF, from its default camera, in interleaved rounds
/// of `frames` frames; the median per scene, and its ratio to the first.
fn preview(args: &[String]) {
    let (mut w, mut h, mut frames, mut rounds) = (960u32, 720u32, 30u32, 3usize);
    let mut scenes = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--width" => w = val().parse().or_usage("--width W"),
            "--height" => h = val().parse().or_usage("--height H"),
            "--frames" => frames = val().parse().or_usage("--frames N"),
            "--rounds" => rounds = val().parse().or_usage("--rounds N"),
            s => scenes.push(s.to_string()),
        }
    }
    let gpu = kiln_runtime::offscreen::Headless::new().expect("a wgpu adapter");
    println!("adapter: {}, {w}×{h}, {frames} frames × {rounds} rounds", gpu.adapter);
    let loaded: Vec<_> = scenes
        .iter()
        .map(|p| kiln_runtime::scene::SceneData::load_baked(p.as_ref()).expect("a baked glTF"))
        .collect();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); loaded.len()];
    for _ in 0..rounds {
        for (scene, t) in loaded.iter().zip(&mut times) {
            let aspect = w as f32 / h as f32;
            let frame = kiln_runtime::gpu::FrameParams {
                camera: kiln_runtime::camera::Camera::framing(scene, aspect, None, None, None),
                aspect,
                light: None,
                exposure: 1.0,
                directional: true,
                punctual: Vec::new(),
            };
            let f = gpu
                .time_frames(
                    scene,
                    &frame,
                    (w, h),
                    (kiln_runtime::gpu::Filtering::default(), Default::default()),
                    frames,
                )
                .expect("frames render");
            // The first frame warms caches and compiles pipelines.
            t.extend(&f.main[1..]);
        }
    }
    let meds: Vec<f64> = times.iter().cloned().map(median).collect();
    for (p, m) in scenes.iter().zip(&meds) {
        println!("{p}: {:.2} ms/frame median, {:.3}× the first", m * 1e3, m / meds[0]);
    }
}

/// `kiln-bench shadows`: the runtime's shadow passes and scene pass on one baked
/// glTF, drawn with its mixed or realtime sun (else a sun along −Y, tilted), for
/// each shadow-map size and with shadows off, in interleaved rounds; medians,
/// and each one's ratio to the unshadowed scene pass.
fn shadows(args: &[String]) {
    use kiln_runtime::shadow::ShadowSettings;
    let (mut w, mut h, mut frames, mut rounds) = (960u32, 720u32, 20u32, 3usize);
    let mut sizes = vec![1024u32, 4096];
    let mut scene_path = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--width" => w = val().parse().or_usage("--width W"),
            "--height" => h = val().parse().or_usage("--height H"),
            "--frames" => frames = val().parse().or_usage("--frames N"),
            "--rounds" => rounds = val().parse().or_usage("--rounds N"),
            "--sizes" => sizes = val().split(',').map(|v| v.parse().or_usage("--sizes N,N")).collect(),
            s => scene_path = Some(s.to_string()),
        }
    }
    let path = scene_path.expect("kiln-bench shadows BAKED.gltf");
    let gpu = kiln_runtime::offscreen::Headless::new().expect("a wgpu adapter");
    let scene = kiln_runtime::scene::SceneData::load_baked(path.as_ref()).expect("a baked glTF");
    let aspect = w as f32 / h as f32;
    let sun = scene.sun().unwrap_or_else(|| {
        kiln_runtime::gpu::DirectionalLight::new(glam::Vec3::new(0.4, -1.0, 0.3), glam::Vec3::splat(3.0))
    });
    println!(
        "adapter: {}, {path}, {w}×{h}, sun {}, {frames} frames × {rounds} rounds",
        gpu.adapter,
        scene.sun_name().unwrap_or("(none in the bake: a default one)")
    );
    // Off first, then each size: (label, shadows on, settings).
    let mut cases: Vec<(String, bool, ShadowSettings)> = vec![("off".into(), false, ShadowSettings::default())];
    for &s in &sizes {
        let settings = ShadowSettings {
            size: s,
            ..Default::default()
        };
        cases.push((format!("{s}² × {} cascades", settings.cascades), true, settings));
    }
    let mut times: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); cases.len()];
    for _ in 0..rounds {
        for ((_, on, settings), t) in cases.iter().zip(&mut times) {
            let frame = kiln_runtime::gpu::FrameParams {
                camera: kiln_runtime::camera::Camera::framing(&scene, aspect, None, None, None),
                aspect,
                light: Some(kiln_runtime::gpu::DirectionalLight { shadows: *on, ..sun }),
                exposure: 1.0,
                directional: true,
                punctual: Vec::new(),
            };
            let f = gpu
                .time_frames(
                    &scene,
                    &frame,
                    (w, h),
                    (kiln_runtime::gpu::Filtering::default(), *settings),
                    frames,
                )
                .expect("frames render");
            // The first frame warms caches and compiles pipelines.
            t.0.extend(&f.shadow[1..]);
            t.1.extend(&f.main[1..]);
        }
    }
    let base = median(times[0].1.clone());
    for ((label, _, _), (sh, main)) in cases.iter().zip(&mut times) {
        let (s, m) = (median(sh.clone()), median(main.clone()));
        println!(
            "{label}: shadow passes {:.2} ms, scene pass {:.2} ms ({:.3}× unshadowed), frame {:.3}× unshadowed",
            s * 1e3,
            m * 1e3,
            m / base,
            (s + m) / base
        );
    }
}

/// `kiln-bench probes`: the scene pass's cost of probe lighting on one baked
/// glTF with probes: a dynamic box at the scene's centre lit by the probes,
/// against the same frame with the probes taken away (the box black), in
/// interleaved rounds; medians and the ratio.
fn probes(args: &[String]) {
    use kiln_runtime::scene::SceneData;
    let (mut frames, mut rounds) = (20u32, 3usize);
    let mut path = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--frames" => frames = val().parse().or_usage("--frames N"),
            "--rounds" => rounds = val().parse().or_usage("--rounds N"),
            s => path = Some(s.to_string()),
        }
    }
    let path = path.expect("kiln-bench probes BAKED.gltf (baked with --probes)");
    let gpu = kiln_runtime::offscreen::Headless::new().expect("a wgpu adapter");
    let mut with = SceneData::load_baked(path.as_ref()).expect("a baked glTF");
    assert!(
        with.probes.is_some(),
        "{path} has no light probes: bake it with --probes"
    );
    let (w, h) = (960u32, 720u32);
    let aspect = w as f32 / h as f32;
    let camera = kiln_runtime::camera::Camera::framing(&with, aspect, None, None, None);
    let (lo, hi) = with.bounds().expect("a scene with geometry");
    let half = glam::Vec3::splat((hi - lo).length() * 0.08);
    let cube = SceneData::box_object(half);
    with.add_dynamic(cube, glam::Mat4::from_translation((lo + hi) * 0.5));
    let mut without = with.clone();
    without.probes = None;
    println!(
        "adapter: {}, {path}, {w}×{h}, {frames} frames × {rounds} rounds",
        gpu.adapter
    );
    let frame = kiln_runtime::gpu::FrameParams {
        camera,
        aspect,
        light: None,
        punctual: Vec::new(),
        exposure: 1.0,
        directional: true,
    };
    let [a, b] = scene_passes(&gpu, [&without, &with], &frame, (w, h), (frames, rounds));
    println!(
        "scene pass without probes {:.2} ms, with probes {:.2} ms: {:.3}×",
        a * 1e3,
        b * 1e3,
        b / a
    );
}

/// Median scene-pass seconds of each of `scenes` from `frame` at `size`:
/// `rounds` interleaved rounds of `frames` frames, the first of each round
/// (caches, pipeline compilation) left out.
pub(crate) fn scene_passes(
    gpu: &kiln_runtime::offscreen::Headless,
    scenes: [&kiln_runtime::scene::SceneData; 2],
    frame: &kiln_runtime::gpu::FrameParams,
    size: (u32, u32),
    (frames, rounds): (u32, usize),
) -> [f64; 2] {
    let mut times = [Vec::new(), Vec::new()];
    for _ in 0..rounds {
        for (scene, t) in scenes.into_iter().zip(&mut times) {
            let f = gpu
                .time_frames(scene, frame, size, (Default::default(), Default::default()), frames)
                .expect("frames render");
            t.extend(&f.main[1..]);
        }
    }
    times.map(median)
}

/// The benchmarks and their flags, on stderr (`--help` anywhere prints them
/// and exits 0).
fn usage() {
    eprintln!(
        "usage: kiln-bench lightmap [SCENE] [--resolution N] [--reference-samples N] [--ladder 16,32,...] [--repeat N] [--csv FILE]"
    );
    eprintln!(
        "       kiln-bench curve [--resolution N] [--reference-samples N] [--repeat N] [--out DIR] [--scenes demo,cornell,furnace,sphere]"
    );
    eprintln!(
        "                        [--samplings fixed,adaptive,denoised,cache,cache+denoised,cache+sparse,cache+sparse+denoised]"
    );
    eprintln!(
        "                        [--ladder 8,16,...] [--targets 0.06,0.03,...] [--spacing N] [--seams on|off] [--plot CSV]"
    );
    eprintln!("       kiln-bench normal-height [--size N] [--repeat N]");
    eprintln!("       kiln-bench normal-mesh [--segments N] [--resolution R] [--samples S] [--ao A]");
    eprintln!("       kiln-bench unwrap [--segments N] [--resolution R] [--repeat N]");
    eprintln!("       kiln-bench raw [SCENE | --terrain N] [--repeat N]");
    eprintln!("       kiln-bench encodings [SCENE] [--resolution N] [--samples N]");
    eprintln!("       kiln-bench preview BAKED.gltf... [--width W] [--height H] [--frames N] [--rounds N]");
    eprintln!(
        "       kiln-bench shadows BAKED.gltf [--sizes 1024,4096] [--width W] [--height H] [--frames N] [--rounds N]"
    );
    eprintln!("       kiln-bench probes BAKED.gltf [--frames N] [--rounds N]");
    eprintln!(
        "       kiln-bench reflections [SCENE] [--sizes 64,128,256,512,1024] [--repeat N] [--frames N] [--rounds N]"
    );
    eprintln!("       kiln-bench scale [--max-segments N] [--max-resolution R]");
}

/// A bad command line: the message and the usage on stderr, exit status 2 (not
/// a panic and its backtrace).
fn bad_args(msg: impl std::fmt::Display) -> ! {
    eprintln!("kiln-bench: {msg}");
    usage();
    std::process::exit(2);
}

/// A flag's value or [`bad_args`] naming what was expected.
trait OrUsage<T> {
    fn or_usage(self, what: &str) -> T;
}

impl<T> OrUsage<T> for Option<T> {
    fn or_usage(self, what: &str) -> T {
        self.unwrap_or_else(|| bad_args(format!("expected {what}")))
    }
}

impl<T, E: std::fmt::Display> OrUsage<T> for Result<T, E> {
    fn or_usage(self, what: &str) -> T {
        self.unwrap_or_else(|e| bad_args(format!("expected {what}: {e}")))
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        usage();
        return;
    }
    match args.first().map(String::as_str) {
        Some("unwrap") => return unwrap_bench(&args[1..]),
        Some("curve") => return curve::run(&args[1..]),
        Some("normal-height") => return normal_height(&args[1..]),
        Some("normal-mesh") => return normal_mesh(&args[1..]),
        Some("raw") => return raw(&args[1..]),
        Some("encodings") => return encodings(&args[1..]),
        Some("preview") => return preview(&args[1..]),
        Some("shadows") => return shadows(&args[1..]),
        Some("probes") => return probes(&args[1..]),
        Some("reflections") => return reflections::run(&args[1..]),
        Some("scale") => return scale::run(&args[1..]),
        Some("lightmap") => {}
        _ => bad_args("which benchmark?"),
    }
    let mut scene_path = "fixtures/demo/demo.gltf".to_string();
    let (mut res, mut ref_spp, mut repeat) = (128u32, 4096u32, 3usize);
    let mut ladder = vec![16u32, 32, 64, 128, 256, 512];
    let mut csv: Option<String> = None;
    let mut it = args.iter().skip(1);
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .unwrap_or_else(|| bad_args(format!("{a} needs a value")))
        };
        match a.as_str() {
            "--resolution" => res = val().parse().or_usage("--resolution N"),
            "--reference-samples" => ref_spp = val().parse().or_usage("--reference-samples N"),
            "--repeat" => repeat = val().parse().or_usage("--repeat N"),
            "--ladder" => ladder = val().split(',').map(|s| s.parse().or_usage("--ladder a,b,c")).collect(),
            "--csv" => csv = Some(val()),
            s => scene_path = s.to_string(),
        }
    }
    let scene = match kiln_scene::load(scene_path.as_ref()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("kiln-bench: {e}");
            std::process::exit(1);
        }
    };
    // The unbiased path estimator, not denoised: this measures the tracer.
    let base = LightmapSettings {
        resolution: res,
        bounces: 3,
        estimator: kiln_bake::Estimator::Path,
        denoise: false,
        ..Default::default()
    };
    let threads = rayon::current_num_threads();
    println!("scene {scene_path}, {res}×{res}, 3 bounces, {threads} threads, reference {ref_spp} spp (seed 1)\n");
    let reference = bake_lightmap(
        &scene,
        &LightmapSettings {
            samples: ref_spp,
            seed: 1,
            ..base.clone()
        },
        &NoProgress,
    )
    .expect("reference bake");
    let reference = curve::reference_of(&reference).values;
    let mut rows = Vec::new();
    println!("| samples | time (s) | rays | Mrays/s | rel. RMSE | RMSE × √time |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for &spp in &ladder {
        let settings = LightmapSettings {
            samples: spp,
            ..base.clone()
        };
        let (b, t) = timed(repeat, || bake_lightmap(&scene, &settings, &NoProgress).expect("bake"));
        let err = curve::rel_rmse(&b, &reference);
        println!(
            "| {spp} | {t:.3} | {} | {:.2} | {err:.4} | {:.4} |",
            b.stats.rays,
            b.stats.rays as f64 / t / 1e6,
            err * t.sqrt()
        );
        rows.push(format!(
            "{spp},{t},{},{},{err}",
            b.stats.rays,
            b.stats.rays as f64 / t / 1e6
        ));
    }

    // Raw traversal: the same diffuse ray mix without integration.
    let (closest, occl, tris) = raw_bvh(&scene, repeat);

    println!(
        "\nraw BVH ({} triangles, {threads} threads): closest hit {:.2} Mrays/s, occlusion {:.2} Mrays/s (median of {repeat})",
        tris,
        median(closest.clone()),
        median(occl.clone())
    );
    if let Some(p) = csv {
        let mut text = String::from("samples,time_s,rays,mrays_per_s,rel_rmse\n");
        text.extend(rows.iter().map(|r| format!("{r}\n")));
        text.push_str(&format!(
            "# raw closest-hit Mrays/s {:.3}, occlusion {:.3}\n",
            median(closest),
            median(occl)
        ));
        std::fs::write(&p, text).expect("write csv");
    }
}
