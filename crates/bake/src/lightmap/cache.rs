//! The light maps as their own radiance cache (`--estimator cache`): bounces in
//! passes, as Godot 4 LightmapGI and Enlighten gather them.
//!
//! Pass 0 traces direct light only. Pass k (1 ≤ k ≤ `bounces`) traces, per path
//! sample, next-event estimation at the receiver and one BSDF ray; where that ray
//! hits the front face of a light-mapped triangle, the hit's outgoing radiance is
//! read from pass k − 1's light map instead of being traced on:
//! L_o = ρ(hit) · (E/π)(hit), the texels bilinearly interpolated around the hit's
//! light-map uv. Only texels of the hit triangle's own chart that are valid take
//! part, so nothing is read across a chart border, from a gutter, or from a texel
//! that sees back faces. A thin wall standing on a floor is narrower than a texel,
//! so the floor texels on its two sides are neighbours in one chart: the texel
//! nearest the hit is used only when a short ray from the hit reaches its sample
//! point, and the other texels of the bilinear quad only when a ray between their
//! sample points and the nearest one's is clear ([`super::links`], traced once). Without that, light bleeds under walls into a sealed room
//! (`sealed_room_does_not_leak_sun_or_sky`). A hit with no such
//! texel (a back face of a double-sided surface, an instance without a light map,
//! a chart whose texels round the hit are all invalid) continues as a full path
//! with the bounces left, and reads the cache no more (a cached value further on
//! would add bounces: +1.4 % in the broken-geometry furnace). The last pass is the
//! bake.
//!
//! Why it is cheaper: a pass-k sample costs the receiver's light samples and one
//! ray, where a full path costs that per vertex, and the cached value at the hit is
//! already a mean over many paths, so the per-vertex light-sampling noise of a path
//! is gone from the indirect estimate. Passes before the last trace
//! 1/[`CACHE_SAMPLE_FRACTION`] of the paths: their noise reaches the last pass only
//! averaged over every hit of a hemisphere.
//!
//! The error estimate: the last cache pass (pass `bounces` − 1) runs as two
//! independent chains, each with half those paths, and the last pass's first
//! half of samples reads one chain's cache, its second half the other's (the odd
//! and even samples under adaptive sampling, whose checkpoints move). The two
//! halves of each texel then carry independent noise of the first cached bounce,
//! so the half-buffer estimate |I_n − I_{n/2}| (and the denoiser's, which
//! filters the halves apart) sees it; one chain would hide that noise from both
//! halves. Its variance in the result is that of one chain at the full cache
//! budget. The passes before it run once, shared by the two chains, with both
//! chains' paths: their noise reaches the result averaged over two hemispheres
//! of hits, and at small budgets, where every pass traces at least one path per
//! texel, sharing them halves their cost (16-path bakes at 256²: 8 % less CPU
//! on the demo's 3 bounces, 21 % on the Cornell box's 8, with the same error
//! and estimate to within run noise: `kiln-bench curve`).
//!
//! Bias: the cached E/π is that of the texel's sample point, not of the hit point,
//! so the light map's resolution limits the indirect light's detail (contact
//! shadows under objects are blurred by a texel in the *bounced* light; direct
//! light stays per texel), and the noise of pass k − 1 is shared by neighbouring
//! texels of pass k (low-frequency, not averaged out by pass k's samples). Both are
//! measured on the time–error curve (`kiln-bench curve`) against the path
//! estimator; a closed furnace, whose light is constant, is exact up to noise.

use super::integrate::{Context, TexelResult};
use super::links::{LIFT, TexelLinks, lifted};
use super::shard::Scope;
use super::{Indirect, LightmapSettings, Plan, adaptive};
use crate::texel::driver::{self, Progress};
use crate::texel::geometry::Geometry;
use crate::texel::raster::AtlasRaster;
use crate::trace::Tracer;
use glam::{Vec2, Vec3};

