//! Denoising: an edge-avoiding à-trous wavelet filter in light-map space
//! (Dammertz, Sewtz, Hanika, Lensch, "Edge-Avoiding À-Trous Wavelet Transform for
//! fast Global Illumination Filtering", HPG 2010; with the per-texel noise-scaled
//! colour weight of Schied et al., "Spatiotemporal Variance-Guided Filtering",
//! HPG 2017).
//!
//! Three passes of the 5×5 B3-spline kernel with taps 1, 2 and 4 texels apart
//! (`PASSES`, where the measurements are). A neighbour contributes only if it
//! is a valid texel of the same region — the same chart, on the same side of
//! every wall ([`super::links`]) — so nothing is pulled across a chart border,
//! a gutter, a thin wall, or from texels inside geometry; it is weighted by how
//! alike the two texels are:
//! - normal: max(0, nᵢ·nⱼ)^128;
//! - position: exp(−|pᵢ − pⱼ|² / (4·step·sᵢ)²), sᵢ the texel's world size, so UV
//!   neighbours that are far apart on the surface do not mix;
//! - value: exp(−|Eᵢ − Eⱼ| / (3.4·√(σᵢ² + σⱼ²) + ε)), σ a texel's estimated
//!   noise (√err2, averaged over its 3×3 chart neighbours and carried through the
//!   passes as Σw²σ²/(Σw)²), so the scale is that difference's noise: differences
//!   the noise cannot explain — a shadow edge, a change of colour — stop the
//!   filter ([`SIGMA_VALUE`]).
//!
//! The kernel keeps to a symmetric support where it can ([`SYMMETRIC_SHARE`]),
//! so that a chart's edge does not make it one-sided.
//!
//! The error estimate (Cycles' and OIDN's "half buffers", here with a bias term):
//! the two parts of each texel's samples, before and after its checkpoint, are
//! independent estimates of its value; each is filtered on its own (its own noise
//! steers its own weights, as the full buffer's does), and the difference of the
//! two filtered parts, scaled as for the traced halves, estimates the filtered
//! value's noise — correlation between neighbouring texels and the value weights'
//! dependence on the noise included, which filtering the checkpoint with the full
//! buffer's weights misses (that read 0.46× the measured error on the demo). The
//! filter's bias is common to both parts, so it is estimated apart: per block of
//! [`BLOCK`]² texels of a chart, the filter's change summed over the block is bias
//! plus noise, the parts give that noise, and what is left estimates bias²,
//! summed over a group of [`GROUP`]² blocks and held at 0 or above (see
//! [`denoise`]). Every texel's result depends only on its neighbours' inputs, so
//! the filter is deterministic on any thread count.

use super::directional::L1;
use super::integrate::TexelResult;
use super::links::NO_REGION;
use crate::texel::raster::AtlasRaster;
use glam::{Vec3, Vec4};
use rayon::prelude::*;

