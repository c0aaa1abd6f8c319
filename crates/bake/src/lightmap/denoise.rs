//! Denoising: an edge-avoiding à-trous wavelet filter in light-map space
//! (Dammertz, Sewtz, Hanika, Lensch, "Edge-Avoiding À-Trous Wavelet Transform for
//! fast Global Illumination Filtering", HPG 2010; with the per-texel noise-scaled
//! colour weight of Schied et al., "Spatiotemporal Variance-Guided Filtering",
//! HPG 2017).
//!
//! Five passes of the 5×5 B3-spline kernel with taps 1, 2, 4, 8 and 16 texels
//! apart. A neighbour contributes only if it is a valid texel of the same chart
//! (so nothing is pulled across a chart border, a gutter or from texels inside
//! geometry), weighted by how alike the two texels are:
//! - normal: max(0, nᵢ·nⱼ)^128;
//! - position: exp(−|pᵢ − pⱼ|² / (4·step·sᵢ)²), sᵢ the texel's world size, so UV
//!   neighbours that are far apart on the surface do not mix;
//! - value: exp(−|Eᵢ − Eⱼ| / (4·σᵢ + ε)), σᵢ the texel's estimated noise
//!   (√err2, averaged over its 3×3 chart neighbours and carried through the passes
//!   as Σw²σ²/(Σw)²): differences the noise cannot explain — a shadow edge, a
//!   change of colour — stop the filter.
//!
//! The error estimate stays that of the traced texels: the checkpoint mean moves
//! with the value, so |I_n − I_{n/2}| is unchanged. Filtering the checkpoint with
//! the same weights would measure only the noise left after filtering and miss the
//! filter's bias (on the demo it read 0.46× the measured error); the traced
//! estimate was above the measured denoised error in every `kiln-bench curve`
//! case, so `kiln check --max-error` stays conservative. Every texel's result
//! depends only on its neighbours' inputs, so the filter is deterministic on any
//! thread count.

use super::integrate::TexelResult;
use crate::texel::raster::AtlasRaster;
use glam::Vec3;
use rayon::prelude::*;

/// À-trous passes: taps 1, 2, 4, 8, 16 texels apart (a 125-texel-wide footprint).
const PASSES: u32 = 5;
/// B3-spline weights of the 5-tap kernel.
const KERNEL: [f32; 5] = [1.0 / 16.0, 1.0 / 4.0, 3.0 / 8.0, 1.0 / 4.0, 1.0 / 16.0];
const SIGMA_NORMAL: i32 = 128;
const SIGMA_VALUE: f32 = 4.0;
const SIGMA_POSITION: f32 = 4.0;

/// What the filter reads of one valid texel.
#[derive(Clone, Copy)]
struct Guide {
    chart: u32,
    p: Vec3,
    n: Vec3,
    size: f32,
}

/// One texel's filtered state between passes.
#[derive(Clone, Copy)]
struct State {
    value: Vec3,
    var: f32,
}

/// Denoise one atlas's texel results in place (valid texels only).
pub fn denoise(raster: &AtlasRaster, results: &mut [Option<TexelResult>]) {
    let (w, h) = (raster.width as usize, raster.height as usize);
    let guides: Vec<Option<Guide>> = results
        .iter()
        .zip(&raster.texels)
        .map(|(r, ts)| {
            let (r, ts) = (r.as_ref()?, ts.as_ref()?);
            r.valid.then(|| {
                let (p, n) = r.point();
                Guide {
                    chart: ts.chart,
                    p,
                    n,
                    size: ts.texel_size,
                }
            })
        })
        .collect();
    let raw: Vec<Option<State>> = results
        .iter()
        .map(|r| {
            r.as_ref().filter(|r| r.valid).map(|r| State {
                value: r.value,
                var: r.err2(),
            })
        })
        .collect();
    let mut state = smooth_variance(w, h, &guides, &raw);
    for pass in 0..PASSES {
        state = atrous_pass(w, h, 1 << pass, &guides, &state);
    }
    for (r, s) in results.iter_mut().zip(&state) {
        if let (Some(r), Some(s)) = (r.as_mut(), s) {
            r.set_filtered(s.value);
        }
    }
}

/// Each texel's noise variance as the mean over its 3×3 neighbours of the same chart.
fn smooth_variance(w: usize, h: usize, guides: &[Option<Guide>], raw: &[Option<State>]) -> Vec<Option<State>> {
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (g, s) = (guides[i]?, raw[i]?);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let (mut sum, mut n) = (0.0f32, 0u32);
            for yy in (y - 1).max(0)..=(y + 1).min(h as i64 - 1) {
                for xx in (x - 1).max(0)..=(x + 1).min(w as i64 - 1) {
                    let j = yy as usize * w + xx as usize;
                    if let (Some(gj), Some(sj)) = (guides[j], raw[j]) {
                        if gj.chart == g.chart {
                            sum += sj.var;
                            n += 1;
                        }
                    }
                }
            }
            Some(State {
                var: sum / n.max(1) as f32,
                ..s
            })
        })
        .collect()
}