/// Paths per texel of a pass before the last, over both chains: `samples` / this
/// (each chain traces half, at least 1). Measured (with one chain) on the
/// Cornell box at 256², 8 bounces (`kiln-bench curve`): the final error at 256 spp
/// is 0.0139 with passes at 1/2 of the samples, 0.0141 at 1/16, 0.0145 at 1/32 and
/// 0.0153 at 1/64, while the passes' cost falls from 4× to 1/8 of the last pass's;
/// at 64 spp 1/16 keeps the error within 6 % of 1/2's (0.0307 vs 0.0291), where
/// 1/32 is 14 % above it. 1/32 reaches 1.5 % about 12 % sooner; 1/16 gives up
/// that for the small budgets.
pub const CACHE_SAMPLE_FRACTION: u32 = 16;

/// Chart marker of a texel that is not in the cache.
const NONE: u32 = u32::MAX;

/// Texel results per atlas, in texel order.
type Results = Vec<Vec<Option<TexelResult>>>;

/// What a pass before the last hands on of a texel.
#[derive(Clone, Copy)]
pub struct PassTexel {
    /// E/π (the texel's mean).
    value: Vec3,
    valid: bool,
    rays: u64,
    samples: u32,
}

impl PassTexel {
    fn of(r: &TexelResult) -> PassTexel {
        PassTexel {
            value: r.value,
            valid: r.valid,
            rays: r.rays,
            samples: r.samples,
        }
    }
}

/// [`PassTexel`]s per atlas, in texel order.
type PassResults = Vec<Vec<Option<PassTexel>>>;

/// What [`trace_passes`] hands on.
pub struct Passes {
    /// The last pass: the bake's texels (those `scope` owns).
    pub results: Results,
    /// Rays of the earlier passes, the links and the shared unocclusion, which
    /// count as this bake's (spread over every texel's ray count once all texels
    /// are in: `add_rays` in the lightmap module).
    pub extra_rays: u64,
    /// Which texels see each other (the denoiser's regions).
    pub links: TexelLinks,
    /// Samples traced by the passes before the last.
    pub cache_samples: u64,
    /// `--indirect sparse`: what the last pass traced.
    pub sparse: Option<super::sparse::SparseStats>,
}

/// Trace the passes (see the module docs): passes 0 … `bounces` − 1, the last
/// of them as two independent chains, then the last pass reading both over
/// the texels `scope` owns, fixed or adaptive as `settings` asks. `ctx` is the
/// last pass's context.
pub fn trace_passes(
    ctx: &Context,
    plan: &Plan,
    settings: &LightmapSettings,
    scope: Scope,
    progress: &dyn Progress,
) -> Passes {
    let rasters = &plan.rasters;
    let total = driver::covered_texels(rasters);
    // Every pass starts each texel from the same unoccluded sample point: found
    // once (8 rays a texel), not once per pass and chain.
    let starts = driver::run(rasters, "unoccluding", total, progress, |at| {
        rasters[at.atlas as usize].texels[at.index].map(|ts| ctx.start_texel(&ts))
    });
    let start_rays: u64 = starts.iter().flatten().flatten().map(|r| r.rays).sum();
    // Pass 0 of chain 0, whole: its sample points and validity give the links.
    let first = run_pass(
        &pass_context(ctx, settings, 0, 0),
        rasters,
        &starts,
        &label(settings, 0, 0),
        progress,
        |r| r,
    );
    let links = TexelLinks::build(rasters, &first, ctx.tracer);
    let chains = chains(ctx, settings, rasters, &starts, &links, first, progress);
    // The last pass: its first half of samples reads chain 0, its second chain 1
    // (odd samples under adaptive sampling, whose checkpoints move).
    let last = Context {
        cache: Some(&chains.caches[0]),
        second: Some(&chains.caches[1]),
        second_from: settings.target_error.is_none().then_some(settings.samples / 2),
        ..*ctx
    };
    let mut sparse = None;
    let results = match (settings.target_error, settings.indirect) {
        // Validated: sparse indirect light is a whole bake's, with fixed samples.
        (None, Indirect::Sparse { spacing }) => {
            let s = super::sparse::trace(&last, rasters, Some(&starts), Some(&links), spacing, progress);
            sparse = Some(s.stats);
            s.results
        }
        (None, Indirect::Dense) => driver::run(rasters, "tracing", scope.total(rasters), progress, |at| {
            let mut start = starts[at.atlas as usize][at.index].filter(|_| scope.owns(at))?;
            start.rays = 0;
            Some(last.bake_from(start, at.atlas, at.x, at.y))
        }),
        (Some(target), _) => adaptive::sample(&last, rasters, settings, target, scope, progress),
    };
    let (rays, cache_samples) = (chains.rays, chains.samples);
    drop(chains);
    // The earlier passes' and the links' rays count as this bake's, and the shared
    // unocclusion once (adaptive sampling unoccludes again, counted in its results).
    Passes {
        results,
        extra_rays: rays + links.rays + start_rays,
        links,
        cache_samples,
        sparse,
    }
}

