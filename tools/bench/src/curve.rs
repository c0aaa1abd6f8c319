//! `kiln-bench curve [--resolution N] [--reference-samples N] [--repeat N] [--out DIR] [--scenes a,b]
//!  [--samplings fixed,adaptive,…] [--ladder 16,32,… --targets 0.1,0.05,…] [--spacing N] [--seams on|off]
//!  [--plot CSV]`
//!
//! `--seams` (on, the bake's default) stitches the rows' seams; references never are.
//!
//! `--plot CSV` redraws the plot from an earlier run's CSV without baking.
//!
//! Time against error for four scenes:
//! - `demo`: the bundled demo room, 3 bounces;
//! - `cornell`: the Cornell box fixture (OBJ, generated layout), 8 bounces, as
//!   issue 11 measured it against Cycles;
//! - `furnace`: a closed box, every face emitting Le with albedo ρ, 3 bounces:
//!   every texel is exactly Le·Σ₀³ρᵏ;
//! - `sphere`: an emissive sphere over a black plane, direct light only: every
//!   texel is Le·(R/d)²·cos θ at its sample point.
//!
//! The demo and the Cornell box are scored against a converged bake of the
//! unbiased estimator (`--reference-samples`, another seed, not denoised), cached
//! under target/bench-reference; the reference's own estimated noise is taken out
//! of each measured error in quadrature (both are independent), and the raw
//! figure is printed beside it.
//!
//! Rows (`--samplings`): `fixed` (the path estimator, `samples` everywhere: the
//! default before issue 11), `adaptive` (`--target-error`, a 4096 cap), `denoised`
//! (fixed, then the denoiser), `cache` (the radiance-cache estimator),
//! `cache+denoised` (today's default), and `cache+sparse` and
//! `cache+sparse+denoised` (`--indirect sparse`, sites `--spacing` texels apart,
//! default 3). Each point is the median time of `--repeat`
//! runs. Per row: time, rays, Mrays/s per thread, relative RMSE, mean bias and
//! bake.json's estimate; then each row's time to reach 3 % and 1.5 % and its
//! speed-up over fixed sampling. Writes DIR/curve.csv and DIR/curve.png: log-log,
//! time on x, error on y, with a 1/√t line through each scene's first fixed point.

use crate::{OrUsage, bad_args};
use glam::{DVec3, Vec3};
use kiln_bake::{Estimator, Indirect, LightmapBake, LightmapSettings, NoProgress, bake_lightmap};
use std::path::{Path, PathBuf};

/// Per-texel reference E/π (None: not compared), and the reference's own
/// estimated relative RMSE (0 for the analytic references).
pub(crate) struct Reference {
    pub values: Vec<Option<Vec3>>,
    pub noise: f64,
}

/// The scenes of the curve, in plot order.
const SCENES: [&str; 4] = ["demo", "cornell", "furnace", "sphere"];

struct Case {
    name: &'static str,
    /// The fixture file the scene loads (keys the cached reference).
    fixture: PathBuf,
    scene: kiln_scene::Scene,
    base: LightmapSettings,
    fixed: Vec<u32>,
    targets: Vec<f32>,
}

fn furnace(dir: &Path, res: u32) -> (kiln_scene::Scene, f32) {
    let (rho, le) = (0.5f32, 2.0f32);
    let (s, _) = kiln_fixtures::furnace(rho, le, res);
    let path = dir.join("furnace.gltf");
    s.write(&path, kiln_fixtures::Container::Separate)
        .expect("write furnace");
    (
        kiln_scene::load(&path).expect("load furnace"),
        (0..=3).map(|k| le * rho.powi(k)).sum(),
    )
}

const SPHERE: (f32, Vec3, f32) = (0.5, Vec3::new(0.2, 1.6, 0.1), 4.0);