/// À-trous passes: taps 1, 2 and 4 texels apart (a 29-texel-wide footprint).
/// The filter's error at low path counts is half bias (two seeds on the demo
/// at 16 paths: bias² 45 % of the squared error), the blur of indirect light's
/// contact shadows and corners, which passes 8 and 16 texels wide spread
/// furthest. Measured (`kiln-bench curve`, 256², 8/16/32/64 paths, one run),
/// relative RMSE with 5 / 4 / 3 / 2 passes: demo 4.16/3.22/2.48/1.63 %,
/// 4.06/3.15/2.43/–, 3.95/3.01/2.31/1.53 %, 4.28/3.08/2.28/1.47 %; Cornell box
/// 2.93/2.30/1.83/1.30 %, 2.84/2.24/1.79/–, 2.74/2.13/1.72/1.22 %,
/// 3.06/2.21/1.70/1.15 %. Three is best at the budgets the default's error
/// targets (3 % at 8–16 paths), lower in mean bias (demo at 8 paths −0.94 %
/// against −1.06 %), and 40 % cheaper than five.
const PASSES: u32 = 3;
/// B3-spline weights of the 5-tap kernel.
const KERNEL: [f32; 5] = [1.0 / 16.0, 1.0 / 4.0, 3.0 / 8.0, 1.0 / 4.0, 1.0 / 16.0];
const SIGMA_NORMAL: i32 = 128;
/// Scale of the value weight, in units of the noise of the two texels'
/// difference, √(σᵢ² + σⱼ²). Scaled by the centre's noise alone (SVGF's σᵢ, at
/// 4), a texel ignores a brighter noisy neighbour whose own noise explains it,
/// and the light of bright outliers is lost: −1.8 % mean bias on the demo at
/// 8 paths, −0.86 % at 16. With both texels' noise the weight is symmetric
/// and that bias halves (−1.06 %, −0.49 %). Measured (`kiln-bench curve`,
/// 256², 8/16/32/64 paths, one run): at 3.4 the error falls 7/7/4/2 % on the
/// demo and 3/3/3/2 % on the Cornell box against the centre-only weight at 4;
/// 4/√2 (the same stop for equal noise) gained 5–8 % on the demo and ±1 % on
/// the box; 4 gained 3 % on the box and −5/−4/0/+2 % on the demo.
pub const SIGMA_VALUE: f32 = 3.4;
const SIGMA_POSITION: f32 = 4.0;
/// Side of the blocks the bias is estimated over (see [`denoise`]): small enough
/// to see a shadow edge's blur (bias of both signs inside one block cancels),
/// large enough that bias adds up over the noise.
pub const BLOCK: usize = 2;
/// Side, in blocks, of the groups whose blocks' bias² estimates are summed
/// before the sum is held at 0 or above. Clamping each block instead keeps the
/// positive half of its noise: with 3² blocks clamped one by one the estimate
/// read 0.82–1.20× the measured error on the demo and 0.90–1.38× on the
/// Cornell box (high at 8 paths). Measured in one run (`kiln-bench curve`,
/// 256², 8–512 paths, 8192-path references), blocks × groups: 2² × 4² read
/// 0.82–1.07× on the demo and 0.87–1.18× on the box; 3² × 2², 0.81–1.06× and
/// 0.87–1.17×; 3² × 3², 0.80–1.00× and 0.87–1.09×; 2² × 2², 0.83–1.29× and
/// 0.89–1.46×. The estimate is low at high path counts on both scenes (blur of
/// both signs inside a block cancels; per texel, d² − dn² is not usable: the
/// two parts of a texel's stratified samples are not independent, and dn² reads
/// more than d's noise).
/// That excess is in the blocks too: before the clamp, the groups' sum over the
/// atlas is negative on all four `kiln-bench curve` scenes (2026-12-17, 16 and
/// 64 paths), so what the term holds is the positive part of noise the clamp
/// keeps. On the demo and the box that stands in for the filter's real bias
/// (demo, 16 paths: 1.74 %, against 1.7 % for the measured error less the noise
/// term); on the furnace, which has none, it is what lifts the estimate
/// (16 paths, `fixed` denoised: noise term 0.65 % against 0.61 % measured, bias
/// term 0.97 %).
pub const GROUP: usize = 4;

/// What the filter reads of one texel; `chart` is [`NO_REGION`] where the texel
/// is not valid (or has no region), and such a texel neither filters nor
/// contributes.
#[derive(Clone, Copy)]
struct Guide {
    /// The texel's region: its chart, split by walls.
    chart: u32,
    p: Vec3,
    n: Vec3,
    size: f32,
}

const INVALID: Guide = Guide {
    chart: NO_REGION,
    p: Vec3::ZERO,
    n: Vec3::ZERO,
    size: 0.0,
};

/// The buffers filtered together: the full result and the two parts of its
/// samples (before and after the checkpoint). They share every weight but the
/// value weight, so one pass computes the three.
const BUFFERS: usize = 3;

/// One texel's filtered state between passes, the buffers side by side: lane
/// k of each vector is buffer k's (its colour channels and noise variance);
/// lane 3 is unused (0). One pass then weighs a tap for all three buffers in
/// 4-wide SIMD.
#[derive(Clone, Copy, Default)]
struct State {
    r: Vec4,
    g: Vec4,
    b: Vec4,
    var: Vec4,
}

impl State {
    fn new(value: [Vec3; BUFFERS], var: [f32; BUFFERS]) -> Self {
        let lanes = |f: fn(Vec3) -> f32| Vec4::new(f(value[0]), f(value[1]), f(value[2]), 0.0);
        State {
            r: lanes(|v| v.x),
            g: lanes(|v| v.y),
            b: lanes(|v| v.z),
            var: Vec4::new(var[0], var[1], var[2], 0.0),
        }
    }

    /// Buffer `k`'s value.
    fn value(&self, k: usize) -> Vec3 {
        Vec3::new(self.r[k], self.g[k], self.b[k])
    }
}