/// The pass at which the chains split: passes before it are shared by both
/// (see [`chains`]).
fn split_pass(settings: &LightmapSettings) -> u32 {
    settings.bounces.saturating_sub(1)
}

/// The context of pass `pass` of chain `chain`, from the last pass's `ctx`: a
/// shared pass (before [`split_pass`]) traces both chains' paths, and takes
/// chain 0's seed.
fn pass_context<'a>(ctx: &Context<'a>, settings: &LightmapSettings, chain: u64, pass: u32) -> Context<'a> {
    let (samples, chain) = if pass < split_pass(settings) {
        (settings.samples / CACHE_SAMPLE_FRACTION, 0)
    } else {
        (settings.samples / (2 * CACHE_SAMPLE_FRACTION), chain)
    };
    Context {
        samples: samples.max(1),
        bounces: pass,
        seed: crate::trace::sample::mix64(settings.seed ^ (chain << 40 | 0xcac4e << 8 | pass as u64)),
        // The cache holds L0 only, of all the light leaving a surface (mixed
        // lights' direct light included: it bounces).
        directional: false,
        receiver_mixed: true,
        shadowmask: false,
        ..*ctx
    }
}

/// The progress stage of pass `pass` of chain `chain`.
fn label(settings: &LightmapSettings, chain: u64, pass: u32) -> String {
    if pass < split_pass(settings) {
        format!("cache, pass {}/{}", pass + 1, settings.bounces)
    } else {
        format!("cache {}, pass {}/{}", chain + 1, pass + 1, settings.bounces)
    }
}

/// One pass before the last (stage `what`) over every texel from its start,
/// keeping `keep` of each result.
fn run_pass<T: Send>(
    ctx: &Context,
    rasters: &[AtlasRaster],
    starts: &Results,
    what: &str,
    progress: &dyn Progress,
    keep: impl Fn(TexelResult) -> T + Sync,
) -> Vec<Vec<Option<T>>> {
    driver::run(rasters, what, driver::covered_texels(rasters), progress, |at| {
        starts[at.atlas as usize][at.index].map(|mut r| {
            r.rays = 0;
            keep(ctx.bake_from(r, at.atlas, at.x, at.y))
        })
    })
}

/// The two chains' caches after their last pass, and the rays and samples
/// their passes traced.
struct Chains<'a> {
    caches: [RadianceCache<'a>; 2],
    rays: u64,
    samples: u64,
}

