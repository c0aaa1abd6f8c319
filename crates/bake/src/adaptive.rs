//! Adaptive sampling: how many paths each texel gets for a target error.
//!
//! The bake's relative RMSE is √(Σᵢ σᵢ²/nᵢ) / √(Σᵢ |Eᵢ|²) for texel standard
//! deviations σᵢ (of one path's estimate) and sample counts nᵢ. For a given total
//! of paths it is smallest when nᵢ ∝ σᵢ — Neyman's optimal allocation (J. Neyman
//! 1934, "On the two different aspects of the representative method", §5, as used
//! for stratified Monte Carlo) — and it equals a target E when nᵢ = c·σᵢ with
//! c = Σσ / (E²·Σ|E|²).
//!
//! Every texel first traces `min_samples` paths. σᵢ is estimated from them and,
//! because 32 samples of a texel that sees a light only now and then can all miss
//! it, taken as the larger of the texel's own σ̂ and the mean σ̂ of its 5×5
//! neighbourhood within the same chart (lighting, and so σ, varies smoothly across
//! a chart). Each texel then continues to nᵢ = c·σ̃ᵢ rounded up to a multiple of
//! `min_samples`, capped by `samples`. Smooth, evenly lit texels stop early; noisy
//! ones go on to the cap. The estimate σ̂/√n over-estimates the error of the
//! Owen-scrambled Sobol sampler (its error falls faster than 1/√n), so the
//! reported error is conservative.

use crate::integrate::TexelResult;
use crate::raster::AtlasRaster;

/// Paths for each texel of every atlas after the first pass (`first[a][i]`, None
/// for uncovered texels), for relative RMSE `target`, between `min_samples` and
/// `cap`. Deterministic: sums run in texel order.
pub fn allocate(
    rasters: &[AtlasRaster],
    first: &[Vec<Option<TexelResult>>],
    target: f32,
    min_samples: u32,
    cap: u32,
) -> Vec<Vec<u32>> {
    const R: i64 = 2;
    let smoothed: Vec<Vec<f32>> = rasters
        .iter()
        .zip(first)
        .map(|(r, res)| {
            let (w, h) = (r.width as i64, r.height as i64);
            (0..w * h)
                .map(|i| {
                    let (Some(t), Some(ts)) = (res[i as usize], r.texels[i as usize]) else {
                        return 0.0;
                    };
                    let (x, y) = (i % w, i / w);
                    let (mut sum, mut n) = (0.0f32, 0u32);
                    for yy in (y - R).max(0)..=(y + R).min(h - 1) {
                        for xx in (x - R).max(0)..=(x + R).min(w - 1) {
                            let j = (yy * w + xx) as usize;
                            if let (Some(u), Some(us)) = (res[j], r.texels[j]) {
                                if us.chart == ts.chart {
                                    sum += u.std_dev();
                                    n += 1;
                                }
                            }
                        }
                    }
                    t.std_dev().max(sum / n.max(1) as f32)
                })
                .collect()
        })
        .collect();
    let (mut sigma, mut e2) = (0.0f64, 0.0f64);
    for (res, sm) in first.iter().zip(&smoothed) {
        for (t, s) in res.iter().zip(sm) {
            if let Some(t) = t.filter(|t| t.valid) {
                sigma += *s as f64;
                e2 += t.value.as_dvec3().length_squared();
            }
        }
    }
    let c = if e2 > 0.0 {
        sigma / (target as f64 * target as f64 * e2)
    } else {
        0.0
    };
    let step = min_samples.max(1) as f64;
    smoothed
        .iter()
        .map(|sm| {
            sm.iter()
                .map(|&s| {
                    let n = ((c * s as f64) / step).ceil() * step;
                    n.clamp(min_samples as f64, cap as f64) as u32
                })
                .collect()
        })
        .collect()
}