fn sphere(dir: &Path, res: u32) -> kiln_scene::Scene {
    let (r, c, le) = SPHERE;
    let (s, _) = kiln_fixtures::emissive_sphere_over_plane(r, c, le, res);
    let path = dir.join("sphere.gltf");
    s.write(&path, kiln_fixtures::Container::Separate)
        .expect("write sphere");
    kiln_scene::load(&path).expect("load sphere")
}

/// World-space sample point of each texel of atlas 0 (the points the bake shades).
fn sample_points(scene: &kiln_scene::Scene, settings: &LightmapSettings) -> Vec<Option<(DVec3, u32)>> {
    let plan = kiln_bake::plan_layout(scene, settings).expect("layout");
    let f = &plan.geom.frame;
    plan.rasters[0]
        .texels
        .iter()
        .map(|t| {
            t.map(|t| {
                let (p, _) = plan.geom.surface(t.tri, t.b1, t.b2);
                (
                    p.as_dvec3() * f.scale + f.center,
                    plan.geom.source[t.tri as usize].instance,
                )
            })
        })
        .collect()
}

/// A converged bake's valid texels as a reference.
pub(crate) fn reference_of(b: &LightmapBake) -> Reference {
    Reference {
        values: b.atlases[0]
            .rgba
            .iter()
            .map(|t| (t[3] == 1.0).then_some(Vec3::new(t[0], t[1], t[2])))
            .collect(),
        noise: b.atlases[0].stats.estimated_rel_rmse,
    }
}

/// Relative RMSE over texels valid in the bake and present in the reference.
pub(crate) fn rel_rmse(b: &LightmapBake, r: &[Option<Vec3>]) -> f64 {
    let (mut se, mut sr) = (0.0f64, 0.0f64);
    for (x, y) in b.atlases[0].rgba.iter().zip(r) {
        if let (true, Some(y)) = (x[3] == 1.0, y) {
            for c in 0..3 {
                se += ((x[c] - y[c]) as f64).powi(2);
                sr += (y[c] as f64).powi(2);
            }
        }
    }
    (se / sr.max(1e-30)).sqrt()
}

/// Mean bias relative to the reference's mean: Σ(x − y) / Σ y over the same texels.
pub(crate) fn mean_bias(b: &LightmapBake, r: &[Option<Vec3>]) -> f64 {
    let (mut d, mut sr) = (0.0f64, 0.0f64);
    for (x, y) in b.atlases[0].rgba.iter().zip(r) {
        if let (true, Some(y)) = (x[3] == 1.0, y) {
            for c in 0..3 {
                d += (x[c] - y[c]) as f64;
                sr += y[c] as f64;
            }
        }
    }
    d / sr.max(1e-30)
}

/// What an unbiased bake converges to, as far as the cached references know:
/// raise it with any change that moves that answer, so that references baked
/// before it are not reused. 2: unocclusion rays start behind the sample point
/// (points on a neighbouring face's plane no longer leak light by rounding).
const REFERENCE_REVISION: u32 = 2;

/// A converged reference bake, cached under target/bench-reference (keyed by the
/// scene's name, the settings, the bytes of its fixture file and
/// [`REFERENCE_REVISION`]) so that reruns of the curve skip it.
fn cached_reference(name: &str, fixture: &Path, scene: &kiln_scene::Scene, s: &LightmapSettings) -> Reference {
    let bytes = std::fs::read(fixture).unwrap_or_default();
    let key = format!(
        "{name}-r{REFERENCE_REVISION}-{}-{}spp-{}b-seed{}-{}-{:016x}",
        s.resolution,
        s.samples,
        s.bounces,
        s.seed,
        s.estimator.name(),
        bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64)
            .wrapping_mul(0x100_0000_01b3))
    );
    let path = PathBuf::from("target/bench-reference").join(format!("{key}.f32"));
    if let Ok(raw) = std::fs::read(&path) {
        let f: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        println!("reference: {} (cached)", path.display());
        // Texels, then the reference's estimated error.
        let (texels, noise) = f.split_at(f.len() - 1);
        return Reference {
            values: texels
                .chunks_exact(3)
                .map(|c| (!c[0].is_nan()).then(|| Vec3::new(c[0], c[1], c[2])))
                .collect(),
            noise: noise[0] as f64,
        };
    }
    let t = std::time::Instant::now();
    let r = reference_of(&bake_lightmap(scene, s, &NoProgress).expect("reference bake"));
    println!(
        "reference: {} spp, {:.1} s, estimated rel. RMSE {:.4} → {}",
        s.samples,
        t.elapsed().as_secs_f64(),
        r.noise,
        path.display()
    );
    let raw: Vec<u8> = r
        .values
        .iter()
        .flat_map(|v| v.map_or([f32::NAN; 3], |v| v.to_array()))
        .chain([r.noise as f32])
        .flat_map(f32::to_le_bytes)
        .collect();
    std::fs::create_dir_all(path.parent().expect("parent")).expect("create target/bench-reference");
    std::fs::write(&path, raw).expect("write reference");
    r
}

