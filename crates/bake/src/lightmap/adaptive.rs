//! Adaptive sampling: how many paths each texel gets for a target error.
//!
//! The bake's relative RMSE is √(Σᵢ σᵢ²/nᵢ) / √(Σᵢ |Eᵢ|²) for texel standard
//! deviations σᵢ (of one path's estimate) and sample counts nᵢ. For a given total
//! of paths it is smallest when nᵢ ∝ σᵢ — Neyman's optimal allocation (J. Neyman
//! 1934, "On the two different aspects of the representative method", §5, the
//! rule of stratified Monte Carlo) — and it equals a target E when nᵢ = c·σᵢ with
//! c = Σσ / (E²·Σ|E|²).
//!
//! σᵢ is not known, and for the Owen-scrambled Sobol sampler the error falls faster
//! than σ/√n on smoothly lit texels, so Kiln works with an effective σᵢ = eᵢ·√nᵢ
//! from each texel's error estimate eᵢ = |I_n − I_{n/2}| (see
//! [`TexelResult::err2`]), which sees that
//! convergence. One such difference is noisy, so eᵢ² is averaged over the texel's
//! 9×9 neighbourhood within its chart (lighting, and with it the error, varies
//! smoothly across a chart; Dammertz et al. 2010, "A Hierarchical Automatic
//! Stopping Condition for Monte Carlo Global Illumination", and Cycles' adaptive
//! sampling filter the error over a window the same way). Where the halves
//! overstate it (smooth, low-dimensional light), each round multiplies eᵢ² by
//! its tile's [`calibrate`] factor, so such texels get fewer paths.
//!
//! Sampling runs in rounds: every texel traces `min_samples` paths; then, with c
//! re-estimated each round, every texel below c·σᵢ grows towards it — in steps of
//! `min_samples`, at most doubling per round, up to the cap — until none is below.
//! Evenly lit texels stop after `min_samples`. Rounds and allocations depend only
//! on the texels' own sample sequences, summed in texel order, so the result is
//! deterministic on any thread count.

use super::LightmapSettings;
use super::calibrate;
use super::integrate::{Context, TexelResult};
use super::shard::Scope;
use crate::texel::driver::{self, Progress};
use crate::texel::raster::AtlasRaster;
use rayon::prelude::*;

/// Texel results per atlas, in texel order.
type Results = Vec<Vec<Option<TexelResult>>>;

/// Sample the texels of `rasters` adaptively towards `target` (see the module
/// docs): `min_samples` everywhere (with a checkpoint halfway), then rounds. A
/// shard traces its own texels' pilot and stops there (the rounds weigh every
/// texel of the bake); a merge runs the rounds from the shards' pilots.
pub fn sample(
    ctx: &Context,
    rasters: &[AtlasRaster],
    settings: &LightmapSettings,
    target: f32,
    scope: Scope,
    progress: &dyn Progress,
) -> Results {
    let pilot = match scope {
        Scope::Refine(pilot) => pilot,
        Scope::Shard(..) => return self::pilot(ctx, rasters, settings, &scope, progress),
        Scope::All => self::pilot(ctx, rasters, settings, &scope, progress),
    };
    refine(ctx, rasters, settings, target, pilot, progress)
}

/// `min_samples` paths in every texel `scope` owns, with a checkpoint halfway.
fn pilot(
    ctx: &Context,
    rasters: &[AtlasRaster],
    settings: &LightmapSettings,
    scope: &Scope,
    progress: &dyn Progress,
) -> Results {
    let min_samples = settings.min_samples.clamp(2, settings.samples);
    driver::run(rasters, "sampling", scope.total(rasters), progress, |at| {
        let ts = rasters[at.atlas as usize].texels[at.index].filter(|_| scope.owns(at))?;
        Some(ctx.bake_halves(ctx.start_texel(&ts), at.atlas, at.x, at.y, min_samples))
    })
}