/// Passes 0 … `bounces` − 1, chain 0's (or the shared) pass 0 being `first`:
/// the passes before [`split_pass`] once, shared by both chains, then the
/// split pass once per chain. The passes keep what the cache and the counts
/// read ([`PassTexel`]: a few bytes a texel, not a whole result: less memory
/// traffic per pass).
fn chains<'a>(
    ctx: &Context,
    settings: &LightmapSettings,
    rasters: &[AtlasRaster],
    starts: &Results,
    links: &'a TexelLinks,
    first: Results,
    progress: &dyn Progress,
) -> Chains<'a> {
    let (mut rays, mut samples) = (0u64, 0u64);
    let mut cache_of = |res: PassResults| {
        for r in res.iter().flatten().flatten() {
            rays += r.rays;
            samples += r.samples as u64;
        }
        let mut c = RadianceCache::new(ctx.geom, rasters, links, starts);
        c.update(rasters, &res);
        c
    };
    let compact = |r: TexelResult| PassTexel::of(&r);
    let first: PassResults = first
        .into_iter()
        .map(|a| a.into_iter().map(|r| r.as_ref().map(PassTexel::of)).collect())
        .collect();
    let pass = |cache: Option<&RadianceCache>, chain: u64, p: u32| {
        let pass_ctx = Context {
            cache,
            ..pass_context(ctx, settings, chain, p)
        };
        run_pass(
            &pass_ctx,
            rasters,
            starts,
            &label(settings, chain, p),
            progress,
            compact,
        )
    };
    let split = split_pass(settings);
    let caches = if split == 0 {
        [cache_of(first), cache_of(pass(None, 1, 0))]
    } else {
        let mut shared = cache_of(first);
        for p in 1..split {
            shared = cache_of(pass(Some(&shared), 0, p));
        }
        [0, 1].map(|chain| cache_of(pass(Some(&shared), chain, split)))
    };
    Chains { caches, rays, samples }
}

/// `x.floor() as i64`, bit for bit (saturating, and 0 for NaN, as that cast
/// is), without the call to libm's `floorf` that x86-64's baseline needs (no
/// SSE4.1 `roundss`): truncation toward zero, one less where that rounded a
/// negative value up. Lookups take two and prefetches two per radiance-cache
/// read.
#[inline]
fn floor_i64(x: f32) -> i64 {
    let t = x as i64;
    t.saturating_sub(((t as f32) > x) as i64)
}

/// Hint the processor to load `t`'s cache line (no effect on results).
#[inline]
fn prefetch(t: &CacheTexel) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86_64 baseline, and a prefetch only hints: it
    // reads nothing into the program and cannot fault (here on a live reference).
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((t as *const CacheTexel).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = t;
}

/// Where a light-mapped triangle's texels are.
#[derive(Debug, Clone, Copy)]
struct CachedTri {
    atlas: u32,
    chart: u32,
    /// Texel-space coordinates of its three vertices.
    tc: [Vec2; 3],
    /// World (bake-frame) length of a texel edge on it.
    texel_size: f32,
}

/// What a lookup reads of one texel, in one 32-byte record: a bilinear quad
/// spans two cache lines, where separate arrays of values, charts and points
/// cost a line each (the lookups land anywhere in the atlas, so they miss:
/// 7 % of a demo bake's time was the first read of a quad's chart).
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct CacheTexel {
    /// E/π.
    value: Vec3,
    /// Chart of a valid texel, [`NONE`] elsewhere.
    chart: u32,
    /// The sample point, lifted as [`super::links`] lifts it.
    point: Vec3,
    /// The texel size where the texel is open (see [`OPEN_REACH`]), else 0.
    open: f32,
}

const EMPTY: CacheTexel = CacheTexel {
    value: Vec3::ZERO,
    chart: NONE,
    point: Vec3::ZERO,
    open: 0.0,
};

/// A hit within this many texels of an open texel's lifted sample point (a
/// texel whose eight unocclusion rays of ¾ texel met nothing), on that point's
/// plane, reads it without the visibility ray: any wall between the two stands
/// within this reach of the point, and the unocclusion ray nearest its normal
/// (at most 22.5° off) would have met it within 0.65 / cos 22.5° = 0.70 < 0.75
/// texels. As for the footprint points of open texels, only geometry thinner
/// than the gaps between those rays, or floating less than [`LIFT`] of a texel
/// over the surface, could be missed. The plane test: the hit lies between 0
/// and 2·[`LIFT`] texels below the lifted point along the hit's normal (a
/// coplanar hit lies [`LIFT`] below it; a sphere of 4.2 texels' radius bends
/// [`LIFT`] more within this reach). A hit on the far face of a thin wall that
/// one chart folds over lies above it, so the ray still separates the faces.
/// Saves 12 % of a demo bake's rays.
const OPEN_REACH: f32 = 0.65;