/// How a row reached an error.
#[derive(Clone, Copy, PartialEq)]
enum Reached {
    /// Between two of its points (log–log interpolation).
    Between,
    /// Already at its first point.
    First,
    /// Past its last point, extrapolated at the Monte Carlo rate (error ∝ 1/√t).
    Extrapolated,
}

/// Time at which a row's error falls to `target` (see [`Reached`]).
fn time_to(points: &[&Point], target: f64) -> Option<(f64, Reached)> {
    let mut pts: Vec<(f64, f64)> = points.iter().map(|p| (p.time, p.err)).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    if pts.first()?.1 <= target {
        return Some((pts[0].0, Reached::First));
    }
    let between = pts.windows(2).find_map(|w| {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        (e0 > target && e1 <= target).then(|| {
            let f = (target.ln() - e0.ln()) / (e1.ln() - e0.ln());
            ((t0.ln() + f * (t1.ln() - t0.ln())).exp(), Reached::Between)
        })
    });
    between.or_else(|| {
        let &(t, e) = pts.last()?;
        Some((t * (e / target).powi(2), Reached::Extrapolated))
    })
}

/// How a curve point was sampled.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Sampling {
    /// `samples` paths everywhere (the unbiased estimate; today's default).
    Fixed,
    /// `--target-error`.
    Adaptive,
    /// `samples` paths everywhere, then `--denoise on`.
    Denoised,
    /// `--estimator cache`, `samples` paths everywhere.
    Cache,
    /// `--estimator cache --denoise on`.
    CacheDenoised,
    /// `--estimator cache --indirect sparse --denoise off`.
    CacheSparse,
    /// `--estimator cache --indirect sparse --denoise on`.
    CacheSparseDenoised,
}

impl Sampling {
    const ALL: [Sampling; 7] = [
        Sampling::Fixed,
        Sampling::Adaptive,
        Sampling::Denoised,
        Sampling::Cache,
        Sampling::CacheDenoised,
        Sampling::CacheSparse,
        Sampling::CacheSparseDenoised,
    ];

    fn name(self) -> &'static str {
        match self {
            Sampling::Fixed => "fixed",
            Sampling::Adaptive => "adaptive",
            Sampling::Denoised => "denoised",
            Sampling::Cache => "cache",
            Sampling::CacheDenoised => "cache+denoised",
            Sampling::CacheSparse => "cache+sparse",
            Sampling::CacheSparseDenoised => "cache+sparse+denoised",
        }
    }

    fn parse(s: &str) -> Option<Sampling> {
        Sampling::ALL.into_iter().find(|m| m.name() == s)
    }

    /// The bake settings of one point at `budget` (spp, or the target error).
    fn settings(self, base: &LightmapSettings, budget: f64, spacing: u32) -> LightmapSettings {
        match self {
            Sampling::Adaptive => LightmapSettings {
                samples: 4096,
                target_error: Some(budget as f32),
                estimator: Estimator::Path,
                denoise: false,
                ..base.clone()
            },
            _ => LightmapSettings {
                samples: budget as u32,
                denoise: matches!(
                    self,
                    Sampling::Denoised | Sampling::CacheDenoised | Sampling::CacheSparseDenoised
                ),
                estimator: if matches!(self, Sampling::Fixed | Sampling::Denoised) {
                    Estimator::Path
                } else {
                    Estimator::Cache
                },
                indirect: if matches!(self, Sampling::CacheSparse | Sampling::CacheSparseDenoised) {
                    Indirect::Sparse { spacing }
                } else {
                    Indirect::Dense
                },
                ..base.clone()
            },
        }
    }
}

