//! Stage 5b: the halves' noise estimate checked against the noise texels show
//! between each other, so that an estimated error does not read the sampler's
//! faster convergence as noise.
//!
//! Each texel's error is estimated from the two parts of its samples (see
//! [`TexelResult::err2`]). For independent samples that is unbiased, but the two
//! halves of an Owen-scrambled Sobol net are negatively correlated, so on smooth,
//! low-dimensional light it reads high: 1.51–1.59× the measured error on the
//! emissive sphere (direct light), 1.17–1.24× on the furnace with the radiance
//! cache (docs/CONVENTIONS.md, "Estimated error").
//!
//! Neighbouring texels are another measure of the same noise: each texel draws
//! its own scramble, so their errors are independent, and where the light is
//! smooth they differ by their noise alone. Per interior texel i (its four
//! neighbours valid texels of its own chart) the residual against their mean,
//!
//! rᵢ = xᵢ − (x_left + x_right + x_down + x_up)/4,
//!
//! cancels the light's value and gradient, and E|rᵢ|² = σᵢ² + Σⱼσⱼ²/16 plus the
//! light's own curvature (edges, shadows, corners). So c = Σ|rᵢ|² /
//! Σ(eᵢ² + Σⱼeⱼ²/16), with e² the halves' estimates, reads the ratio of the true
//! noise² to the halves' estimate, plus that curvature. It is summed per tile
//! of [`TILE`]² texels, and each texel's noise estimate is multiplied by its
//! tile's min(1, c): lowered where the halves overstate it, never raised
//! (where a shadow edge or a corner crosses a tile its c exceeds 1 and its
//! texels keep their estimate; the other tiles are unaffected). A tile with
//! fewer than [`MIN_TILE_TEXELS`] interior texels takes the bake's min(1, c)
//! (1 below [`MIN_TEXELS`]). Measured (`kiln-bench curve`, 128², 16/64/256
//! paths), the bake's c against measured error² ÷ the halves' estimate²: sphere
//! 0.41/0.40/0.44 against 0.43/0.40/0.44; furnace 0.86/0.92/0.94 against
//! 0.86/0.95/0.95, with the cache 0.65/0.67/0.71 against 0.65/0.70/0.73; Cornell
//! box with the cache 0.71/0.67/1.00 against 0.73/0.65/0.68; the demo 1.2–32
//! (its sun's shadow edges). One ratio for the whole bake left the demo's
//! estimate as it was (1.06× with the path estimator, 1.14–1.21× with the
//! cache) and the box's at 256 paths (1.21×); per tile they read 1.03–1.04×,
//! 1.04–1.12× and 1.03×, the others within 0.5 % of the bake-wide ratio.
//!
//! Where it applies: the estimate of a bake without the denoiser (bake.json's,
//! and so `kiln check --max-error`), and adaptive sampling's allocations, which
//! then stop where the target is met instead of where the halves say so. A
//! denoised bake's estimate keeps the halves as they are: its bias term (see
//! [`super::denoise`]) misses part of the filter's blur of smooth light and
//! keeps a residue of noise where there is none, and the halves' excess happens
//! to balance the two. Calibrated (its noise term and the noise its bias term
//! subtracts, same run, 128²), the default read 2.21/1.36/0.93/0.80× the
//! measured error on the sphere at 8/16/64/256 paths and 1.85/1.56/1.45/1.53×
//! on the furnace, against 1.53/1.18/1.14/1.09× and 1.61/1.37/1.34/1.43× as
//! kept; the noise term alone calibrated, 1.27/0.82/0.74/0.73× on the sphere.
//! Light maps depend on it only through adaptive sampling; the denoiser's value
//! weights calibrated too (each texel's variance × c) measured worse, the
//! default's error 1.14–1.23× on the sphere and 1.05–1.06× on the furnace at
//! 8–256 paths, the demo and the box unchanged to 0.1 % (the halves' excess
//! makes it blur smooth light more, which there gains more than it costs). Not
//! used with `--indirect sparse`, whose interpolated light neighbouring texels
//! share (their residuals would not see its noise).

use super::integrate::TexelResult;
use crate::texel::raster::AtlasRaster;
use glam::Vec3;
use rayon::prelude::*;