/// One atlas of the previous pass.
struct CacheAtlas {
    width: u32,
    height: u32,
    texels: Vec<CacheTexel>,
}

/// The previous pass's light maps, looked up by triangle and barycentrics.
pub struct RadianceCache<'a> {
    tris: Vec<Option<CachedTri>>,
    atlases: Vec<CacheAtlas>,
    /// The texels' sample points and which neighbours see each other.
    links: &'a TexelLinks,
}

impl<'a> RadianceCache<'a> {
    /// An empty cache over the layout of `rasters` whose texels start at
    /// `starts` (every lookup misses until [`Self::update`]).
    pub fn new(geom: &Geometry, rasters: &[AtlasRaster], links: &'a TexelLinks, starts: &Results) -> RadianceCache<'a> {
        let mut tris = vec![None; geom.len()];
        for (a, r) in rasters.iter().enumerate() {
            for t in &r.triangles {
                tris[t.tri as usize] = Some(CachedTri {
                    atlas: a as u32,
                    chart: t.chart,
                    tc: t.tc,
                    texel_size: t.texel_size,
                });
            }
        }
        let atlases = rasters
            .iter()
            .zip(starts)
            .map(|(r, st)| CacheAtlas {
                width: r.width,
                height: r.height,
                texels: r
                    .texels
                    .iter()
                    .zip(st)
                    .map(|(t, x)| match (t, x) {
                        (Some(t), Some(x)) => CacheTexel {
                            point: lifted(x, t.texel_size),
                            open: if x.is_open() { t.texel_size } else { 0.0 },
                            ..EMPTY
                        },
                        _ => EMPTY,
                    })
                    .collect(),
            })
            .collect();
        RadianceCache { tris, atlases, links }
    }

    /// Take a finished pass's texels as the cache.
    pub fn update(&mut self, rasters: &[AtlasRaster], results: &PassResults) {
        for ((c, r), res) in self.atlases.iter_mut().zip(rasters).zip(results) {
            for ((t, x), ct) in r.texels.iter().zip(res).zip(&mut c.texels) {
                (ct.value, ct.chart) = match (t, x) {
                    (Some(t), Some(x)) if x.valid && x.value.is_finite() => (x.value, t.chart),
                    _ => (Vec3::ZERO, NONE),
                };
            }
        }
    }

    /// Start loading the texels that [`Self::lookup`] at barycentrics (b1, b2)
    /// of `tri` reads, so that work done between the two hides the load: the
    /// lookups land anywhere in the atlas and miss the caches, and the first
    /// read of a quad was 30 % of a path's time in a demo bake's profile.
    #[inline]
    pub fn prefetch(&self, tri: u32, b1: f32, b2: f32) {
        let Some(Some(t)) = self.tris.get(tri as usize) else {
            return;
        };
        let a = &self.atlases[t.atlas as usize];
        let uv = t.tc[0] * (1.0 - b1 - b2) + t.tc[1] * b1 + t.tc[2] * b2 - Vec2::splat(0.5);
        let (w, h) = (a.width as i64, a.height as i64);
        let x = floor_i64(uv.x).clamp(0, w - 1) as usize;
        let y0 = floor_i64(uv.y);
        for dy in 0..2 {
            let y = (y0 + dy).clamp(0, h - 1) as usize;
            // The quad's two texels of this row (two lines where they straddle one).
            for i in [y * w as usize + x, y * w as usize + (x + 1).min(w as usize - 1)] {
                prefetch(&a.texels[i]);
            }
        }
    }

    /// E/π at barycentrics (b1, b2) of triangle `tri`, hit at `p` with geometric
    /// normal `ng` (facing the ray): bilinear over the valid texels of its chart
    /// round the point that the hit sees (see the module docs); None when there are
    /// none. `rays` counts the visibility ray.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn lookup(
        &self,
        tri: u32,
        b1: f32,
        b2: f32,
        p: Vec3,
        ng: Vec3,
        tracer: &Tracer,
        rays: &mut u64,
    ) -> Option<Vec3> {
        let t = self.tris.get(tri as usize)?.as_ref()?;
        let a = &self.atlases[t.atlas as usize];
        let links = &self.links.atlases[t.atlas as usize];
        // Texel centres sit at half-integers.
        let uv = t.tc[0] * (1.0 - b1 - b2) + t.tc[1] * b1 + t.tc[2] * b2 - Vec2::splat(0.5);
        let (x0, y0) = (floor_i64(uv.x), floor_i64(uv.y));
        let (fx, fy) = (uv.x - x0 as f32, uv.y - y0 as f32);
        let mut quad = [(0usize, 0i64, 0i64, 0.0f32); 4];
        let mut n = 0;
        for (dx, dy, w) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            let (x, y) = (x0 + dx, y0 + dy);
            if x < 0 || y < 0 || x >= a.width as i64 || y >= a.height as i64 {
                continue;
            }
            let i = (y as usize) * a.width as usize + x as usize;
            if a.texels[i].chart == t.chart {
                // A floor on the weight keeps a lone valid texel in use when the
                // point sits exactly on its neighbour's centre.
                quad[n] = (i, x, y, w.max(1e-3));
                n += 1;
            }
        }
        let quad = &quad[..n];
        let &(ni, nx, ny, _) = quad.iter().fold(None, |best: Option<&(usize, i64, i64, f32)>, q| {
            Some(best.map_or(q, |b| if q.3 > b.3 { q } else { b }))
        })?;
        // The hit must see the nearest texel's sample point: with no ray near an
        // open texel, on its plane (see OPEN_REACH).
        let near = &a.texels[ni];
        let e = p - near.point;
        let below = -e.dot(ng);
        let on_plane = near.open > 0.0
            && e.length_squared() <= (OPEN_REACH * near.open).powi(2)
            && (0.0..=2.0 * LIFT * near.open).contains(&below);
        if !on_plane {
            let from = p + ng * (LIFT * t.texel_size);
            *rays += 1;
            if tracer.occluded(from, near.point - from, 1.0) {
                return None;
            }
        }
        let (mut sum, mut wsum) = (Vec3::ZERO, 0.0f32);
        for &(i, x, y, w) in quad {
            if i == ni || links.linked((nx, ny), (x, y)) {
                sum += a.texels[i].value * w;
                wsum += w;
            }
        }
        Some(sum / wsum)
    }
}