/// Denoise one atlas's texel results in place (valid texels only), mixing texels
/// of one region only (`regions`: [`super::links`], charts split where a wall
/// stands between texels).
pub fn denoise(raster: &AtlasRaster, results: &mut [Option<TexelResult>], regions: &[u32]) {
    let (w, h) = (raster.width as usize, raster.height as usize);
    let guides = guides(raster, results, regions);
    let raw = buffers(results, &guides, w);
    // L1 rides along with the full buffer only where a texel has one (a
    // directional bake): all zero, it would filter to zero.
    let l1: Option<Vec<L1>> = results
        .iter()
        .flatten()
        .any(|r| r.l1 != L1::ZERO)
        .then(|| results.iter().map(|r| r.as_ref().map_or(L1::ZERO, |r| r.l1)).collect());
    let (state, dir) = filter(w, h, &guides, raw, l1);
    // Per texel: the filtered value's noise, and what the bias estimate sums.
    struct Split {
        noise2: f32,
        /// The filter's change d = filtered − traced, and the halves' estimate of
        /// d's noise (scaled so that its square estimates d's variance).
        d: Vec3,
        dn: Vec3,
    }
    let split: Vec<Option<Split>> = (0..w * h)
        .into_par_iter()
        .with_max_len(w)
        .map(|i| {
            let r = results[i].as_ref().filter(|_| guides[i].chart != NO_REGION)?;
            let [f, fa, fb] = [0, 1, 2].map(|k| state[i].value(k));
            let ((a, ma), (b, mb)) = r.halves();
            if ma == 0 || mb == 0 {
                return None;
            }
            // Var(X_n) = |X_A − X_B|² · m_A·m_B / n² for means of m_A and m_B
            // independent samples.
            let k = (ma as f32 * mb as f32) / ((ma + mb) as f32).powi(2);
            Some(Split {
                noise2: (fa - fb).length_squared() * k,
                d: f - r.value,
                dn: ((fa - a) - (fb - b)) * k.sqrt(),
            })
        })
        .collect();
    // Bias, per block of BLOCK² texels of one region: Σd over the block is bias
    // plus noise, Σdn estimates that noise with its correlation between texels,
    // and the rest, |Σd|² − |Σdn|², estimates the block's bias² summed; the
    // blocks' rests add up over a group of GROUP² blocks, and the group's sum
    // (at least 0) is its bias². Rows of groups in parallel; within a group the
    // sums run in texel order: deterministic. Per group, (region, bias², texels)
    // of each region in it.
    let side = BLOCK * GROUP;
    let group_rows: Vec<Vec<RegionSums<(f32, u32)>>> = (0..h.div_ceil(side))
        .into_par_iter()
        .with_max_len(1)
        .map(|gy| {
            let mut row: Vec<RegionSums<(f32, u32)>> = vec![Vec::new(); w.div_ceil(side)];
            // One row of blocks at a time: (region, Σd, Σdn, texels) per block.
            let mut blocks: Vec<RegionSums<(Vec3, Vec3, u32)>> = vec![Vec::new(); w.div_ceil(BLOCK)];
            for by in gy * GROUP..((gy + 1) * GROUP).min(h.div_ceil(BLOCK)) {
                blocks.iter_mut().for_each(Vec::clear);
                for i in (by * BLOCK * w..((by + 1) * BLOCK).min(h) * w).filter(|&i| guides[i].chart != NO_REGION) {
                    let Some(sp) = &split[i] else { continue };
                    let e = entry(
                        &mut blocks[(i % w) / BLOCK],
                        guides[i].chart,
                        (Vec3::ZERO, Vec3::ZERO, 0),
                    );
                    *e = (e.0 + sp.d, e.1 + sp.dn, e.2 + 1);
                }
                for (bx, block) in blocks.iter().enumerate() {
                    for &(region, (d, dn, n)) in block {
                        let e = entry(&mut row[bx / GROUP], region, (0.0, 0));
                        *e = (e.0 + (d.length_squared() - dn.length_squared()) / n as f32, e.1 + n);
                    }
                }
            }
            for group in &mut row {
                for (_, (b2, _)) in group.iter_mut() {
                    *b2 = b2.max(0.0);
                }
            }
            row
        })
        .collect();
    results.par_iter_mut().with_max_len(w).enumerate().for_each(|(i, r)| {
        let (Some(r), Some(sp)) = (r.as_mut(), split[i].as_ref()) else {
            return;
        };
        // Each texel carries an equal share of its group's bias², so sums add up.
        let chart = guides[i].chart;
        let bias2 = group_rows[(i / w) / side][(i % w) / side]
            .iter()
            .find(|e| e.0 == chart)
            .map_or(0.0, |&(_, (b2, n))| b2 / n as f32);
        r.set_filtered(state[i].value(0), sp.noise2, bias2);
        if let Some(dir) = &dir {
            r.l1 = dir[i];
        }
    });
}