/// Interior texels the bake's ratio needs before it is used: below that it
/// is left at 1 (with 1024 independent residuals its own noise is a few per
/// cent).
pub const MIN_TEXELS: u64 = 1024;
/// Side of the square tiles of an atlas that each take a ratio of their own,
/// texels: a shadow edge or a corner raises only its own tile's.
pub const TILE: usize = 32;
/// Interior texels a tile needs for a ratio of its own (its relative noise
/// about 9 %); tiles with fewer take the bake's factor. Where the halves are
/// honest (c = 1), min(1, c) of that noise reads about 3.6 % low in noise², so
/// under 2 % in the estimate (the box with the cache at 256², 256 paths: 0.97×
/// per tile against 1.01× for one ratio over the bake).
pub const MIN_TILE_TEXELS: u64 = 256;

/// The ratios found over a bake (bake.json `stats.noise_calibration`).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct NoiseCalibration {
    /// Interior texels the sums ran over.
    pub texels: u64,
    /// c = Σ|rᵢ|² / Σ(eᵢ² + Σⱼeⱼ²/16) over the bake (see the module docs).
    pub ratio: f64,
    /// Tiles ([`TILE`]² texels) with a factor of their own.
    #[serde(default)]
    pub tiles: u64,
    /// What the estimate's noise² was multiplied by, over the bake: each
    /// texel's factor weighted by its noise² (1 where not applied).
    pub factor: f64,
}

/// A bake's calibration: its stats and each texel's factor (by tile).
pub struct Calibration {
    pub stats: NoiseCalibration,
    /// Per atlas, the factor of each tile, row by row; empty where not applied.
    tiles: Vec<Vec<f32>>,
    /// Per atlas, its width in texels and its tiles per row.
    sizes: Vec<(usize, usize)>,
}

impl Calibration {
    /// No calibration: every factor 1.
    pub fn none() -> Calibration {
        Calibration {
            stats: NoiseCalibration {
                factor: 1.0,
                ratio: 1.0,
                ..Default::default()
            },
            tiles: Vec::new(),
            sizes: Vec::new(),
        }
    }

    /// The factor of texel `i` (row-major) of atlas `atlas`.
    pub fn factor(&self, atlas: usize, i: usize) -> f32 {
        match self.tiles.get(atlas).filter(|t| !t.is_empty()) {
            Some(t) => {
                let (w, cols) = self.sizes[atlas];
                t[(i / w) / TILE * cols + (i % w) / TILE]
            }
            None => 1.0,
        }
    }
}

/// Sums over one tile: Σ|rᵢ|², Σ(eᵢ² + Σⱼeⱼ²/16) and the count over its
/// interior texels, and Σeᵢ² over all its valid texels.
#[derive(Clone, Copy, Default)]
struct TileSums {
    residual2: f64,
    halves2: f64,
    interior: u64,
    err2: f64,
}

/// The bake's noise calibration over every atlas's valid interior texels;
/// `apply` false leaves every factor at 1 (a denoised bake: see the module
/// docs). Each tile of [`TILE`]² texels with at least [`MIN_TILE_TEXELS`]
/// interior texels takes min(1, c) of its own; the others take the bake's.
/// Rows of tiles are summed in parallel, each in texel order: deterministic on
/// any thread count.
pub fn calibrate(rasters: &[AtlasRaster], results: &[Vec<Option<TexelResult>>], apply: bool) -> Calibration {
    let sums: Vec<Vec<TileSums>> = rasters.iter().zip(results).map(|(r, res)| tile_sums(r, res)).collect();
    let total = sums.iter().flatten().fold(TileSums::default(), |a, t| TileSums {
        residual2: a.residual2 + t.residual2,
        halves2: a.halves2 + t.halves2,
        interior: a.interior + t.interior,
        err2: a.err2 + t.err2,
    });
    let ratio = if total.halves2 > 0.0 {
        total.residual2 / total.halves2
    } else {
        1.0
    };
    let bake_factor = if total.interior >= MIN_TEXELS && ratio.is_finite() {
        ratio.min(1.0)
    } else {
        1.0
    };
    let mut stats = NoiseCalibration {
        texels: total.interior,
        ratio,
        tiles: 0,
        factor: 1.0,
    };
    if !apply {
        return Calibration {
            stats,
            ..Calibration::none()
        };
    }
    let (mut weighted, mut tiles) = (0.0f64, 0u64);
    let factors: Vec<Vec<f32>> = sums
        .iter()
        .map(|atlas| {
            atlas
                .iter()
                .map(|t| {
                    let own = t.interior >= MIN_TILE_TEXELS && t.halves2 > 0.0;
                    let f = if own {
                        (t.residual2 / t.halves2).min(1.0)
                    } else {
                        bake_factor
                    };
                    tiles += own as u64;
                    weighted += f * t.err2;
                    f as f32
                })
                .collect()
        })
        .collect();
    stats.tiles = tiles;
    stats.factor = if total.err2 > 0.0 { weighted / total.err2 } else { 1.0 };
    Calibration {
        stats,
        tiles: factors,
        sizes: rasters
            .iter()
            .map(|r| (r.width as usize, (r.width as usize).div_ceil(TILE)))
            .collect(),
    }
}

