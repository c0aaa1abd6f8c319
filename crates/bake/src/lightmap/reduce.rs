//! Reduce each atlas's texel results into its light map: statistics, the error
//! estimate, and RGBA with gutters and invalid texels dilated from valid texels
//! of their own chart ([`crate::texel::dilate`]).

use super::calibrate::Calibration;
use super::directional::{self, Directional, L1};
use super::integrate::{Culled, TexelResult};
use super::{Atlas, AtlasStats};
use crate::texel::dilate;
use crate::texel::raster::AtlasRaster;
use glam::{DVec3, Vec3};

/// The atlases and the totals over all of them.
pub struct Reduced {
    pub atlases: Vec<Atlas>,
    pub texels: u64,
    pub rays: u64,
    pub dropped_samples: u64,
    pub samples_traced: u64,
    pub culled: Culled,
    /// Texels that stopped before the sample cap, and path samples not traced.
    pub converged_texels: u64,
    pub samples_saved: u64,
    /// Estimated relative RMSE of the whole bake.
    pub estimated_rel_rmse: f64,
}

/// Sums over one atlas's texels.
#[derive(Default)]
struct Sums {
    rays: u64,
    dropped: u64,
    samples: u64,
    culled: Culled,
    converged: u64,
    err2: f64,
    /// Σ of the denoiser's squared-bias estimates.
    bias2: f64,
    ref2: f64,
}

/// Reduce every atlas; `cap` is the bake's `samples`, `calibration` what each
/// texel's noise estimate is multiplied by in the error estimate
/// ([`super::calibrate`]), `channels` the shadow mask's lights (0: no mask).
pub fn reduce(
    rasters: &[AtlasRaster],
    results: &[Vec<Option<TexelResult>>],
    (cap, calibration): (u32, &Calibration),
    mode: Directional,
    channels: usize,
) -> Reduced {
    let mut out = Reduced {
        atlases: Vec::with_capacity(rasters.len()),
        texels: 0,
        rays: 0,
        dropped_samples: 0,
        samples_traced: 0,
        culled: Culled::default(),
        converged_texels: 0,
        samples_saved: 0,
        estimated_rel_rmse: 0.0,
    };
    let (mut err_sum, mut ref_sum) = (0.0f64, 0.0f64);
    for (a, (r, res)) in rasters.iter().zip(results).enumerate() {
        let factor = |i: usize| calibration.factor(a, i) as f64;
        let (stats, sums) = atlas_stats(r, res, cap, &factor);
        out.texels += stats.covered_texels;
        out.rays += sums.rays;
        out.dropped_samples += sums.dropped;
        out.samples_traced += sums.samples;
        out.culled.merge(&sums.culled);
        out.converged_texels += sums.converged;
        out.samples_saved += (stats.covered_texels * cap as u64).saturating_sub(sums.samples);
        (err_sum, ref_sum) = (err_sum + sums.err2, ref_sum + sums.ref2);
        let (rgba, dir, shadowmask) = dilated_rgba(r, res, mode, channels);
        out.atlases.push(Atlas {
            width: r.width,
            height: r.height,
            charts: r.texels.iter().map(|t| t.map_or(u32::MAX, |t| t.chart)).collect(),
            rgba,
            dir,
            shadowmask,
            stats,
        });
    }
    out.estimated_rel_rmse = (err_sum / ref_sum.max(1e-30)).sqrt();
    out
}

impl Reduced {
    /// What the user should hear about the texels.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let invalid: u64 = self.atlases.iter().map(|a| a.stats.invalid_texels).sum();
        if invalid > 0 {
            w.push(format!(
                "{invalid} texels sample inside or behind geometry; filled from valid neighbours"
            ));
        }
        if self.dropped_samples > 0 {
            w.push(format!("{} non-finite path samples dropped", self.dropped_samples));
        }
        w
    }
}