/// Sums per region over a block or a group of texels: (region, sum) for each
/// region in it, a short list.
type RegionSums<T> = Vec<(u32, T)>;

/// The entry of `region` in a short list of per-region sums (added, at `zero`,
/// when it has none yet).
fn entry<T: Copy>(list: &mut RegionSums<T>, region: u32, zero: T) -> &mut T {
    match list.iter().position(|e| e.0 == region) {
        Some(k) => &mut list[k].1,
        None => {
            list.push((region, zero));
            &mut list.last_mut().expect("just pushed").1
        }
    }
}

/// What the filter reads of each texel of `raster`: [`INVALID`] where it has
/// no valid result or no region.
fn guides(raster: &AtlasRaster, results: &[Option<TexelResult>], regions: &[u32]) -> Vec<Guide> {
    results
        .par_iter()
        .with_max_len(raster.width.max(1) as usize)
        .zip(&raster.texels)
        .zip(regions)
        .map(|((r, ts), &region)| {
            let (Some(r), Some(ts)) = (r.as_ref(), ts.as_ref()) else {
                return INVALID;
            };
            if !r.valid || region == NO_REGION {
                return INVALID;
            }
            let (p, n) = r.point();
            Guide {
                chart: region,
                p,
                n,
                size: ts.texel_size,
            }
        })
        .collect()
}

/// Each texel's three buffers, as traced: buffer 0 is the full result; 1 and 2
/// are the two parts of its samples, each filtered on its own: independent
/// estimates whose difference, scaled like the traced halves', estimates the
/// filtered value's error.
fn buffers(results: &[Option<TexelResult>], guides: &[Guide], w: usize) -> Vec<State> {
    results
        .par_iter()
        .with_max_len(w)
        .zip(guides)
        .map(|(r, g)| match r.as_ref().filter(|_| g.chart != NO_REGION) {
            None => State::default(),
            Some(r) => {
                let ((a, ma), (b, mb)) = r.halves();
                let e = r.err2();
                let n = r.samples as f32;
                State::new([r.value, a, b], [e, e * n / ma.max(1) as f32, e * n / mb.max(1) as f32])
            }
        })
        .collect()
}

/// The filter over the buffers of `raw` (and the full buffer's L1, `dir`,
/// filtered with its weights): the variance smoothing, then the passes, each
/// writing into the buffers the pass before it read (`raw`'s, then its own
/// input's), so no pass allocates.
fn filter(
    w: usize,
    h: usize,
    guides: &[Guide],
    raw: Vec<State>,
    dir: Option<Vec<L1>>,
) -> (Vec<State>, Option<Vec<L1>>) {
    let mut state = smooth_variance(w, h, guides, &raw);
    let (mut next, mut dir, mut dir_next) = (raw, dir.clone(), dir);
    for pass in 0..PASSES {
        let pass = Pass {
            w,
            h,
            step: 1 << pass,
            guides,
            state: &state,
            dir: dir.as_deref(),
        };
        pass.run(&mut next, dir_next.as_deref_mut());
        std::mem::swap(&mut state, &mut next);
        std::mem::swap(&mut dir, &mut dir_next);
    }
    (state, dir)
}

/// Each texel's noise variance (per buffer) as the mean over its 3×3 neighbours
/// of the same chart.
fn smooth_variance(w: usize, h: usize, guides: &[Guide], raw: &[State]) -> Vec<State> {
    (0..w * h)
        .into_par_iter()
        .with_max_len(w)
        .map(|i| {
            let (g, s) = (guides[i], raw[i]);
            if g.chart == NO_REGION {
                return s;
            }
            let (x, y) = (i % w, i / w);
            let (mut sum, mut n) = (Vec4::ZERO, 0u32);
            for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    let j = yy * w + xx;
                    if guides[j].chart == g.chart {
                        sum += raw[j].var;
                        n += 1;
                    }
                }
            }
            State {
                var: sum / n.max(1) as f32,
                ..s
            }
        })
        .collect()
}