#[cfg(test)]
mod tests {
    use super::super::links::{AtlasLinks, DOWN, DOWN_LEFT, DOWN_RIGHT, RIGHT};
    use super::*;

    #[test]
    fn floor_i64_is_the_floor_cast_bit_for_bit() {
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            f32::EPSILON,
            -f32::EPSILON,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            16_777_217.0,
            -16_777_215.5,
            9.3e18,
            -9.3e18,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let spread = (0..200_000u32).map(|k| f32::from_bits(k.wrapping_mul(0x9e37_79b9)));
        let near = (-4096 * 8..4096 * 8).map(|k| k as f32 / 8.0 + 0.0625);
        for x in special.into_iter().chain(spread).chain(near) {
            assert_eq!(floor_i64(x), x.floor() as i64, "x = {x:e}");
        }
    }

    /// Two 4×4 charts side by side with no gutter (chart 0 at x 0..4 = 1.0, chart 1
    /// at x 4..8 = 5.0), one triangle on each covering its chart, and one texel of
    /// chart 0 invalid (holding 100).
    fn two_charts() -> RadianceCache<'static> {
        two_charts_linked(|_| RIGHT | DOWN_LEFT | DOWN | DOWN_RIGHT)
    }

    /// [`two_charts`] with the link bits `bits(texel)`; the texels' sample points
    /// at their centres on z = 0.
    fn two_charts_linked(bits: impl Fn(usize) -> u8) -> RadianceCache<'static> {
        let (w, h) = (8u32, 4u32);
        let mut values = vec![Vec3::ZERO; 32];
        let mut charts = [NONE; 32];
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                (values[i], charts[i]) = if x < 4 { (Vec3::ONE, 0) } else { (Vec3::splat(5.0), 1) };
            }
        }
        // The invalid texel: next to the border, where lookups on chart 0 land.
        values[(2 * w + 3) as usize] = Vec3::splat(100.0);
        charts[(2 * w + 3) as usize] = NONE;
        let tri = |x0: f32, chart| CachedTri {
            atlas: 0,
            chart,
            tc: [Vec2::new(x0, 0.0), Vec2::new(x0 + 4.0, 0.0), Vec2::new(x0, 4.0)],
            texel_size: 1.0,
        };
        let points: Vec<Vec3> = (0..32)
            .map(|i| Vec3::new((i % 8) as f32 + 0.5, (i / 8) as f32 + 0.5, 0.0))
            .collect();
        RadianceCache {
            tris: vec![Some(tri(0.0, 0)), Some(tri(4.0, 1))],
            atlases: vec![CacheAtlas {
                width: w,
                height: h,
                texels: (0..32)
                    .map(|i| CacheTexel {
                        value: values[i],
                        chart: charts[i],
                        point: points[i],
                        open: 0.0,
                    })
                    .collect(),
            }],
            links: Box::leak(Box::new(TexelLinks {
                atlases: vec![AtlasLinks {
                    width: w,
                    points,
                    bits: (0..32).map(bits).collect(),
                    regions: vec![0; 32],
                }],
                rays: 0,
            })),
        }
    }

    /// No geometry: every visibility ray is clear.
    fn open() -> Tracer {
        Tracer::build_subset(&[], |_| true)
    }

    fn close(a: Option<Vec3>, b: f32) -> bool {
        a.is_some_and(|a| (a - Vec3::splat(b)).abs().max_element() <= 1e-5 * b)
    }

    /// A lookup at barycentrics (b1, b2) of `tri` (its point is not needed
    /// without geometry).
    fn at(c: &RadianceCache, tri: u32, b1: f32, b2: f32) -> Option<Vec3> {
        c.lookup(tri, b1, b2, Vec3::ZERO, Vec3::Z, &open(), &mut 0)
    }

    #[test]
    fn lookups_read_only_valid_texels_of_the_hit_triangles_chart() {
        let c = two_charts();
        // Everywhere on each triangle, the border edge and the corner at the
        // invalid texel included: exactly its own chart's value.
        for i in 0..=16 {
            for j in 0..=(16 - i) {
                let (b1, b2) = (i as f32 / 16.0, j as f32 / 16.0);
                assert!(close(at(&c, 0, b1, b2), 1.0), "chart 0 at ({b1}, {b2})");
                assert!(close(at(&c, 1, b1, b2), 5.0), "chart 1 at ({b1}, {b2})");
            }
        }
        // No such triangle, or no triangle in the cache: a miss, not a value.
        assert_eq!(at(&c, 2, 0.2, 0.2), None);
    }

    #[test]
    fn a_chart_with_no_valid_texel_round_the_hit_misses() {
        let mut c = two_charts();
        c.atlases[0].texels.iter_mut().for_each(|t| {
            if t.chart == 0 {
                t.chart = NONE
            }
        });
        assert_eq!(at(&c, 0, 0.3, 0.3), None);
        assert!(close(at(&c, 1, 0.3, 0.3), 5.0));
    }

    #[test]
    fn texels_the_nearest_one_does_not_see_are_not_read() {
        // Texel (1, 1) of chart 0 is behind a wall from texel (0, 1): their link is
        // cut. A lookup between them, nearer (0, 1), reads (0, 1) only.
        let (a, b) = (8, 9);
        let all = RIGHT | DOWN_LEFT | DOWN | DOWN_RIGHT;
        let mut c = two_charts_linked(|i| if i == a { all & !RIGHT } else { all });
        c.atlases[0].texels[b].value = Vec3::splat(50.0);
        // Texel-space (0.8, 1.5): 70 % (0, 1), 30 % (1, 1), and the row below at
        // the weight floor of 1e-3 each.
        let (b1, b2) = (0.8 / 4.0, 1.5 / 4.0);
        assert!(close(at(&c, 0, b1, b2), 1.0));
        // Linked, the same lookup blends them.
        let mut c = two_charts();
        c.atlases[0].texels[b].value = Vec3::splat(50.0);
        assert!(close(at(&c, 0, b1, b2), (0.7 + 0.3 * 50.0 + 0.002) / 1.002));
    }

    #[test]
    fn a_hit_that_does_not_see_the_nearest_texel_misses() {
        // A wall (a large triangle at z = 0.5) between the hit at z = 1 and the
        // texels' sample points at z = 0.
        let wall = [[
            Vec3::new(-100.0, -100.0, 0.5),
            Vec3::new(100.0, -100.0, 0.5),
            Vec3::new(0.0, 100.0, 0.5),
        ]];
        let tracer = Tracer::build_subset(&wall, |_| true);
        let c = two_charts();
        assert_eq!(
            c.lookup(0, 0.3, 0.3, Vec3::new(1.5, 1.5, 1.0), Vec3::Z, &tracer, &mut 0),
            None
        );
        assert!(close(
            c.lookup(0, 0.3, 0.3, Vec3::new(1.5, 1.5, 0.2), Vec3::Z, &tracer, &mut 0),
            1.0
        ));
    }

    #[test]
    fn hits_on_an_open_texels_plane_need_no_visibility_ray() {
        // Texel (1, 1) of chart 0, lifted by LIFT over the floor z = 0, marked
        // open; a wall at x = 1.7 stands next to it (which no open texel has:
        // it makes the skip visible).
        let wall = [[
            Vec3::new(1.7, -100.0, -100.0),
            Vec3::new(1.7, 100.0, -100.0),
            Vec3::new(1.7, 0.0, 100.0),
        ]];
        let tracer = Tracer::build_subset(&wall, |_| true);
        let mut c = two_charts();
        let t = &mut c.atlases[0].texels[9];
        t.point.z = LIFT;
        t.open = 1.0;
        // Texel-space (1.5, 1.5): texel (1, 1) is the nearest.
        let (b1, b2) = (1.5 / 4.0, 1.5 / 4.0);
        let look = |c: &RadianceCache, p: Vec3, ng: Vec3| {
            let mut rays = 0;
            let v = c.lookup(0, b1, b2, p, ng, &tracer, &mut rays);
            (v.is_some(), rays)
        };
        // On the floor within reach: read without a ray.
        assert_eq!(look(&c, Vec3::new(1.9, 1.1, 0.0), Vec3::Z), (true, 0));
        // Past the reach (0.65 texel), off the plane, or on the far face of a
        // thin slab (under the floor, facing down): the ray, which the wall cuts.
        assert_eq!(look(&c, Vec3::new(2.2, 1.5, 0.0), Vec3::Z), (false, 1));
        assert_eq!(look(&c, Vec3::new(1.9, 1.5, -0.2), Vec3::Z), (false, 1));
        assert_eq!(look(&c, Vec3::new(1.9, 1.5, -0.02), Vec3::NEG_Z), (false, 1));
        // Not open: the ray.
        c.atlases[0].texels[9].open = 0.0;
        assert_eq!(look(&c, Vec3::new(1.9, 1.1, 0.0), Vec3::Z), (false, 1));
    }
}