struct Point {
    scene: &'static str,
    sampling: Sampling,
    budget: f64,
    time: f64,
    rays: u64,
    /// Relative RMSE against the reference, its own noise removed.
    err: f64,
    /// The same, as measured.
    err_raw: f64,
    bias: f64,
    estimate: f64,
}

pub fn run(args: &[String]) {
    let (mut res, mut ref_spp, mut repeat) = (128u32, 4096u32, 3usize);
    let mut out = PathBuf::from("docs/bench");
    let mut only: Option<Vec<String>> = None;
    let mut targets: Option<Vec<f32>> = None;
    let mut ladder: Option<Vec<u32>> = None;
    let mut samplings: Vec<Sampling> = Sampling::ALL.to_vec();
    let mut spacing = kiln_bake::lightmap::sparse::DEFAULT_SPACING;
    let mut seams = true;
    let mut it = args.iter();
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
            "--spacing" => spacing = val().parse().or_usage("--spacing N"),
            "--seams" => {
                seams = match val().as_str() {
                    "on" => true,
                    "off" => false,
                    v => bad_args(format!("expected --seams on|off, got {v}")),
                }
            }
            "--out" => out = PathBuf::from(val()),
            "--targets" => targets = Some(val().split(',').map(|v| v.parse().or_usage("--targets a,b")).collect()),
            "--ladder" => ladder = Some(val().split(',').map(|v| v.parse().or_usage("--ladder a,b")).collect()),
            "--plot" => {
                // Re-plot an earlier run's CSV without baking.
                let csv = std::fs::read_to_string(val()).or_usage("--plot CSV");
                let points: Vec<Point> = csv
                    .lines()
                    .skip(1)
                    .filter_map(|l| {
                        let f: Vec<&str> = l.split(',').collect();
                        let scene = SCENES.into_iter().find(|n| *n == f[0])?;
                        Some(Point {
                            scene,
                            sampling: Sampling::parse(f[1])?,
                            budget: f[2].parse().ok()?,
                            time: f[3].parse().ok()?,
                            rays: f[4].parse().ok()?,
                            err: f[5].parse().ok()?,
                            estimate: f[6].parse().ok()?,
                            bias: f.get(7).and_then(|b| b.parse().ok()).unwrap_or(0.0),
                            err_raw: f.get(8).and_then(|b| b.parse().ok()).unwrap_or(f64::NAN),
                        })
                    })
                    .collect();
                std::fs::create_dir_all(&out).expect("create --out");
                plot(&points, &out.join("curve.png"), res, rayon::current_num_threads()).expect("plot");
                return;
            }
            "--scenes" => only = Some(val().split(',').map(str::to_string).collect()),
            "--samplings" => {
                samplings = val()
                    .split(',')
                    .map(|v| Sampling::parse(v).unwrap_or_else(|| bad_args(format!("unknown sampling {v}"))))
                    .collect()
            }
            s => bad_args(format!("unknown argument {s}")),
        }
    }
    std::fs::create_dir_all(&out).expect("create --out");
    let tmp = tempfile::tempdir().expect("tempdir");
    let base = LightmapSettings {
        resolution: res,
        bounces: 3,
        ..Default::default()
    };
    let (furnace_scene, furnace_value) = furnace(tmp.path(), res);
    let cases = [
        Case {
            name: "demo",
            fixture: "fixtures/demo/demo.gltf".into(),
            scene: kiln_scene::load("fixtures/demo/demo.gltf".as_ref()).expect("demo scene (run from the repo root)"),
            base: base.clone(),
            // From 8 paths: the default reaches 3 % near 16 on the demo and
            // before it on the box, where 16 alone left that time unresolved.
            fixed: vec![8, 16, 32, 64, 128, 256, 512],
            targets: vec![0.12, 0.08, 0.06, 0.04, 0.03, 0.02],
        },
        // The Cornell box of issue 11: 8 bounces, as Cycles and Mitsuba were run.
        Case {
            name: "cornell",
            fixture: "fixtures/cornell-box/CornellBox-Original.obj".into(),
            scene: kiln_scene::load("fixtures/cornell-box/CornellBox-Original.obj".as_ref())
                .expect("Cornell box (run from the repo root)"),
            base: LightmapSettings {
                bounces: 8,
                ..base.clone()
            },
            fixed: vec![8, 16, 32, 64, 128, 256, 512],
            targets: vec![0.12, 0.08, 0.06, 0.04, 0.03, 0.02],
        },
        Case {
            name: "furnace",
            fixture: PathBuf::new(),
            scene: furnace_scene,
            base: base.clone(),
            fixed: vec![16, 32, 64, 128, 256, 512],
            targets: vec![0.06, 0.04, 0.03, 0.02, 0.014, 0.01],
        },
        Case {
            name: "sphere",
            fixture: PathBuf::new(),
            scene: sphere(tmp.path(), res),
            base: LightmapSettings {
                bounces: 0,
                ..base.clone()
            },
            fixed: vec![16, 32, 64, 128, 256, 512],
            targets: vec![0.06, 0.04, 0.03, 0.02, 0.014, 0.01],
        },
    ];
    let threads = rayon::current_num_threads();
    println!("{res}×{res}, {threads} threads, median of {repeat} runs\n");
    println!(
        "| scene | sampling | budget | time (s) | rays | Mrays/s/thread | rel. RMSE | (as measured) | mean bias | estimated |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut points = Vec::new();
    for case in cases
        .iter()
        .filter(|c| only.as_ref().is_none_or(|o| o.iter().any(|n| n == c.name)))
    {
        let reference: Reference = match case.name {
            "furnace" => {
                let b = bake_lightmap(&case.scene, &case.base, &NoProgress).expect("bake");
                Reference {
                    values: b.atlases[0]
                        .rgba
                        .iter()
                        .map(|t| (t[3] == 1.0).then_some(Vec3::splat(furnace_value)))
                        .collect(),
                    noise: 0.0,
                }
            }
            "sphere" => {
                let (r, c, le) = SPHERE;
                let plane = case
                    .scene
                    .instances
                    .iter()
                    .position(|i| i.name == "plane")
                    .expect("plane") as u32;
                Reference {
                    values: sample_points(&case.scene, &case.base)
                        .into_iter()
                        .map(|p| {
                            let (p, inst) = p?;
                            let d = c.as_dvec3() - p;
                            let e = le as f64 * (r as f64 * r as f64 / d.length_squared()) * (d.y / d.length());
                            (inst == plane).then_some(Vec3::splat(e as f32))
                        })
                        .collect(),
                    noise: 0.0,
                }
            }
            _ => {
                // The unbiased estimator, not denoised, another seed.
                let s = LightmapSettings {
                    samples: ref_spp,
                    seed: 1,
                    estimator: Estimator::Path,
                    denoise: false,
                    // Each texel's own value: stitching is part of what is scored.
                    seams: false,
                    ..case.base.clone()
                };
                cached_reference(case.name, &case.fixture, &case.scene, &s)
            }
        };
        let fixed = ladder.as_ref().unwrap_or(&case.fixed);
        let targets = targets.as_ref().unwrap_or(&case.targets);
        let runs = samplings.iter().flat_map(|&sampling| {
            let budgets: Vec<f64> = if sampling == Sampling::Adaptive {
                targets.iter().map(|&e| e as f64).collect()
            } else {
                fixed.iter().map(|&n| n as f64).collect()
            };
            budgets.into_iter().map(move |b| (sampling, b))
        });
        for (sampling, budget) in runs {
            let s = LightmapSettings {
                seams,
                ..sampling.settings(&case.base, budget, spacing)
            };
            let (b, time) = crate::timed(repeat, || bake_lightmap(&case.scene, &s, &NoProgress).expect("bake"));
            let p = Point {
                scene: case.name,
                sampling,
                budget,
                time,
                rays: b.stats.rays,
                err_raw: rel_rmse(&b, &reference.values),
                // The reference's own noise, independent of the bake's, taken out
                // in quadrature.
                err: (rel_rmse(&b, &reference.values).powi(2) - reference.noise.powi(2))
                    .max(0.0)
                    .sqrt(),
                bias: mean_bias(&b, &reference.values),
                estimate: b.estimated_rel_rmse,
            };
            println!(
                "| {} | {} | {} | {:.3} | {} | {:.2} | {:.4} | {:.4} | {:+.4} | {:.4} |",
                p.scene,
                sampling.name(),
                if sampling == Sampling::Adaptive {
                    format!("E = {}", budget as f32)
                } else {
                    format!("{budget} spp")
                },
                p.time,
                p.rays,
                p.rays as f64 / p.time / 1e6 / threads as f64,
                p.err,
                p.err_raw,
                p.bias,
                p.estimate
            );
            points.push(p);
        }
    }
    // Time to reach 3 % and 1.5 %, per scene and sampling, and fixed sampling's time
    // over it (the speed-up); "~" marks a time extrapolated past the row's last point
    // at error ∝ 1/√t, "≤" one its first point already beats.
    println!("\n| scene | sampling | time to 3 % (s) | × fixed | time to 1.5 % (s) | × fixed |");
    println!("|---|---|---:|---:|---:|---:|");
    for scene in SCENES {
        let row = |sampling: Sampling, target: f64| {
            let pts: Vec<&Point> = points
                .iter()
                .filter(|p| p.scene == scene && p.sampling == sampling)
                .collect();
            time_to(&pts, target)
        };
        for &sampling in &samplings {
            if !points.iter().any(|p| p.scene == scene && p.sampling == sampling) {
                continue;
            }
            let cell = |target: f64| match (row(sampling, target), row(Sampling::Fixed, target)) {
                (Some((t, how)), base) => (
                    match how {
                        Reached::First => format!("≤ {t:.3}"),
                        Reached::Between => format!("{t:.3}"),
                        Reached::Extrapolated => format!("~{t:.3}"),
                    },
                    base.map_or("".into(), |(b, _)| format!("{:.2}", b / t)),
                ),
                (None, _) => ("—".into(), String::new()),
            };
            let ((a, ar), (b, br)) = (cell(0.03), cell(0.015));
            println!("| {scene} | {} | {a} | {ar} | {b} | {br} |", sampling.name());
        }
    }
    let mut csv =
        String::from("scene,sampling,budget,time_s,rays,rel_rmse,estimated_rel_rmse,mean_bias,rel_rmse_raw\n");
    for p in &points {
        csv += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            p.scene,
            p.sampling.name(),
            p.budget,
            p.time,
            p.rays,
            p.err,
            p.estimate,
            p.bias,
            p.err_raw
        );
    }
    std::fs::write(out.join("curve.csv"), csv).expect("write curve.csv");
    match plot(&points, &out.join("curve.png"), res, threads) {
        Ok(()) => println!("\nwrote {0}/curve.csv and {0}/curve.png", out.display()),
        Err(e) => println!("\nwrote {}/curve.csv; no plot: {e}", out.display()),
    }
}