/// The rounds after the pilot `res`, until no texel is below its allocation.
fn refine(
    ctx: &Context,
    rasters: &[AtlasRaster],
    settings: &LightmapSettings,
    target: f32,
    mut res: Results,
    progress: &dyn Progress,
) -> Results {
    let (min_samples, cap) = (settings.min_samples.clamp(2, settings.samples), settings.samples);
    let total = driver::covered_texels(rasters);
    let step = min_samples as f64;
    loop {
        // The halves' estimates as calibrated against the noise between texels
        // (see `calibrate`), each by its tile's factor.
        let mut e2 = smoothed_err2(rasters, &res);
        let cal = calibrate::calibrate(rasters, &res, true);
        for (a, e2) in e2.iter_mut().enumerate() {
            for (i, e) in e2.iter_mut().enumerate() {
                *e *= cal.factor(a, i);
            }
        }
        let c = samples_per_sigma(&res, &e2, target);
        // Each texel's allocation c·σᵢ, in whole steps of min_samples, at most
        // doubling per round and never above the cap.
        let wanted = |a: usize, i: usize| -> Option<u32> {
            let r = res[a][i]?;
            let n = (c * (e2[a][i] as f64 * r.samples as f64).sqrt() / step).ceil() * step;
            let n = (n.min(cap as f64) as u32).min(2 * r.samples.max(1)).min(cap);
            (n > r.samples).then_some(n)
        };
        if !(0..res.len()).any(|a| (0..res[a].len()).any(|i| wanted(a, i).is_some())) {
            return res;
        }
        let next = driver::run(rasters, "refining", total, progress, |at| {
            let (a, i) = (at.atlas as usize, at.index);
            let mut r = res[a][i]?;
            if let Some(n) = wanted(a, i) {
                r.checkpoint();
                ctx.trace_texel(&mut r, at.atlas, at.x, at.y, n);
            }
            Some(r)
        });
        res = next;
    }
}

/// Neyman's c: paths per unit of a texel's standard deviation σᵢ = eᵢ·√nᵢ such
/// that nᵢ = c·σᵢ meets `target`: c = Σσ / (E²·Σ|E|²), over valid texels.
pub fn samples_per_sigma(results: &[Vec<Option<TexelResult>>], e2: &[Vec<f32>], target: f32) -> f64 {
    let (mut sigma, mut r2) = (0.0f64, 0.0f64);
    for (res, e2) in results.iter().zip(e2) {
        for (t, e2) in res.iter().zip(e2) {
            if let Some(t) = t.filter(|t| t.valid) {
                sigma += (*e2 as f64 * t.samples as f64).sqrt();
                r2 += t.value.as_dvec3().length_squared();
            }
        }
    }
    if r2 > 0.0 {
        sigma / (target as f64 * target as f64 * r2)
    } else {
        0.0
    }
}

/// Squared error estimate of each texel, as the mean of `err2` over its 9×9
/// neighbourhood within the same chart.
pub fn smoothed_err2(rasters: &[AtlasRaster], results: &[Vec<Option<TexelResult>>]) -> Vec<Vec<f32>> {
    const R: i64 = 4;
    rasters
        .iter()
        .zip(results)
        .map(|(r, res)| {
            let (w, h) = (r.width as i64, r.height as i64);
            (0..(w * h) as usize)
                .into_par_iter()
                .with_max_len(w.max(1) as usize)
                .map(|i| {
                    let i = i as i64;
                    let Some(ts) = r.texels[i as usize] else {
                        return 0.0;
                    };
                    let (x, y) = (i % w, i / w);
                    let (mut sum, mut n) = (0.0f32, 0u32);
                    for yy in (y - R).max(0)..=(y + R).min(h - 1) {
                        for xx in (x - R).max(0)..=(x + R).min(w - 1) {
                            let j = (yy * w + xx) as usize;
                            if let (Some(u), Some(us)) = (res[j], r.texels[j])
                                && us.chart == ts.chart
                            {
                                sum += u.err2();
                                n += 1;
                            }
                        }
                    }
                    sum / n.max(1) as f32
                })
                .collect()
        })
        .collect()
}