/// Symmetric support: a tap whose mirror through the centre is not of the
/// region (at a chart's edge, beside a hole) makes the kernel one-sided, and a
/// one-sided mean averages a gradient towards the edge into its interior side:
/// chart-edge texels carried a third of the demo's squared error at 16 paths,
/// 9.5 % RMS bias against 2.8 % inside. So each pass sums over the taps whose
/// mirror is of the region too, and keeps that sum where its kernel weight is
/// at least this share of the whole region's; elsewhere (a chart's corner,
/// where the symmetric support is the centre alone) the one-sided sum. Measured
/// (`kiln-bench curve`, 256², 16/32/64 paths, one run): relative RMSE −5/−7/−8 %
/// on the demo and −6/−7/−10 % on the Cornell box against the one-sided kernel
/// everywhere; the mirrored support alone (corners unfiltered) measured the same
/// within 3 %, and a share of 0.3 the same within 2 %, 0.7 worse.
pub const SYMMETRIC_SHARE: f32 = 0.5;

/// A pass's weighted sums over one support, per buffer (lane k: buffer k).
#[derive(Clone, Copy, Default)]
struct Support {
    value: State,
    w: Vec4,
    l1: L1,
    /// The kernel weights' sum (B3-spline only: the geometry of the support).
    kernel: f32,
}

impl Support {
    fn add(&mut self, sj: &State, wt: Vec4, l1: Option<L1>, kernel: f32) {
        self.value.r += sj.r * wt;
        self.value.g += sj.g * wt;
        self.value.b += sj.b * wt;
        self.value.var += sj.var * wt * wt;
        self.w += wt;
        if let Some(l1) = l1 {
            self.l1 = self.l1 + l1;
        }
        self.kernel += kernel;
    }
}

/// What one pass reads: the atlas's size, the taps' spacing, the guides, the
/// previous pass's states and the full buffer's L1.
struct Pass<'a> {
    w: usize,
    h: usize,
    step: i64,
    guides: &'a [Guide],
    state: &'a [State],
    dir: Option<&'a [L1]>,
}

/// One tap of a texel's kernel: its texel, kernel weight, kernel × normal weight,
/// whether its mirror is of the region, and its weight's exponent per buffer.
#[derive(Clone, Copy, Default)]
struct Tap {
    j: usize,
    kernel: f32,
    g: f32,
    mirrored: bool,
    exponent: Vec4,
}

impl Pass<'_> {
    /// The pass over every texel into `out` (and the full buffer's L1 into
    /// `out_dir`, when the bake has L1).
    fn run(&self, out: &mut [State], out_dir: Option<&mut [L1]>) {
        let w = self.w;
        match out_dir {
            Some(od) => out
                .par_iter_mut()
                .zip(od.par_iter_mut())
                .with_max_len(w)
                .enumerate()
                .for_each(|(i, (s, l))| (*s, *l) = self.filter_texel(i)),
            None => out
                .par_iter_mut()
                .with_max_len(w)
                .enumerate()
                .for_each(|(i, s)| *s = self.filter_texel(i).0),
        }
    }

    /// One texel `i` of the pass: its filtered state and L1.
    // Not inlined: one call a texel, and the pass shows by name in a profile.
    #[inline(never)]
    fn filter_texel(&self, i: usize) -> (State, L1) {
        let (w, h, step, guides, state, dir) = (self.w, self.h, self.step, self.guides, self.state, self.dir);
        let (gi, si) = (guides[i], state[i]);
        if gi.chart == NO_REGION {
            return (si, dir.map_or(L1::ZERO, |d| d[i]));
        }
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        // Per buffer, the value weight's floor (relative to the centre's
        // light); 1 in the unused lane, which keeps it finite.
        let floor2 = {
            let m = si.r.max(si.g).max(si.b).max(Vec4::splat(1e-12)) * 1e-6;
            Vec4::select(glam::BVec4A::new(false, false, false, true), Vec4::ONE, m * m)
        };
        let s2 = SIGMA_VALUE * SIGMA_VALUE;
        let var_i = si.var.max(Vec4::ZERO);
        let inv_sp2 = 1.0 / (SIGMA_POSITION * step as f32 * gi.size).powi(2);
        // The region's taps first, each with its weight's exponent, then their
        // weights and sums: the exponents' chains (a division, a square root) of
        // all taps overlap, where one loop waits on each tap's in turn (the
        // filter of a 16-path demo bake: 66 ms against 86 ms, medians of 21
        // interleaved runs).
        let mut taps = [Tap::default(); 25];
        let mut n = 0;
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
                let gj = &guides[j];
                if gj.chart != gi.chart {
                    continue;
                }
                let (mx, my) = (2 * x - xx, 2 * y - yy);
                let mirrored = mx >= 0
                    && my >= 0
                    && mx < w as i64
                    && my < h as i64
                    && guides[my as usize * w + mx as usize].chart == gi.chart;
                let sj = &state[j];
                // Kernel × normal weight, and the position weight's exponent,
                // shared by the buffers; each adds its value weight's:
                // |Eᵢ − Eⱼ| over the noise of that difference (both texels').
                let kernel = hx * hy;
                let ep = -(gi.p - gj.p).length_squared() * inv_sp2;
                let (dr, dg, db) = (si.r - sj.r, si.g - sj.g, si.b - sj.b);
                let d2 = dr * dr + dg * dg + db * db;
                let noise2 = s2 * (var_i + sj.var.max(Vec4::ZERO));
                taps[n] = Tap {
                    j,
                    kernel,
                    g: kernel * gi.n.dot(gj.n).max(0.0).powi(SIGMA_NORMAL),
                    mirrored,
                    exponent: Vec4::splat(ep) - (d2 / (noise2 + floor2)).sqrt(),
                };
                n += 1;
            }
        }
        // Two sums: over every tap of the region, and over the symmetric
        // support only (see `SYMMETRIC_SHARE`).
        let mut sums = [Support::default(); 2];
        for t in &taps[..n] {
            let wt = t.g * exp4(t.exponent);
            let l1 = dir.map(|d| d[t.j] * wt.x);
            for sum in &mut sums[..1 + t.mirrored as usize] {
                sum.add(&state[t.j], wt, l1, t.kernel);
            }
        }
        let sum = if sums[1].kernel >= SYMMETRIC_SHARE * sums[0].kernel {
            &sums[1]
        } else {
            &sums[0]
        };
        // The centre tap always contributes to both (weight 9/64 · 1 · 1 · 1 > 0);
        // the unused lane's weight is positive too, so nothing divides by 0.
        let v = &sum.value;
        let s = State {
            r: v.r / sum.w,
            g: v.g / sum.w,
            b: v.b / sum.w,
            var: v.var / (sum.w * sum.w),
        };
        (s, sum.l1 * (1.0 / sum.w.x))
    }
}