/// One atlas's sums per tile, row by row.
fn tile_sums(raster: &AtlasRaster, res: &[Option<TexelResult>]) -> Vec<TileSums> {
    let (w, h) = (raster.width as usize, raster.height as usize);
    let cols = w.div_ceil(TILE);
    let valid = |i: usize, chart: u32| {
        let ts = raster.texels[i].as_ref()?;
        let r = res[i].as_ref()?;
        (ts.chart == chart && r.valid).then_some(r)
    };
    let rows: Vec<Vec<TileSums>> = (0..h.div_ceil(TILE))
        .into_par_iter()
        .map(|ty| {
            let mut row = vec![TileSums::default(); cols];
            for y in ty * TILE..((ty + 1) * TILE).min(h) {
                for x in 0..w {
                    let i = y * w + x;
                    let Some(chart) = raster.texels[i].as_ref().map(|t| t.chart) else {
                        continue;
                    };
                    let Some(c) = valid(i, chart) else { continue };
                    let t = &mut row[x / TILE];
                    t.err2 += c.err2() as f64;
                    if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                        continue;
                    }
                    let (Some(l), Some(r), Some(d), Some(u)) = (
                        valid(i - 1, chart),
                        valid(i + 1, chart),
                        valid(i - w, chart),
                        valid(i + w, chart),
                    ) else {
                        continue;
                    };
                    let nb = [l, r, d, u];
                    let mean = nb.iter().map(|t| t.value).sum::<Vec3>() * 0.25;
                    t.residual2 += (c.value - mean).length_squared() as f64;
                    t.halves2 += c.err2() as f64 + nb.iter().map(|t| t.err2() as f64).sum::<f64>() / 16.0;
                    t.interior += 1;
                }
            }
            row
        })
        .collect();
    rows.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texel::raster::TexelSample;

    /// A hash in [−1, 1) (no RNG dependency; deterministic).
    fn noise(i: u64) -> f32 {
        let mut z = i.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }

    /// A `w`×`h` atlas of one chart, each texel's light `signal(x, y)` plus
    /// independent noise; each texel's checkpoint mean is set so that its
    /// halves' estimate is `overstate` × its true noise².
    fn atlas(
        w: u32,
        h: u32,
        signal: impl Fn(u32, u32) -> f32,
        overstate: f32,
    ) -> (AtlasRaster, Vec<Option<TexelResult>>) {
        let raster = AtlasRaster {
            width: w,
            height: h,
            texels: (0..w * h).map(|_| Some(TexelSample::synthetic(0, 0, 1.0))).collect(),
            charts: 1,
            overlapping_texels: 0,
            shared_texels: 0,
            triangles: Vec::new(),
        };
        // Uniform noise of amplitude a has variance a²/3; the halves' estimate
        // is |value − half|² (checkpoint at half the samples).
        let a = 0.1f32;
        let sigma = a / 3f32.sqrt();
        let results = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let value = signal(x, y) + a * noise(i as u64);
                // |value − half| = √overstate · σ in each channel: err2 = 3·overstate·σ².
                let half = value - overstate.sqrt() * sigma * if noise(i as u64 | 1 << 32) < 0.0 { -1.0 } else { 1.0 };
                Some(TexelResult::synthetic(
                    Vec3::splat(value),
                    Vec3::splat(half),
                    64,
                    Vec3::ZERO,
                    Vec3::Z,
                    true,
                ))
            })
            .collect();
        (raster, results)
    }

    #[test]
    fn an_overstated_noise_estimate_on_smooth_light_is_scaled_to_the_noise() {
        // A linear gradient (which the residual cancels) under noise whose
        // halves' estimate reads 2.5× the true noise²: the bake's ratio
        // recovers 1/2.5 to within 5 % (the sums' own noise over 62² texels:
        // ±2 %), and so does each of its four tiles to within 15 % (±6 %).
        let (raster, results) = atlas(64, 64, |x, y| 1.0 + 0.01 * x as f32 + 0.005 * y as f32, 2.5);
        let c = calibrate(&[raster], &[results], true);
        assert_eq!((c.stats.texels, c.stats.tiles), (62 * 62, 4));
        assert!(
            (c.stats.ratio - 0.4).abs() < 0.02 && (c.stats.factor - 0.4).abs() < 0.02,
            "{:?}",
            c.stats
        );
        for i in [0, 63, 64 * 63, 64 * 64 - 1] {
            assert!((c.factor(0, i) - 0.4).abs() < 0.06, "texel {i}: {}", c.factor(0, i));
        }
        // Not applied (a denoised bake): the ratio is recorded, every factor 1.
        let (raster, results) = atlas(64, 64, |_, _| 1.0, 2.5);
        let c = calibrate(&[raster], &[results], false);
        assert!((c.stats.ratio - 0.4).abs() < 0.02 && c.stats.factor == 1.0 && c.factor(0, 0) == 1.0);
    }

    #[test]
    fn an_honest_estimate_and_edges_in_the_light_change_nothing() {
        // Halves that read the true noise: c ≈ 1 (its noise ±2 %), the factor
        // at most 1.
        let (raster, results) = atlas(64, 64, |_, _| 1.0, 1.0);
        let c = calibrate(&[raster], &[results], true);
        assert!(
            (c.stats.ratio - 1.0).abs() < 0.05 && c.stats.factor > 0.9,
            "{:?}",
            c.stats
        );
        // Shadow edges every 8 columns of the left half add their steps to the
        // residuals: with the halves overstating 2.5×, the left tiles' c
        // exceeds 1 and their estimate stays; the smooth right tiles still get
        // theirs (0.4).
        let (raster, results) = atlas(64, 64, |x, _| if x < 32 && x % 8 < 4 { 1.0 } else { 0.2 }, 2.5);
        let c = calibrate(&[raster], &[results], true);
        for y in [0, 63] {
            assert_eq!(c.factor(0, y * 64 + 5), 1.0);
            assert!(
                (c.factor(0, y * 64 + 40) - 0.4).abs() < 0.06,
                "{}",
                c.factor(0, y * 64 + 40)
            );
        }
    }

    #[test]
    fn texels_at_chart_edges_and_small_atlases_are_left_out() {
        // Two charts side by side: the columns beside the boundary have a
        // neighbour of the other chart and are not interior.
        let (mut raster, results) = atlas(64, 64, |_, _| 1.0, 2.5);
        for (i, t) in raster.texels.iter_mut().enumerate() {
            if i % 64 >= 32 {
                *t = Some(TexelSample::synthetic(0, 1, 1.0));
            }
        }
        let c = calibrate(&[raster], &[results], true);
        assert_eq!(c.stats.texels, 60 * 62);
        // Fewer than MIN_TEXELS interior texels in the bake and MIN_TILE_TEXELS
        // in its tile: every factor stays 1.
        let (raster, results) = atlas(16, 16, |_, _| 1.0, 2.5);
        let c = calibrate(&[raster], &[results], true);
        assert!(
            c.stats.texels == 14 * 14 && c.stats.tiles == 0 && c.stats.factor == 1.0,
            "{:?}",
            c.stats
        );
        assert_eq!(c.factor(0, 17), 1.0);
    }
}