/// One à-trous pass with taps `step` texels apart.
fn atrous_pass(w: usize, h: usize, step: i64, guides: &[Option<Guide>], state: &[Option<State>]) -> Vec<Option<State>> {
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (gi, si) = (guides[i]?, state[i]?);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let sigma = SIGMA_VALUE * si.var.max(0.0).sqrt() + 1e-6 * si.value.max_element().max(1e-12);
            let sp2 = (SIGMA_POSITION * step as f32 * gi.size).powi(2);
            let (mut value, mut var, mut wsum) = (Vec3::ZERO, 0.0f32, 0.0f32);
            for (ky, hy) in KERNEL.iter().enumerate() {
                let yy = y + (ky as i64 - 2) * step;
                if yy < 0 || yy >= h as i64 {
                    continue;
                }
                for (kx, hx) in KERNEL.iter().enumerate() {
                    let xx = x + (kx as i64 - 2) * step;
                    if xx < 0 || xx >= w as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    let (Some(gj), Some(sj)) = (guides[j], state[j]) else {
                        continue;
                    };
                    if gj.chart != gi.chart {
                        continue;
                    }
                    let wn = gi.n.dot(gj.n).max(0.0).powi(SIGMA_NORMAL);
                    let wp = (-(gi.p - gj.p).length_squared() / sp2).exp();
                    let wv = (-(si.value - sj.value).length() / sigma).exp();
                    let wt = hx * hy * wn * wp * wv;
                    value += sj.value * wt;
                    var += sj.var * wt * wt;
                    wsum += wt;
                }
            }
            // The centre tap always contributes (weight 9/64 · 1 · 1 · 1 > 0).
            Some(State {
                value: value / wsum,
                var: var / (wsum * wsum),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texel::raster::TexelSample;
    use crate::trace::sample::mix64;

    /// A 32×16 atlas: chart 0 in columns 0–15, chart 1 in 16–31 (touching, as
    /// charts two texels apart do after dilation), texels 0.1 world units wide on a
    /// plane facing +Y; values `v(chart)` plus ±30 % hash noise, `invalid` texels
    /// marked invalid.
    fn atlas(v: [f32; 2], invalid: &[usize]) -> (AtlasRaster, Vec<Option<TexelResult>>) {
        let (w, h) = (32u32, 16u32);
        let mut texels = Vec::new();
        let mut results = Vec::new();
        for i in 0..(w * h) as usize {
            let (x, y) = (i % w as usize, i / w as usize);
            let chart = (x >= 16) as u32;
            texels.push(Some(TexelSample::synthetic(0, chart, 0.1)));
            let noise = |k: u64| (mix64(i as u64 * 2 + k) >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            let value = Vec3::splat(v[chart as usize] * (1.0 + 0.6 * noise(0)));
            let half = Vec3::splat(v[chart as usize] * (1.0 + 0.6 * noise(1)));
            let p = Vec3::new(x as f32 * 0.1, 0.0, y as f32 * 0.1);
            results.push(Some(TexelResult::synthetic(
                value,
                half,
                64,
                p,
                Vec3::Y,
                !invalid.contains(&i),
            )));
        }
        let raster = AtlasRaster {
            width: w,
            height: h,
            texels,
            charts: 2,
            overlapping_texels: 0,
            shared_texels: 0,
        };
        (raster, results)
    }

    fn denoised(v: [f32; 2], invalid: &[usize]) -> Vec<Vec3> {
        let (raster, mut results) = atlas(v, invalid);
        denoise(&raster, &mut results);
        results.iter().map(|r| r.unwrap().value).collect()
    }

    #[test]
    fn charts_never_exchange_light() {
        // Chart 1 at 1.3 (inside chart 0's noise) and at 1000: chart 0's denoised
        // texels must be bit-identical, so no weight ever crossed the border.
        let (a, b) = (denoised([1.0, 1.3], &[]), denoised([1.0, 1000.0], &[]));
        for i in (0..a.len()).filter(|i| i % 32 < 16) {
            assert_eq!(a[i], b[i], "texel {i} of chart 0 depends on chart 1");
        }
        // And the filter did work: chart 0's spread shrank well below its ±30 % noise.
        let spread = a.iter().take(16).fold(0.0f32, |m, v| m.max((v.x - 1.0).abs()));
        assert!(spread < 0.2, "chart 0 still spread by {spread}");
    }

    #[test]
    fn invalid_texels_do_not_pull_their_neighbours() {
        // A block of invalid texels inside chart 0 holding 10× the light: the valid
        // texels around it come out bit-identical to a bake where the block is 1×.
        let block: Vec<usize> = (4..8).flat_map(|y| (4..8).map(move |x| y * 32 + x)).collect();
        let (raster, mut hot) = atlas([1.0, 1.0], &block);
        for &i in &block {
            let r = hot[i].as_mut().unwrap();
            r.set_filtered(r.value * 10.0);
        }
        denoise(&raster, &mut hot);
        let cold = denoised([1.0, 1.0], &block);
        for i in (0..cold.len()).filter(|i| !block.contains(i)) {
            assert_eq!(
                hot[i].unwrap().value,
                cold[i],
                "valid texel {i} moved towards invalid ones"
            );
        }
    }

    #[test]
    fn the_error_estimate_stays_the_traced_one() {
        let (raster, mut results) = atlas([1.0, 2.0], &[]);
        let before: Vec<f32> = results.iter().map(|r| r.unwrap().err2()).collect();
        denoise(&raster, &mut results);
        // Equal up to the rounding of moving the checkpoint: |I − I½| ≈ 0.3 from
        // values near 1, a few ulps of 1 each, so 1e-4 relative on its square.
        for (b, r) in before.iter().zip(&results) {
            assert!(
                (r.unwrap().err2() - b).abs() <= 1e-4 * b.max(1e-6),
                "{b} vs {}",
                r.unwrap().err2()
            );
        }
    }
}