/// One atlas's statistics and sums.
fn atlas_stats(
    r: &AtlasRaster,
    res: &[Option<TexelResult>],
    cap: u32,
    factor: &dyn Fn(usize) -> f64,
) -> (AtlasStats, Sums) {
    let mut st = AtlasStats {
        charts: r.charts,
        overlapping_texels: r.overlapping_texels as u64,
        shared_texels: r.shared_texels as u64,
        ..Default::default()
    };
    let mut sums = Sums::default();
    let mut sum = DVec3::ZERO;
    let mut max = Vec3::ZERO;
    for (i, t) in res.iter().enumerate().filter_map(|(i, t)| Some((i, t.as_ref()?))) {
        st.covered_texels += 1;
        sums.rays += t.rays;
        sums.dropped += t.dropped as u64;
        sums.samples += t.samples as u64;
        sums.culled.merge(&t.culled);
        sums.converged += (t.samples < cap) as u64;
        st.unoccluded_texels += t.unoccluded as u64;
        if t.valid {
            st.valid_texels += 1;
            sum += t.value.as_dvec3();
            max = max.max(t.value);
            sums.err2 += t.err2() as f64 * factor(i);
            sums.bias2 += t.bias2() as f64;
            sums.ref2 += t.value.as_dvec3().length_squared();
        } else {
            st.invalid_texels += 1;
        }
    }
    st.mean_samples = sums.samples as f64 / st.covered_texels.max(1) as f64;
    // The noise (as calibrated, see `calibrate`), plus the denoiser's bias.
    sums.err2 += sums.bias2;
    st.estimated_rel_rmse = (sums.err2 / sums.ref2.max(1e-30)).sqrt();
    if st.valid_texels > 0 {
        st.mean = (sum / st.valid_texels as f64).as_vec3().to_array();
    }
    st.max = max.to_array();
    (st, sums)
}

/// The images of one atlas, RGBA: each texel shows the nearest valid texel of
/// its chart (itself when valid); A = 1 on valid texels. Its `-dir` image
/// (see [`directional::image`]) and its shadow mask (`channels` > 0; unused
/// channels and texels outside every chart 255, unshadowed) are dilated the
/// same way.
#[allow(clippy::type_complexity)]
fn dilated_rgba(
    r: &AtlasRaster,
    res: &[Option<TexelResult>],
    mode: Directional,
    channels: usize,
) -> (Vec<[f32; 4]>, Option<Vec<[f32; 4]>>, Option<Vec<[u8; 4]>>) {
    let (w, h) = (r.width as usize, r.height as usize);
    let chart: Vec<Option<u32>> = r.texels.iter().map(|t| t.map(|t| t.chart)).collect();
    let valid: Vec<bool> = res.iter().map(|t| t.is_some_and(|t| t.valid)).collect();
    let src = dilate::dilate(w, h, &chart, &valid);
    let l1: Vec<Option<L1>> = res.iter().map(|t| t.as_ref().map(|t| t.l1)).collect();
    let dir = directional::image(mode, w, h, &src, &valid, &l1);
    let rgba = (0..w * h)
        .map(|i| {
            let a = if valid[i] { 1.0 } else { 0.0 };
            match src[i] {
                u32::MAX => [0.0, 0.0, 0.0, 0.0],
                j => {
                    let v = res[j as usize].as_ref().map_or(Vec3::ZERO, |t| t.value);
                    [v.x, v.y, v.z, a]
                }
            }
        })
        .collect();
    let mask = (channels > 0).then(|| {
        src.iter()
            .map(|&j| {
                let m = res
                    .get(j as usize)
                    .and_then(Option::as_ref)
                    .map_or([1.0; 4], |t| t.mask());
                std::array::from_fn(|k| {
                    if k < channels {
                        (m[k].clamp(0.0, 1.0) * 255.0).round() as u8
                    } else {
                        255
                    }
                })
            })
            .collect()
    });
    (rgba, dir, mask)
}