/// The log-log plot. Text needs a TrueType font: DejaVu Sans from the system
/// (Debian: fonts-dejavu-core).
fn plot(points: &[Point], path: &Path, res: u32, threads: usize) -> Result<(), String> {
    use plotters::prelude::*;
    const FONTS: [&str; 2] = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
    ];
    let font = FONTS
        .iter()
        .find_map(|p| std::fs::read(p).ok())
        .ok_or("DejaVuSans.ttf not found (apt-get install fonts-dejavu-core)")?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(font.into_boxed_slice()))
        .map_err(|_| "bad font file")?;
    let (w, h) = (1280u32, 760u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (t0, t1) = points
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), p| (a.min(p.time), b.max(p.time)));
        let (e0, e1) = points
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), p| (a.min(p.err), b.max(p.err)));
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Kiln light maps: time against error ({res}², {threads} threads)"),
                ("sans-serif", 22),
            )
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            // Room on the right for the legend.
            .build_cartesian_2d((t0 * 0.8..t1 * 12.0).log_scale(), (e0 * 0.8..e1 * 1.25).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("bake time (s)")
            .y_desc("relative RMSE")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        let colours = [
            RGBColor(200, 60, 40),
            RGBColor(150, 60, 170),
            RGBColor(40, 110, 200),
            RGBColor(40, 150, 70),
        ];
        for (k, name) in SCENES.iter().enumerate() {
            let c = colours[k];
            for sampling in Sampling::ALL {
                let adaptive = sampling == Sampling::Adaptive;
                let mut pts: Vec<(f64, f64)> = points
                    .iter()
                    .filter(|p| p.scene == *name && p.sampling == sampling)
                    .map(|p| (p.time, p.err))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                if pts.is_empty() {
                    continue;
                }
                let label = format!("{name}, {}", sampling.name());
                let style = c.stroke_width(if adaptive { 3 } else { 2 });
                if matches!(
                    sampling,
                    Sampling::Denoised | Sampling::CacheDenoised | Sampling::CacheSparseDenoised
                ) {
                    let (dash, gap) = match sampling {
                        Sampling::Denoised => (2, 4),
                        Sampling::CacheDenoised => (5, 2),
                        _ => (10, 3),
                    };
                    chart
                        .draw_series(DashedLineSeries::new(pts.clone(), dash, gap, c.stroke_width(2)))
                        .map_err(|e| e.to_string())?
                        .label(label)
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 4, y), (x + 8, y)], c.stroke_width(2))
                        });
                    chart
                        .draw_series(pts.iter().map(|&p| Cross::new(p, 5, c.stroke_width(2))))
                        .map_err(|e| e.to_string())?;
                } else if sampling == Sampling::Cache {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))
                        .map_err(|e| e.to_string())?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
                    chart
                        .draw_series(
                            pts.iter().map(|&(t, e)| {
                                Rectangle::new([(t * 0.97, e * 0.97), (t * 1.03, e * 1.03)], c.filled())
                            }),
                        )
                        .map_err(|e| e.to_string())?;
                } else if adaptive {
                    chart
                        .draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))
                        .map_err(|e| e.to_string())?
                        .label(label)
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 10, y), (x + 20, y)], c.stroke_width(3))
                        });
                    chart
                        .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 6, c.filled())))
                        .map_err(|e| e.to_string())?;
                } else if sampling == Sampling::CacheSparse {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), c.stroke_width(1)))
                        .map_err(|e| e.to_string())?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1)));
                    chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.stroke_width(2))))
                        .map_err(|e| e.to_string())?;
                } else {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), style))
                        .map_err(|e| e.to_string())?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                    chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                        .map_err(|e| e.to_string())?;
                    // The 1/√t slope through the first fixed point.
                    let (ta, ea) = pts[0];
                    let tb = t1 * 1.2;
                    chart
                        .draw_series(LineSeries::new(
                            [(ta, ea), (tb, ea * (ta / tb).sqrt())],
                            RGBColor(150, 150, 150).stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        root.draw(&Text::new(
            "grey: 1/√t slope through each scene's first fixed-sampling point",
            (80, (h - 18) as i32),
            ("sans-serif", 13),
        ))
        .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or("plot buffer size")?;
    img.save(path).map_err(|e| e.to_string())
}