/// eˣ in each lane, for x ≤ 0 (0 below −87, where f32's normal range ends):
/// Cephes' `expf` (S. L. Moshier, Cephes Math Library): x = n·ln 2 + r with
/// |r| ≤ ln 2 / 2, eʳ by its degree-7 minimax polynomial, 2ⁿ built in the
/// exponent bits. Within 2 ulp of `f32::exp` (test below); the same operations
/// in every lane on every target, so as deterministic as the scalar call. One
/// call weighs a tap for the three buffers: with it (and the buffers in
/// lanes), the denoise stage of a 16-path demo bake at 256² took 0.07 s
/// against 0.10 s with three scalar `exp`s (medians of 11 interleaved runs;
/// light maps equal to 4 digits of relative RMSE on the curve).
fn exp4(x: Vec4) -> Vec4 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding it rounds to an integer held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let xc = x.max(Vec4::splat(-87.0));
    let t = xc * std::f32::consts::LOG2_E + Vec4::splat(ROUND);
    let n = t - Vec4::splat(ROUND);
    let r = xc - n * LN2_HI - n * LN2_LO;
    let p = ((((Vec4::splat(1.987_569_1e-4) * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let e = p * r * r + r + Vec4::ONE;
    // 2ⁿ: n + 127 in the exponent field (t's bits are ROUND's plus n).
    Vec4::select(x.cmplt(Vec4::splat(-87.0)), Vec4::ZERO, e * pow2_bits(t))
}

/// 2ⁿ for `t` = n + 1.5·2²³, lane by lane: the same integer operations as the
/// x86_64 path, so the same bits.
fn pow2_bits(t: Vec4) -> Vec4 {
    Vec4::from_array(
        t.to_array()
            .map(|t| f32::from_bits(t.to_bits().wrapping_add((127 - 0x4B40_0000) as u32) << 23)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texel::raster::TexelSample;
    use crate::trace::sample::mix64;

    /// Regions as the charts (no walls).
    fn charts(r: &AtlasRaster) -> Vec<u32> {
        r.texels.iter().map(|t| t.map_or(NO_REGION, |t| t.chart)).collect()
    }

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
            triangles: Vec::new(),
        };
        (raster, results)
    }

    fn denoised(v: [f32; 2], invalid: &[usize]) -> Vec<Vec3> {
        let (raster, mut results) = atlas(v, invalid);
        denoise(&raster, &mut results, &charts(&raster));
        results.iter().map(|r| r.unwrap().value).collect()
    }

    #[test]
    fn exp4_is_within_2_ulp_of_exp() {
        // Every 1/4096 from −90 to 0: each lane against f32::exp, to 2 ulp
        // (Cephes' stated accuracy for expf is about 1 ulp; the bound leaves one
        // for the polynomial's rounding), and exactly 0 below −87.
        for i in 0..90 * 4096 {
            let x = -(i as f32) / 4096.0;
            let got = exp4(Vec4::new(x, x * 0.5, x * 0.25, 0.0));
            for (k, x) in [x, x * 0.5, x * 0.25, 0.0].into_iter().enumerate() {
                let want = if x < -87.0 { 0.0 } else { x.exp() };
                if want == 0.0 {
                    assert_eq!(got[k], 0.0, "exp4({x})");
                    continue;
                }
                let ulp = (got[k].to_bits() as i64 - want.to_bits() as i64).abs();
                assert!(ulp <= 2, "exp4({x}) = {} against {want}: {ulp} ulp", got[k]);
            }
        }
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
    fn l1_is_filtered_with_the_weights_of_l0() {
        // Every texel's L1 is its (noisy) value times one fixed vector per
        // chart: filtered with L0's weights, L1 stays that vector times the
        // filtered value, texel by texel (to f32 rounding), and never takes
        // chart 1's vector into chart 0.
        let (raster, mut results) = atlas([1.0, 3.0], &[40, 41]);
        let k = [Vec3::new(0.1, 0.5, -0.2), Vec3::new(-0.3, 0.2, 0.4)];
        for (i, r) in results.iter_mut().enumerate() {
            let r = r.as_mut().unwrap();
            let c = k[(i % 32 >= 16) as usize];
            r.l1 = L1 {
                x: r.value * c.x,
                y: r.value * c.y,
                z: r.value * c.z,
            };
        }
        denoise(&raster, &mut results, &charts(&raster));
        for (i, r) in results.iter().enumerate().filter(|(_, r)| r.unwrap().valid) {
            let r = r.unwrap();
            let c = k[(i % 32 >= 16) as usize];
            let want = [r.value * c.x, r.value * c.y, r.value * c.z];
            for (got, want) in [r.l1.x, r.l1.y, r.l1.z].iter().zip(want) {
                assert!(
                    (*got - want).abs().max_element() <= 1e-5 * r.value.x,
                    "texel {i}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn invalid_texels_do_not_pull_their_neighbours() {
        // A block of invalid texels inside chart 0 holding 10× the light: the valid
        // texels around it come out bit-identical to a bake where the block is 1×.
        let block: Vec<usize> = (4..8).flat_map(|y| (4..8).map(move |x| y * 32 + x)).collect();
        let (raster, mut hot) = atlas([1.0, 1.0], &block);
        for &i in &block {
            let r = hot[i].as_mut().unwrap();
            r.set_filtered(r.value * 10.0, 0.0, 0.0);
        }
        denoise(&raster, &mut hot, &charts(&raster));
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
    fn a_gradient_towards_a_chart_edge_is_kept() {
        // A ramp 0.2 + 0.1·x rising towards the chart's right edge (x = 39; the
        // atlas goes on without texels to x = 47), ±30 % hash noise, 16 paths.
        // Over 4 seeds and the 56 middle rows, the two edge columns' mean comes
        // out 1.5 % low with the symmetric support and 4.8 % low with the
        // one-sided kernel everywhere (SYMMETRIC_SHARE above 1; measured): the
        // bound of 2.5 % lies between them, about 1 % from either (single
        // seeds' means moved by ±0.8 %).
        let (w, h) = (48usize, 64usize);
        let mu = |x: usize| 0.2 + 0.1 * x as f32;
        let (mut sum, mut n) = (0.0f64, 0u32);
        for seed in 1..=4u64 {
            let mut texels = Vec::new();
            let mut results = Vec::new();
            for i in 0..w * h {
                let (x, y) = (i % w, i / w);
                let inside = x < 40;
                texels.push(inside.then(|| TexelSample::synthetic(0, 0, 0.1)));
                let noise =
                    |k: u64| (mix64((seed << 32) ^ (i as u64 * 2 + k)) >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                let (a, b) = (mu(x) * (1.0 + 0.6 * noise(0)), mu(x) * (1.0 + 0.6 * noise(1)));
                let p = Vec3::new(x as f32 * 0.1, 0.0, y as f32 * 0.1);
                results.push(
                    inside.then(|| {
                        TexelResult::synthetic(Vec3::splat((a + b) / 2.0), Vec3::splat(a), 16, p, Vec3::Y, true)
                    }),
                );
            }
            let raster = AtlasRaster {
                width: w as u32,
                height: h as u32,
                texels,
                charts: 1,
                overlapping_texels: 0,
                shared_texels: 0,
                triangles: Vec::new(),
            };
            denoise(&raster, &mut results, &charts(&raster));
            for x in [38, 39] {
                for y in 4..h - 4 {
                    sum += (results[y * w + x].unwrap().value.x / mu(x) - 1.0) as f64;
                    n += 1;
                }
            }
        }
        let bias = sum / n as f64;
        assert!(bias.abs() < 0.025, "edge columns' mean off by {bias}");
    }

    /// A `w`×`h` single-chart atlas whose texels have true value `mu(x, y)` and
    /// two independent halves of 32 samples, each `mu` × (1 ± 30 % hash noise).
    fn halves_atlas(
        w: u32,
        h: u32,
        seed: u64,
        mu: impl Fn(usize, usize) -> f32,
    ) -> (AtlasRaster, Vec<Option<TexelResult>>, Vec<f32>) {
        let (mut texels, mut results, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..(w * h) as usize {
            let (x, y) = (i % w as usize, i / w as usize);
            texels.push(Some(TexelSample::synthetic(0, 0, 0.1)));
            let noise = |k: u64| (mix64((seed << 32) ^ (i as u64 * 2 + k)) >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            let m = mu(x, y);
            let (a, b) = (m * (1.0 + 0.6 * noise(0)), m * (1.0 + 0.6 * noise(1)));
            let p = Vec3::new(x as f32 * 0.1, 0.0, y as f32 * 0.1);
            results.push(Some(TexelResult::synthetic(
                Vec3::splat((a + b) / 2.0),
                Vec3::splat(a),
                64,
                p,
                Vec3::Y,
                true,
            )));
            truth.push(m);
        }
        let raster = AtlasRaster {
            width: w,
            height: h,
            texels,
            charts: 1,
            overlapping_texels: 0,
            shared_texels: 0,
            triangles: Vec::new(),
        };
        (raster, results, truth)
    }

    #[test]
    fn the_error_estimate_follows_the_filtered_error() {
        // Σ(err2 + bias2) against the true Σ|E − μ|², before and after the filter,
        // on a smooth ramp and on a ramp with a hard step (a shadow edge, where the
        // filter's bias shows). Measured √ratios: 1.00 traced, 1.63–1.90 filtered
        // (the bias term is held at 0 or above per group of blocks, which keeps
        // some of its noise, and ±30 % per texel is a lot of noise: on the bench
        // scenes 0.82–1.19); the bound is 0.8–2.5. Before this estimator the bake kept the traced estimate
        // (7.5–8× the filtered error here), and filtering the checkpoint with the
        // full buffer's weights read under half of it.
        let ramp = |x: usize, _: usize| 1.0 + x as f32 / 64.0;
        let step = |x: usize, y: usize| if x < 64 { 0.2 } else { 2.0 } + y as f32 / 64.0;
        for (name, mu) in [("ramp", &ramp as &dyn Fn(usize, usize) -> f32), ("step", &step)] {
            for seed in [1u64, 2] {
                let (raster, mut results, truth) = halves_atlas(128, 64, seed, mu);
                let actual = |r: &[Option<TexelResult>]| -> f64 {
                    r.iter()
                        .zip(&truth)
                        .map(|(r, m)| (r.unwrap().value - Vec3::splat(*m)).length_squared() as f64)
                        .sum()
                };
                let estimated = |r: &[Option<TexelResult>]| -> f64 {
                    r.iter().map(|r| (r.unwrap().err2() + r.unwrap().bias2()) as f64).sum()
                };
                let traced = (actual(&results), estimated(&results));
                denoise(&raster, &mut results, &charts(&raster));
                let filtered = (actual(&results), estimated(&results));
                assert!(
                    filtered.0 < 0.25 * traced.0,
                    "{name}/{seed}: the filter removed little noise"
                );
                for (what, (a, e)) in [("traced", traced), ("filtered", filtered)] {
                    let ratio = (e / a).sqrt();
                    assert!(
                        (0.8..=2.5).contains(&ratio),
                        "{name}/{seed} {what}: estimate/actual = {ratio}"
                    );
                }
            }
        }
    }
}
