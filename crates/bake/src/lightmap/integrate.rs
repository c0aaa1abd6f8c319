//! Irradiance at one texel by path tracing (pbrt-v4 §13.4 `PathIntegrator`, here
//! for a Lambertian receiver).
//!
//! The texel stores E/π: the radiance a white Lambertian surface would reflect.
//! So the receiver is treated as a white diffuse surface and each sample estimates
//! L_o = ∫ (1/π) L_i cos θ dω with
//! - cosine-weighted hemisphere sampling (Malley's method, concentric disk);
//! - next-event estimation to every punctual light, to one emissive triangle
//!   chosen by the light tree for this point ([`super::light_tree`]), and to the
//!   environment map, combined with BSDF sampling by the power heuristic (Veach
//!   1997, §9.2);
//! - `bounces` indirect bounces off Lambertian albedo, with Russian roulette after
//!   the second bounce, which keeps the estimator unbiased.
//!
//! Before sampling, the texel's point is *unoccluded* (Godot 4 LightmapGI's
//! `_unocclude`): short rays in the tangent plane that hit a back face within a
//! texel mean the point lies inside geometry (a floor running under a wall), or
//! on a face's plane (a floor ending at a wall), so it moves out past that face.
//! A texel whose first-bounce rays still see more than [`MAX_BACKFACE_FRACTION`]
//! back faces is invalid (Unity's texel validity) and is refilled from valid
//! neighbours of its chart by the dilation stage.

use super::cache::RadianceCache;
use super::directional::L1;
use super::lights::{Cull, Emitters, Punctual, PunctualSample, SceneLights, Sky};
use crate::texel::footprint::Footprint;
use crate::texel::geometry::{BakeMaterial, Geometry};
use crate::texel::raster::TexelSample;
use crate::trace::sample::{PairSampler, TexelSampler, cosine_hemisphere, onb};
use crate::trace::{Tracer, offset_ray_origin};
use glam::{Vec2, Vec3};
use kiln_scene::{LightMode, Scene};
use std::f32::consts::{FRAC_1_PI, PI};

/// Above this fraction of first-hit back faces a texel is invalid (Unity's default
/// "backface tolerance" of 90 % front faces).
pub const MAX_BACKFACE_FRACTION: f32 = 0.1;

/// How far behind a texel's sample point, in texels, its unocclusion rays start
/// (see [`unocclude`]). It equals the distance a moved point ends up in front of
/// the face it moved past, so the lead changes only points nearer than that to a
/// face behind them (on its plane, or rounded behind it): they move to that
/// distance. Points farther off are untouched.
const UNOCCLUDE_LEAD: f32 = 0.01;

/// Everything the integrator reads; shared by all threads.
pub struct Context<'a> {
    pub scene: &'a Scene,
    pub geom: &'a Geometry,
    pub tracer: &'a Tracer,
    pub punctual: &'a [Punctual],
    pub emitters: &'a Emitters,
    pub sky: &'a Sky,
    /// Paths per texel (the cap when sampling adaptively, see [`super::adaptive`]).
    pub samples: u32,
    pub bounces: u32,
    pub seed: u64,
    /// The previous pass's light maps, read at hits instead of tracing on (see
    /// [`super::cache`]); None: full paths.
    pub cache: Option<&'a RadianceCache<'a>>,
    /// A second, independent cache, read by the samples [`Self::second_from`]
    /// selects, so that the two halves of a texel's samples see independent cache
    /// noise and its error estimate includes that noise (see [`super::cache`]).
    pub second: Option<&'a RadianceCache<'a>>,
    /// Samples from this index on read [`Self::second`] (the halves of a fixed
    /// bake); None: the odd ones do (adaptive sampling, whose checkpoints move).
    pub second_from: Option<u32>,
    /// Per atlas, the triangles covering each texel's square: samples start at
    /// points spread over it (`footprint_vertex`). None: every sample
    /// starts at the texel's one sample point.
    pub footprints: Option<&'a [Footprint]>,
    /// Also accumulate each texel's L1 (see [`super::directional`]).
    pub directional: bool,
    /// Mixed lights' direct light at the receiver counts: true in the radiance
    /// cache's passes (the light leaving a surface, all of it, which later
    /// bounces gather), false in the last pass, whose texels the runtime adds
    /// that light to (docs/CONVENTIONS.md, "Mixed lighting").
    pub receiver_mixed: bool,
    /// Count each texel's samples that see each mixed light ([`Punctual::mask`]).
    pub shadowmask: bool,
    /// Which part of each path sample's light to gather (see [`Part`]).
    pub part: Part,
    /// No light reaches anything ([`SceneLights::is_dark`]): every path ends
    /// at its first hit, which the back-face test of texel validity needs, and
    /// whose light is 0 as the rest of the path's would be.
    pub dark: bool,
}

impl<'a> Context<'a> {
    /// A context of full paths with the bake's `lights`: no radiance cache, no
    /// footprints, no L1, and every light counted at the receiver (mixed lights'
    /// direct light too): what probes and the emitter pilot trace.
    pub fn full_paths(
        scene: &'a Scene,
        geom: &'a Geometry,
        tracer: &'a Tracer,
        lights: &'a SceneLights,
        (samples, bounces, seed): (u32, u32, u64),
    ) -> Context<'a> {
        Context {
            scene,
            geom,
            tracer,
            punctual: &lights.punctual,
            emitters: &lights.emitters,
            sky: &lights.sky,
            samples,
            bounces,
            seed,
            cache: None,
            second: None,
            second_from: None,
            footprints: None,
            directional: false,
            receiver_mixed: true,
            shadowmask: false,
            part: Part::All,
            dark: lights.is_dark(),
        }
    }
}

/// The two parts of a path sample's light, which add up to the whole sample
/// exactly (same sampler dimensions), so that sparse indirect light
/// ([`super::sparse`]) can trace them at different texels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Everything.
    All,
    /// The receiver's own direct light: next-event estimation at the receiver,
    /// and what its first BSDF ray sees directly (the sky where it escapes,
    /// MIS-weighted emission where it hits an emitter). Shadows and sky
    /// occlusion live here.
    Direct,
    /// The rest: the light reflected at the first hit (the radiance cache's
    /// value, or the path on from there).
    Indirect,
}

/// What [`Context::surface_light`] measures at a surface point.
pub(crate) struct SurfaceLight {
    /// E/π arriving at the front side.
    pub light: Vec3,
    pub albedo: Vec3,
    pub emission: Vec3,
    pub valid: bool,
}

/// Sampler dimension pair of the point in the texel's footprint (apart from the
/// path's pairs, `depth · 4 + 0…3`).
const FOOTPRINT_PAIR: u32 = 0x00f0_0d00;
/// Points drawn in a texel's square before a sample gives up on its footprint.
const FOOTPRINT_TRIES: u32 = 8;
/// Occlusion rays one sample spends on finding a visible footprint point.
const FOOTPRINT_RAYS: u32 = 2;

/// Shadow rays not traced because a light could not reach the shading point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Culled {
    /// Beyond the light's KHR_lights_punctual `range`.
    pub range: u64,
    /// Outside a spot light's outer cone.
    pub cone: u64,
    /// The light is below the surface's horizon.
    pub behind: u64,
}

impl Culled {
    fn add(&mut self, c: Cull) {
        match c {
            Cull::Range => self.range += 1,
            Cull::Cone => self.cone += 1,
            Cull::Behind => self.behind += 1,
        }
    }

    pub fn merge(&mut self, o: &Culled) {
        self.range += o.range;
        self.cone += o.cone;
        self.behind += o.behind;
    }

    pub fn total(&self) -> u64 {
        self.range + self.cone + self.behind
    }
}

/// One texel: its result so far, and the state to trace more samples into it.
#[derive(Debug, Clone, Copy)]
pub struct TexelResult {
    /// E/π, linear RGB: the running mean of the samples.
    pub value: Vec3,
    /// The running mean of the samples' L1 (zero unless the context is
    /// directional; see [`super::directional`]).
    pub l1: L1,
    pub valid: bool,
    /// Rays traced for this texel.
    pub rays: u64,
    /// The sample point was moved out of geometry.
    pub unoccluded: bool,
    /// Samples dropped because they were not finite.
    pub dropped: u32,
    /// Path samples traced.
    pub samples: u32,
    pub culled: Culled,
    /// The mean at the last checkpoint (half the samples in a fixed bake) and
    /// the sample count it had.
    half: Vec3,
    half_samples: u32,
    v0: Vertex,
    /// Nothing lies within reach of the texel's square around `v0` (the texel
    /// samples its centre and no unocclusion ray hit anything): footprint points
    /// need no visibility ray.
    open: bool,
    kept: u32,
    backfaces: u32,
    filtered_err2: Option<f32>,
    bias2: f32,
    /// Per shadow-mask channel: samples whose start sees the channel's light.
    visible: [u32; 4],
}

impl TexelResult {
    /// The texel's unoccluded fraction of the light of each shadow-mask channel
    /// (0 where it has no samples).
    pub fn mask(&self) -> [f32; 4] {
        let n = self.samples.max(1) as f32;
        self.visible.map(|v| v as f32 / n)
    }

    /// Remember the current mean as the checkpoint [`Self::err2`] compares against.
    pub fn checkpoint(&mut self) {
        self.half = self.value;
        self.half_samples = self.samples;
    }

    /// The texel's sample point and shading normal (after unocclusion).
    pub fn point(&self) -> (Vec3, Vec3) {
        (self.v0.p, self.v0.n)
    }

    /// Whether the texel is open (see the field `open`): its sample point is
    /// its centre and no unocclusion ray met geometry.
    pub(crate) fn is_open(&self) -> bool {
        self.open
    }

    /// The means of the two parts of the texel's samples, before and after the
    /// checkpoint (independent estimates of its value), and the number of samples
    /// in each.
    pub fn halves(&self) -> ((Vec3, u32), (Vec3, u32)) {
        let (m, n) = (self.half_samples, self.samples);
        if n <= m {
            return ((self.value, n), (self.value, 0));
        }
        let b = (self.value * n as f32 - self.half * m as f32) / (n - m) as f32;
        ((self.half, m), (b, n - m))
    }

    /// Replace the value by a filtered one, with the estimated squared noise (RGB)
    /// of the filtered value, which [`Self::err2`] then returns, and an estimate
    /// of the squared bias the filter adds to [`Self::bias2`] (see the denoise
    /// module; a sparse bake's interpolation bias stays in it).
    pub fn set_filtered(&mut self, value: Vec3, noise2: f32, bias2: f32) {
        self.value = value;
        self.filtered_err2 = Some(noise2);
        self.bias2 += bias2;
    }

    /// The checkpoint's mean (see [`Self::checkpoint`]).
    pub fn half_mean(&self) -> Vec3 {
        self.half
    }

    /// Add light traced or interpolated apart from this texel's samples (the
    /// indirect part of [`super::sparse`]): its mean, its checkpoint mean (at
    /// half of its own samples, as this texel's is), its L1, the rays it took and
    /// an estimate of its squared bias.
    pub(crate) fn add_part(&mut self, value: Vec3, half: Vec3, l1: L1, rays: u64, bias2: f32) {
        self.value += value;
        self.half += half;
        self.l1 = self.l1 + l1;
        self.rays += rays;
        self.bias2 += bias2;
    }

    /// The filter's estimated squared bias (RGB), 0 when not filtered: estimated
    /// per group of texels and spread over them, so only sums are meaningful.
    pub fn bias2(&self) -> f32 {
        self.bias2
    }

    /// Bytes of one traced texel in a partial bake ([`Self::write_record`]).
    pub const RECORD_BYTES: usize = 4 * 3 * 8 + 8 * 4 + 4 * 10 + 3;

    /// Append the texel as traced (before denoising: no filtered estimate) to
    /// `out`, little-endian, every float as its bits: a partial bake's record
    /// (see [`super::part`]), read back bit for bit by [`Self::read_record`].
    pub fn write_record(&self, out: &mut Vec<u8>) {
        debug_assert!(self.filtered_err2.is_none(), "records are written before denoising");
        let vecs = [
            self.value, self.l1.x, self.l1.y, self.l1.z, self.half, self.v0.p, self.v0.n, self.v0.ng,
        ];
        for v in vecs {
            for c in v.to_array() {
                out.extend_from_slice(&c.to_bits().to_le_bytes());
            }
        }
        for n in [self.rays, self.culled.range, self.culled.cone, self.culled.behind] {
            out.extend_from_slice(&n.to_le_bytes());
        }
        let words = [
            self.dropped,
            self.samples,
            self.half_samples,
            self.kept,
            self.backfaces,
            self.bias2.to_bits(),
            self.visible[0],
            self.visible[1],
            self.visible[2],
            self.visible[3],
        ];
        for n in words {
            out.extend_from_slice(&n.to_le_bytes());
        }
        out.extend_from_slice(&[self.valid as u8, self.unoccluded as u8, self.open as u8]);
    }

    /// The texel [`Self::write_record`] wrote into `b` ([`Self::RECORD_BYTES`]
    /// long). None: the record is not one (a flag byte other than 0 or 1, a
    /// non-finite float, or fewer samples than its checkpoint).
    pub fn read_record(b: &[u8]) -> Option<TexelResult> {
        let b: &[u8; Self::RECORD_BYTES] = b.try_into().ok()?;
        let word = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let float = |i: usize| f32::from_bits(word(i));
        let vec = |k: usize| Vec3::new(float(12 * k), float(12 * k + 4), float(12 * k + 8));
        let long = |k: usize| u64::from(word(96 + 8 * k)) | (u64::from(word(100 + 8 * k)) << 32);
        let small = |k: usize| word(128 + 4 * k);
        let flag = |k: usize| match b[168 + k] {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        };
        let r = TexelResult {
            value: vec(0),
            l1: L1 {
                x: vec(1),
                y: vec(2),
                z: vec(3),
            },
            half: vec(4),
            v0: Vertex {
                p: vec(5),
                n: vec(6),
                ng: vec(7),
            },
            rays: long(0),
            culled: Culled {
                range: long(1),
                cone: long(2),
                behind: long(3),
            },
            dropped: small(0),
            samples: small(1),
            half_samples: small(2),
            kept: small(3),
            backfaces: small(4),
            bias2: f32::from_bits(small(5)),
            visible: [small(6), small(7), small(8), small(9)],
            valid: flag(0)?,
            unoccluded: flag(1)?,
            open: flag(2)?,
            filtered_err2: None,
        };
        let finite = (0..8).all(|k| vec(k).is_finite()) && r.bias2.is_finite();
        let counts = r.half_samples <= r.samples && r.kept <= r.samples && r.visible.iter().all(|v| *v <= r.samples);
        (finite && counts).then_some(r)
    }

    /// A texel with a given value, checkpoint mean (at half of `samples`), point and
    /// normal, for tests of the stages after tracing.
    #[cfg(test)]
    pub(crate) fn synthetic(value: Vec3, half: Vec3, samples: u32, p: Vec3, n: Vec3, valid: bool) -> TexelResult {
        TexelResult {
            value,
            l1: L1::ZERO,
            valid,
            rays: 0,
            unoccluded: false,
            dropped: 0,
            samples,
            culled: Culled::default(),
            half,
            half_samples: samples / 2,
            v0: Vertex { p, n, ng: n },
            open: false,
            kept: samples,
            backfaces: 0,
            filtered_err2: None,
            bias2: 0.0,
            visible: [0; 4],
        }
    }

    /// Estimated squared error of `value` (RGB): |I_n − I_{n/2}|², the change since
    /// the checkpoint at half the samples.
    ///
    /// For independent samples I_n − I_{n/2} = (I_B − I_A)/2 over the two halves A
    /// and B, whose variance is exactly that of I_n, so this is an unbiased
    /// (single-sample, noisy) estimate of the squared error. For the Owen-scrambled
    /// Sobol sampler each half is itself a net and the error falls faster than
    /// 1/√n, so it estimates the error at n/2: conservative. Unlike the sample
    /// variance it sees that faster convergence (the "half buffer" of Cycles'
    /// adaptive sampling; Dammertz et al. 2010).
    /// With the checkpoint at m ≠ n/2 samples the difference is rescaled by
    /// m/(n − m), which keeps it unbiased for independent samples
    /// (Var(I_n − I_m) = σ²(1/m − 1/n)).
    /// The two halves of a net are negatively correlated, so on low-dimensional
    /// light this reads high: 1.43–1.62× the measured error on the emissive
    /// sphere, 1.01–1.07× on the demo, the box and the furnace; the bake's
    /// estimate and adaptive sampling calibrate it against the noise between
    /// neighbouring texels ([`super::calibrate`]; docs/CONVENTIONS.md, "Estimated
    /// error", with the corrections tried and not kept).
    ///
    /// After denoising, the filtered value's own estimate (see [`Self::set_filtered`]).
    pub fn err2(&self) -> f32 {
        if let Some(e) = self.filtered_err2 {
            return e;
        }
        let (m, n) = (self.half_samples as f32, self.samples as f32);
        if n <= m {
            return 0.0;
        }
        (self.value - self.half).length_squared() * (m / (n - m)).max(1.0 / n)
    }
}

/// Work counted while tracing one texel.
#[derive(Default)]
struct Counts {
    rays: u64,
    culled: Culled,
    /// Per shadow-mask channel: samples that see its light.
    visible: [u32; 4],
}

#[inline]
fn power_heuristic(pa: f32, pb: f32) -> f32 {
    let (a, b) = (pa * pa, pb * pb);
    if a + b > 0.0 && (a + b).is_finite() {
        a / (a + b)
    } else if pa.is_infinite() {
        1.0
    } else {
        0.0
    }
}

/// Move a texel's sample point out of geometry it lies inside (see module
/// docs); and whether any of its rays met anything at all.
///
/// Each ray starts [`UNOCCLUDE_LEAD`] of a texel behind the point, so that a
/// point lying on another surface's plane (a floor texel at the foot of a
/// wall, its sample point on the wall's plane) meets that surface's back face
/// at a distance the tracer resolves, instead of at t ≈ 0, where rounding
/// decided hit or miss. Such points then always move off the wall; before,
/// a change in the last bit of a ray direction flipped the decision along
/// the demo's floor–wall corners, and with it those texels' light by up to
/// 4× (hemisphere rays leaving a point on the wall's plane cross the wall
/// or not by rounding as well).
fn unocclude(tracer: &Tracer, geom: &Geometry, v: Vertex, texel_size: f32, rays: &mut u64) -> (Option<Vec3>, bool) {
    let (t, b) = onb(v.ng);
    let origin = offset_ray_origin(v.p, v.ng);
    let lead = UNOCCLUDE_LEAD * texel_size;
    let reach = 0.75 * texel_size;
    let mut best: Option<(f32, Vec3, Vec3)> = None;
    let mut near = false;
    for k in 0..8 {
        let (s, c) = (k as f32 * PI / 4.0).sin_cos();
        let dir = t * c + b * s;
        *rays += 1;
        if let Some(h) = tracer.closest_hit(origin - dir * lead, dir, lead + reach) {
            near = true;
            let sh = &geom.shading[h.tri as usize];
            let single = !geom.materials[sh.material as usize].double_sided;
            if single && dir.dot(sh.ng) > 0.0 && best.is_none_or(|(bt, _, _)| h.t < bt) {
                best = Some((h.t, dir, sh.ng));
            }
        }
    }
    let moved = best.map(|(t, dir, ng)| {
        // Just past the back face, a hundredth of a texel into open space.
        let p = origin + dir * (t - lead) + ng * (0.01 * texel_size);
        offset_ray_origin(p, ng)
    });
    (moved, near)
}

/// A shading point: position, shading normal and geometric normal on the side the
/// light arrives from.
#[derive(Debug, Clone, Copy)]
struct Vertex {
    p: Vec3,
    n: Vec3,
    ng: Vec3,
}

impl Context<'_> {
    fn texture(&self, tex: Option<usize>, uv: Vec2) -> Vec3 {
        tex.and_then(|t| self.scene.textures.get(t))
            .map_or(Vec3::ONE, |t| t.sample_bilinear(uv).truncate())
    }

    fn albedo(&self, m: &BakeMaterial, tri: u32, b1: f32, b2: f32) -> Vec3 {
        if m.albedo_texture.is_none() {
            return m.albedo;
        }
        (m.albedo * self.texture(m.albedo_texture, self.geom.uv0(tri, b1, b2))).clamp(Vec3::ZERO, Vec3::ONE)
    }

    fn emission(&self, m: &BakeMaterial, tri: u32, b1: f32, b2: f32) -> Vec3 {
        if m.emission == Vec3::ZERO {
            return Vec3::ZERO;
        }
        if m.emission_texture.is_none() {
            return m.emission;
        }
        m.emission * self.texture(m.emission_texture, self.geom.uv0(tri, b1, b2))
    }

    /// Move a texel's sample point out of geometry it lies inside (see
    /// [`unocclude`]).
    fn unocclude(&self, v: Vertex, texel_size: f32, rays: &mut u64) -> (Option<Vec3>, bool) {
        unocclude(self.tracer, self.geom, v, texel_size, rays)
    }

    /// Next-event estimation of every punctual light at `v` (shadow rays from
    /// `origin`); at the texel's own vertex (`receiver`) of the last pass a mixed
    /// light only counts towards the shadow mask.
    fn punctual_direct(
        &self,
        v: Vertex,
        origin: Vec3,
        f: Vec3,
        receiver: bool,
        counts: &mut Counts,
        mut dir: Option<&mut L1>,
    ) -> Vec3 {
        let mut l = Vec3::ZERO;
        for light in self.punctual {
            if light.mode == LightMode::Mixed && receiver && !self.receiver_mixed {
                // The runtime draws this light here; the shadow mask keeps its
                // visibility.
                if let Some(ch) = light.mask.filter(|_| self.shadowmask) {
                    counts.visible[ch as usize] += self.sees(light, v, origin, &mut counts.rays) as u32;
                }
                continue;
            }
            let rays = &mut counts.rays;
            let ls = match light.sample(v.p) {
                Ok(ls) => ls,
                Err(c) => {
                    counts.culled.add(c);
                    continue;
                }
            };
            let cos = v.n.dot(ls.wi);
            if cos <= 0.0 || v.ng.dot(ls.wi) <= 0.0 {
                counts.culled.add(Cull::Behind);
                continue;
            }
            *rays += 1;
            if self.unshadowed(light, &ls, origin) {
                let c = f * ls.irradiance * cos;
                l += c;
                if let Some(d) = dir.as_deref_mut() {
                    d.add(c, ls.wi);
                }
            }
        }
        l
    }

    /// Next-event estimation at `v` (its rays from `origin`, `v`'s offset
    /// point) for all light types; `f` is throughput × BRDF. With `dir`, each
    /// light's contribution is also added to it along the direction it
    /// arrives from. `root`: the light tree's root branch, taken at a point
    /// nearby (see [`Emitters::root_at`]), or None to take it at `v`.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn direct(
        &self,
        v: Vertex,
        origin: Vec3,
        f: Vec3,
        sampler: &TexelSampler,
        (s, pair, receiver, root): (u32, u32, bool, Option<f32>),
        counts: &mut Counts,
        mut dir: Option<&mut L1>,
    ) -> Vec3 {
        let mut l = self.punctual_direct(v, origin, f, receiver, counts, dir.as_deref_mut());
        let rays = &mut counts.rays;
        let (u, ub) = (sampler.get_2d(s, pair + 2)[0], sampler.get_2d(s, pair + 1));
        if let Some((tri, b1, b2, pdf_area)) = self.emitters.pick(u, ub, v.p, v.n, root) {
            let y = self.geom.point(tri, b1, b2);
            let sh = &self.geom.shading[tri as usize];
            let m = &self.geom.materials[sh.material as usize];
            let d = y - v.p;
            let d2 = d.length_squared();
            let wi = d / d2.sqrt();
            let mut cos_l = -sh.ng.dot(wi);
            if m.double_sided {
                cos_l = cos_l.abs();
            }
            let cos = v.n.dot(wi);
            if cos_l > 0.0 && cos > 0.0 && v.ng.dot(wi) > 0.0 && d2 > 0.0 {
                // Where the emitter is only partly there, a BSDF ray finds it
                // only that often (`alpha`).
                let le = self.emission(m, tri, b1, b2) * super::alpha::coverage(self.scene, self.geom, m, tri, b1, b2);
                let pdf_l = pdf_area * d2 / cos_l;
                if le != Vec3::ZERO && pdf_l > 0.0 {
                    let toward = if sh.ng.dot(wi) < 0.0 { sh.ng } else { -sh.ng };
                    let target = offset_ray_origin(y, toward);
                    *rays += 1;
                    if !self.tracer.occluded(origin, target - origin, 1.0) {
                        // Rays pass through non-casters, so only light sampling sees them.
                        let casts = self.scene.instances[self.geom.source[tri as usize].instance as usize]
                            .flags
                            .cast_shadows;
                        let w = if casts {
                            power_heuristic(pdf_l, cos * FRAC_1_PI)
                        } else {
                            1.0
                        };
                        let c = f * le * (cos * w / pdf_l);
                        l += c;
                        if let Some(d) = dir.as_deref_mut() {
                            d.add(c, wi);
                        }
                    }
                }
            }
        }
        if let Sky::Map(m) = self.sky
            && let Some((wi, le, pdf_l)) = m.sample(sampler.get_2d(s, pair + 3))
        {
            let cos = v.n.dot(wi);
            if cos > 0.0 && v.ng.dot(wi) > 0.0 && le != Vec3::ZERO {
                *rays += 1;
                if !self.tracer.occluded(origin, wi, f32::INFINITY) {
                    let w = power_heuristic(pdf_l, cos * FRAC_1_PI);
                    let c = f * le * (cos * w / pdf_l);
                    l += c;
                    if let Some(d) = dir {
                        d.add(c, wi);
                    }
                }
            }
        }
        l
    }

    /// Whether `v` sees the punctual `light` (one shadow ray; no ray where the
    /// light's range or cone ends before `v`, which counts as seeing it, or
    /// where `v` faces away from it, which does not): a shadow-mask sample.
    fn sees(&self, light: &Punctual, v: Vertex, origin: Vec3, rays: &mut u64) -> bool {
        let Ok(ls) = light.sample(v.p) else {
            return true;
        };
        if v.ng.dot(ls.wi) <= 0.0 {
            return false;
        }
        *rays += 1;
        self.unshadowed(light, &ls, origin)
    }

    /// The shadow ray from `origin` towards the punctual `light` (sampled as
    /// `ls`) is clear: up to the light's position, or unbounded for a
    /// directional light.
    fn unshadowed(&self, light: &Punctual, ls: &PunctualSample, origin: Vec3) -> bool {
        let tmax = if ls.dist.is_finite() {
            (light.position - origin).length()
        } else {
            f32::INFINITY
        };
        !self.tracer.occluded(origin, ls.wi, tmax)
    }

    /// Bake one texel of atlas `atlas` at (x, y) with [`Context::samples`] paths.
    pub fn bake_texel(&self, ts: &TexelSample, atlas: u32, x: u32, y: u32) -> TexelResult {
        self.bake_from(self.start_texel(ts), atlas, x, y)
    }

    /// Bake a texel from its [`Self::start_texel`] (which passes of the radiance
    /// cache share: unocclusion depends on the geometry alone).
    pub fn bake_from(&self, r: TexelResult, atlas: u32, x: u32, y: u32) -> TexelResult {
        self.bake_halves(r, atlas, x, y, self.samples)
    }

    /// Samples `0..n` of a texel from its [`Self::start_texel`], with the
    /// checkpoint at n/2: [`Self::trace_texel`] twice, from one sampler.
    pub fn bake_halves(&self, mut r: TexelResult, atlas: u32, x: u32, y: u32, n: u32) -> TexelResult {
        let sampler = TexelSampler::new(self.seed, atlas, x, y);
        self.trace_with(&sampler, &mut r, atlas, (x, y), n / 2);
        r.checkpoint();
        self.trace_with(&sampler, &mut r, atlas, (x, y), n);
        r
    }

    /// A texel with no samples yet: its sample point, unoccluded.
    pub fn start_texel(&self, ts: &TexelSample) -> TexelResult {
        let mut counts = Counts::default();
        let (p, n) = self.geom.surface(ts.tri, ts.b1, ts.b2);
        let ng = self.geom.shading[ts.tri as usize].ng;
        let n = if n.dot(ng) > 0.0 { n } else { ng };
        let mut v0 = Vertex { p, n, ng };
        let (moved, near) = self.unocclude(v0, ts.texel_size, &mut counts.rays);
        if let Some(p) = moved {
            v0.p = p;
        }
        TexelResult {
            value: Vec3::ZERO,
            l1: L1::ZERO,
            valid: true,
            rays: counts.rays,
            unoccluded: moved.is_some(),
            dropped: 0,
            samples: 0,
            culled: Culled::default(),
            half: Vec3::ZERO,
            half_samples: 0,
            v0,
            open: !near && ts.at_centre(),
            kept: 0,
            backfaces: 0,
            filtered_err2: None,
            bias2: 0.0,
            visible: [0; 4],
        }
    }

    /// Trace samples `r.samples..until` of the texel at (x, y) of `atlas`. Sample
    /// indices continue where they stopped, so a texel traced in steps is
    /// bit-identical to one traced at once.
    pub fn trace_texel(&self, r: &mut TexelResult, atlas: u32, x: u32, y: u32, until: u32) {
        self.trace_with(&TexelSampler::new(self.seed, atlas, x, y), r, atlas, (x, y), until);
    }

    /// [`Self::trace_texel`] with the texel's sampler made by the caller.
    fn trace_with(&self, sampler: &TexelSampler, r: &mut TexelResult, atlas: u32, (x, y): (u32, u32), until: u32) {
        let mut counts = Counts::default();
        let footprint = self.footprints.map(|f| &f[atlas as usize]);
        // Where the footprint's visibility rays start: the texel's own point.
        let from = offset_ray_origin(r.v0.p, r.v0.ng);
        // The footprint's first draw, which almost every sample takes.
        let first = sampler.pair(FOOTPRINT_PAIR);
        // The light tree's root branch for every sample's light choice at
        // the receiver, taken once at the texel's own point: the samples
        // start within its square, where it hardly changes, and it was two
        // importance evaluations a sample (pbrt's `LightBounds::Importance`,
        // with five square roots), most of the tree's cost in a bake whose
        // radiance cache ends most paths at their first hit. Light choice and
        // MIS weights use the same branch, so the estimate stays unbiased.
        let root = self.emitters.root_at(r.v0.p, r.v0.n);
        for s in r.samples..until {
            let v = match footprint {
                Some(f) => self.footprint_vertex(r.v0, from, r.open, f, (x, y), (sampler, &first), s, &mut counts.rays),
                None => r.v0,
            };
            let mut l1 = L1::ZERO;
            let (l, back) = self.path((v, root), sampler, s, &mut counts, self.directional.then_some(&mut l1));
            r.backfaces += back as u32;
            if l.is_finite() && l1.is_finite() {
                // Running mean.
                r.kept += 1;
                r.value += (l - r.value) / r.kept as f32;
                if self.directional {
                    r.l1 = r.l1 + (l1 - r.l1) * (1.0 / r.kept as f32);
                }
            } else {
                r.dropped += 1;
            }
        }
        r.samples = r.samples.max(until);
        r.rays += counts.rays;
        r.culled.merge(&counts.culled);
        for (v, c) in r.visible.iter_mut().zip(counts.visible) {
            *v += c;
        }
        r.valid = (r.backfaces as f32) <= MAX_BACKFACE_FRACTION * r.samples as f32;
    }

    /// Where sample `s` of texel (x, y) starts: a point of the texel's square
    /// (stratified over samples) on its chart's triangle there, that the
    /// texel's own unoccluded point `v0` sees. Points outside the chart or
    /// hidden from `v0` (under a wall standing on a floor) are drawn again, up
    /// to [`FOOTPRINT_TRIES`] points and [`FOOTPRINT_RAYS`] occlusion rays; only
    /// then does the sample start at `v0`. So the texel averages over the part
    /// of its square that its chart covers and that lies outside geometry; `v0`,
    /// which may sit on the chart's boundary where walls meet, takes almost no
    /// samples (falling back to it at once let light through the corner of the
    /// demo's room into an otherwise valid texel: a 5.9× firefly).
    ///
    /// An `open` texel (its point is the texel centre, and none of the eight
    /// unocclusion rays of ¾ texel met anything) skips the visibility ray: the
    /// square lies within their reach (≤ 0.71 texel from the centre). Only
    /// geometry thinner than the 45° gap between those rays (0.77 × its distance)
    /// standing on the texel could be missed; the samples under it then see its
    /// inside, darkening the texel by at most the area it covers. This saves
    /// one ray per sample on most texels (the demo's default bake: 29.3 s with
    /// the ray on every sample, 21.97 s without footprints).
    ///
    /// `from` is `v0`'s ray origin (the caller's, once for all samples), and
    /// `first` the sampler's pair [`FOOTPRINT_PAIR`], its seeds derived once
    /// for all samples.
    #[allow(clippy::too_many_arguments)]
    fn footprint_vertex(
        &self,
        v0: Vertex,
        from: Vec3,
        open: bool,
        f: &Footprint,
        (x, y): (u32, u32),
        (sampler, first): (&TexelSampler, &PairSampler),
        s: u32,
        rays: &mut u64,
    ) -> Vertex {
        let mut traced = 0;
        for k in 0..FOOTPRINT_TRIES {
            let u = if k == 0 {
                first.get(s)
            } else {
                sampler.get_2d(s, FOOTPRINT_PAIR + k)
            };
            let Some((tri, b1, b2)) = f.locate(x, y, u) else {
                continue;
            };
            let (p, n) = self.geom.surface(tri, b1, b2);
            // As `start_texel` takes the texel's own point: the front side.
            let ng = self.geom.shading[tri as usize].ng;
            let n = if n.dot(ng) > 0.0 { n } else { ng };
            if open {
                return Vertex { p, n, ng };
            }
            let to = offset_ray_origin(p, ng);
            *rays += 1;
            if !self.tracer.occluded(from, to - from, 1.0) {
                return Vertex { p, n, ng };
            }
            traced += 1;
            if traced == FOOTPRINT_RAYS {
                break;
            }
        }
        v0
    }

    /// MIS weight of emission a BSDF ray from `v` along `wo` (pdf `pdf_b`)
    /// hit at `h`, against light sampling as `direct` would have chosen that
    /// triangle from `v` (with the same `root`).
    fn emission_weight(&self, v: Vertex, wo: Vec3, pdf_b: f32, h: &crate::trace::Hit, root: Option<f32>) -> f32 {
        let pdf_area = self.emitters.pdf_area(h.tri, (h.b1, h.b2), v.p, v.n, root);
        if pdf_area > 0.0 {
            let cos_l = wo.dot(self.geom.shading[h.tri as usize].ng).abs();
            power_heuristic(pdf_b, pdf_area * h.t * h.t / cos_l)
        } else {
            1.0
        }
    }

    /// The radiance cache sample `s` reads (see [`Context::second`]).
    fn cache_for(&self, s: u32) -> Option<&RadianceCache<'_>> {
        match (self.cache, self.second) {
            (Some(a), Some(b)) => Some(if self.second_from.map_or(s % 2 == 1, |f| s >= f) {
                b
            } else {
                a
            }),
            (a, _) => a,
        }
    }

    /// Radiance arriving at the free point `p` from direction `wo` (a light
    /// probe's sample `s`, sampler pairs from 0 as a path's): the sky where
    /// the ray escapes, else the hit's emission plus its albedo × the E/π a
    /// path from it gathers with this context's bounces. Returns (radiance,
    /// distance to the hit or ∞, the hit is a single-sided back face, rays).
    pub(crate) fn incident(
        &self,
        p: Vec3,
        wo: Vec3,
        sampler: &TexelSampler,
        s: u32,
        reflect: bool,
    ) -> (Vec3, f32, bool, u64) {
        let mut counts = Counts::default();
        counts.rays += 1;
        let Some(h) = self.tracer.closest_hit(p, wo, f32::INFINITY) else {
            return (self.sky.eval(wo), f32::INFINITY, false, counts.rays);
        };
        let sh = &self.geom.shading[h.tri as usize];
        let m = &self.geom.materials[sh.material as usize];
        let front = wo.dot(sh.ng) < 0.0;
        if !front && !m.double_sided {
            return (Vec3::ZERO, h.t, true, counts.rays);
        }
        let mut l = self.emission(m, h.tri, h.b1, h.b2);
        let albedo = self.albedo(m, h.tri, h.b1, h.b2);
        if reflect && albedo != Vec3::ZERO {
            let v = self.hit_vertex(&h, front);
            l += albedo * self.path((v, None), sampler, s, &mut counts, None).0;
        }
        (l, h.t, false, counts.rays)
    }

    /// A pilot estimate at the front side of triangle `tri` at (b1, b2) (see
    /// [`super::pilot`]): E/π there from path samples `0..n` of `sampler`, the
    /// surface's albedo and emission, and whether the point is valid as a texel
    /// is (at most [`MAX_BACKFACE_FRACTION`] of its first rays hit back faces).
    pub(crate) fn surface_light(&self, tri: u32, b1: f32, b2: f32, sampler: &TexelSampler, n: u32) -> SurfaceLight {
        let (p, ns) = self.geom.surface(tri, b1, b2);
        let sh = &self.geom.shading[tri as usize];
        let v = Vertex {
            p,
            n: if ns.dot(sh.ng) > 0.0 { ns } else { sh.ng },
            ng: sh.ng,
        };
        let mut counts = Counts::default();
        let (mut sum, mut kept, mut back) = (Vec3::ZERO, 0u32, 0u32);
        for s in 0..n {
            let (l, b) = self.path((v, None), sampler, s, &mut counts, None);
            back += b as u32;
            if l.is_finite() {
                sum += l;
                kept += 1;
            }
        }
        let m = &self.geom.materials[sh.material as usize];
        SurfaceLight {
            light: sum / kept.max(1) as f32,
            albedo: self.albedo(m, tri, b1, b2),
            emission: self.emission(m, tri, b1, b2),
            valid: kept > 0 && back as f32 <= MAX_BACKFACE_FRACTION * n as f32,
        }
    }

    /// The path vertex at hit `h`, on the side the ray came from (`front`):
    /// the normals flipped to that side, the shading normal no further than
    /// the geometric one's hemisphere.
    fn hit_vertex(&self, h: &crate::trace::Hit, front: bool) -> Vertex {
        let (p, ng) = self.hit_point(h, front);
        self.hit_vertex_at(h, front, p, ng)
    }

    /// [`Self::hit_vertex`]'s position and geometric normal alone (what a
    /// radiance-cache lookup reads), without the shading normal.
    fn hit_point(&self, h: &crate::trace::Hit, front: bool) -> (Vec3, Vec3) {
        let ng = self.geom.shading[h.tri as usize].ng;
        (self.geom.point(h.tri, h.b1, h.b2), if front { ng } else { -ng })
    }

    /// [`Self::hit_vertex`] from its [`Self::hit_point`].
    fn hit_vertex_at(&self, h: &crate::trace::Hit, front: bool, p: Vec3, ng: Vec3) -> Vertex {
        let n = self.geom.normal(h.tri, h.b1, h.b2);
        let n = if front { n } else { -n };
        Vertex {
            p,
            n: if n.dot(ng) > 0.0 { n } else { ng },
            ng,
        }
    }

    /// Radiance arriving at the free point `p` from direction `wo`, as a
    /// reflection probe sees it (sample `s`): the sky where the ray escapes, else
    /// the hit's emission plus its albedo × E/π, where E/π is what `lit` reads
    /// from the finished light maps at a front face of a light-mapped triangle
    /// (plus the mixed lights' direct light there, which those light maps leave
    /// to the runtime), and elsewhere what a path from the hit gathers, as in
    /// [`Self::incident`]. Single-sided back faces are black. Returns (radiance, rays).
    pub(crate) fn seen(
        &self,
        p: Vec3,
        wo: Vec3,
        sampler: &TexelSampler,
        s: u32,
        lit: &dyn Fn(u32, f32, f32) -> Option<Vec3>,
    ) -> (Vec3, u64) {
        let mut counts = Counts::default();
        counts.rays += 1;
        let Some(h) = self.tracer.closest_hit(p, wo, f32::INFINITY) else {
            return (self.sky.eval(wo), counts.rays);
        };
        let sh = &self.geom.shading[h.tri as usize];
        let m = &self.geom.materials[sh.material as usize];
        let front = wo.dot(sh.ng) < 0.0;
        if !front && !m.double_sided {
            return (Vec3::ZERO, counts.rays);
        }
        let mut l = self.emission(m, h.tri, h.b1, h.b2);
        let albedo = self.albedo(m, h.tri, h.b1, h.b2);
        if albedo == Vec3::ZERO {
            return (l, counts.rays);
        }
        let v = self.hit_vertex(&h, front);
        match lit(h.tri, h.b1, h.b2).filter(|_| front) {
            Some(e) => {
                l += albedo * e;
                let origin = offset_ray_origin(v.p, v.ng);
                for light in self.punctual.iter().filter(|l| l.mode == LightMode::Mixed) {
                    let Ok(ls) = light.sample(v.p) else { continue };
                    let cos = v.n.dot(ls.wi);
                    if cos > 0.0 && v.ng.dot(ls.wi) > 0.0 {
                        counts.rays += 1;
                        if self.unshadowed(light, &ls, origin) {
                            l += albedo * ls.irradiance * (cos * FRAC_1_PI);
                        }
                    }
                }
            }
            None => l += albedo * self.path((v, None), sampler, s, &mut counts, None).0,
        }
        (l, counts.rays)
    }

    /// Whether `origin` sees punctual light `light` (sampled there as `ls`).
    pub(crate) fn sees_from(&self, light: &Punctual, ls: &PunctualSample, origin: Vec3) -> bool {
        self.unshadowed(light, ls, origin)
    }

    /// BSDF sampling at `v` (its ray from `origin`, `v`'s offset point) with
    /// sampler pair `pair` of sample `s`: f·cos/pdf = albedo for a Lambertian
    /// surface. Returns the direction, its cosine to the shading normal, and
    /// None where it leaves below the surface, else its closest hit (None
    /// inside: it escapes), whose texels in `cache` start loading (see
    /// [`RadianceCache::prefetch`]).
    fn bsdf_ray(
        &self,
        v: Vertex,
        origin: Vec3,
        sampler: &TexelSampler,
        (s, pair): (u32, u32),
        cache: Option<&RadianceCache<'_>>,
        counts: &mut Counts,
    ) -> (Vec3, f32, Option<Option<crate::trace::Hit>>) {
        let (t, b) = onb(v.n);
        let local = cosine_hemisphere(sampler.get_2d(s, pair));
        let wo = t * local.x + b * local.y + v.n * local.z;
        if v.ng.dot(wo) <= 0.0 || local.z <= 0.0 {
            return (wo, local.z, None);
        }
        counts.rays += 1;
        let hit = self.tracer.closest_hit(origin, wo, f32::INFINITY);
        if let (Some(c), Some(h)) = (cache, &hit) {
            c.prefetch(h.tri, h.b1, h.b2);
        }
        (wo, local.z, Some(hit))
    }

    /// One path sample from the receiver `v0`. Returns (L, first ray hit a back
    /// face); with `dir`, adds the sample's L1 to it: each light's next-event
    /// term at the receiver along its shadow ray, the rest along the first
    /// bounce. `root`: the light tree's root branch for the receiver's light
    /// choice (taken once at its texel's own point, see [`Self::trace_with`]),
    /// None to take it at `v0`; further vertices take it where they are.
    fn path(
        &self,
        (v0, root): (Vertex, Option<f32>),
        sampler: &TexelSampler,
        s: u32,
        counts: &mut Counts,
        mut dir: Option<&mut L1>,
    ) -> (Vec3, bool) {
        // The receiver's next-event term and first bounce direction, for L1.
        let (mut direct0, mut wo0) = (Vec3::ZERO, Vec3::ZERO);
        let mut v = v0;
        let mut beta = Vec3::ONE;
        let mut albedo = Vec3::ONE;
        let mut l = Vec3::ZERO;
        let mut first_back = false;
        let cache = self.cache_for(s);
        for depth in 0..=self.bounces {
            let pair = depth * 4;
            let d = dir.as_deref_mut().filter(|_| depth == 0);
            // The BSDF ray is traced before the next-event term, so that the
            // cache lookup at its hit, started there, has that term's work to
            // hide behind; the light sums in the same order as before.
            // Both rays from the vertex start at the same offset point.
            let origin = offset_ray_origin(v.p, v.ng);
            let (wo, cos, hit) = self.bsdf_ray(v, origin, sampler, (s, pair), cache.filter(|_| depth == 0), counts);
            // The receiver's root branch, for its light choice and MIS weight.
            let root = root.filter(|_| depth == 0);
            if depth > 0 || self.part != Part::Indirect {
                let f = beta * albedo * FRAC_1_PI;
                l += self.direct(v, origin, f, sampler, (s, pair, depth == 0, root), counts, d);
            }
            if depth == 0 {
                (direct0, wo0) = (l, wo);
            }
            let Some(hit) = hit else {
                break;
            };
            let pdf_b = cos * FRAC_1_PI;
            beta *= albedo;
            let Some(h) = hit else {
                if depth > 0 || self.part != Part::Indirect {
                    let w = match self.sky {
                        Sky::Map(m) => power_heuristic(pdf_b, m.pdf(wo)),
                        Sky::Constant(_) => 1.0,
                    };
                    l += beta * self.sky.eval(wo) * w;
                }
                break;
            };
            let sh = &self.geom.shading[h.tri as usize];
            let m = &self.geom.materials[sh.material as usize];
            let front = wo.dot(sh.ng) < 0.0;
            if !front && !m.double_sided {
                // Back faces of single-sided surfaces are black and end the path.
                first_back |= depth == 0;
                break;
            }
            if self.dark {
                break;
            }
            let le = self.emission(m, h.tri, h.b1, h.b2);
            if le != Vec3::ZERO && (depth > 0 || self.part != Part::Indirect) {
                l += beta * le * self.emission_weight(v, wo, pdf_b, &h, root);
            }
            if depth == self.bounces || self.part == Part::Direct {
                break;
            }
            let (p, ng) = self.hit_point(&h, front);
            albedo = self.albedo(m, h.tri, h.b1, h.b2);
            if albedo == Vec3::ZERO {
                break;
            }
            // The radiance cache: the first hit's reflected light from the previous
            // pass, which holds `bounces` − 1 bounces; a path that went on past a
            // hit without texels reads it no more (it would gain bounces). Light
            // maps hold the front side's irradiance only. The shading normal
            // waits until the path goes on (most of the default's paths end here).
            let cached = cache
                .filter(|_| front && depth == 0)
                .and_then(|c| c.lookup(h.tri, h.b1, h.b2, p, ng, self.tracer, &mut counts.rays));
            if let Some(e) = cached {
                l += beta * albedo * e;
                break;
            }
            v = self.hit_vertex_at(&h, front, p, ng);
            // Russian roulette (pbrt-v4 §13.4): unbiased, survivors carry 1/q.
            if depth >= 1 {
                let q = (beta * albedo).max_element().min(0.95);
                if sampler.get_2d(s, pair + 2)[1] >= q {
                    break;
                }
                beta /= q;
            }
        }
        if let Some(d) = dir {
            d.add(l - direct0, wo0);
        }
        (l, first_back)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unocclusion_moves_points_on_a_wall_plane_off_the_wall() {
        // A floor (y = 0, facing up) ending at a wall (z = −1, facing +z, into
        // the room), both single-sided; points along their shared edge, which lie
        // on the wall's plane, as the sample points of floor texels at the foot
        // of the wall do. Every one must move into the room (z > −1), or
        // hemisphere rays leaving it cross the wall by rounding and bring in
        // light from outside. With the rays starting at the point itself
        // (UNOCCLUDE_LEAD = 0), 41 of these 200 points stayed on the plane.
        use glam::{DMat4, Vec2};
        use kiln_scene::Primitive;
        let quad = |c: [Vec3; 4]| Primitive {
            positions: c.to_vec(),
            normals: None,
            uv0: None,
            uv1: Some(vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y]),
            tangents: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            material: None,
        };
        let floor = quad([
            Vec3::new(-1.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, -1.0),
            Vec3::new(-1.0, 0.0, -1.0),
        ]);
        let wall = quad([
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, -1.0),
            Vec3::new(1.0, 2.0, -1.0),
            Vec3::new(-1.0, 2.0, -1.0),
        ]);
        // A world matrix off the grid, so that coordinates round.
        let world = DMat4::from_scale_rotation_translation(
            glam::DVec3::splat(0.75),
            glam::DQuat::from_rotation_y(0.3),
            glam::DVec3::new(0.123, -0.375, -0.377),
        );
        let scene = crate::test_scene::scene_of(vec![floor, wall], world);
        let geom = Geometry::build(&scene);
        let tracer = Tracer::build(&geom.positions);
        // The floor's two triangles come first; its edge at z = −1 (the third
        // vertex of each) is the wall's foot, and its first vertex is in the room.
        let tri = &geom.positions;
        let (edge0, edge1, inside) = (tri[0][2], tri[1][2], tri[0][0]);
        let (up, into_room) = (geom.shading[0].ng, geom.shading[2].ng);
        assert!(into_room.dot(inside - edge0) > 0.0, "the wall faces the room");
        let texel = 0.01 * (edge1 - edge0).length();
        let mut stayed = 0;
        for i in 0..200 {
            let f = (i as f32 + 0.5) / 200.0;
            let p = edge0 + (edge1 - edge0) * f;
            let (moved, _) = unocclude(&tracer, &geom, Vertex { p, n: up, ng: up }, texel, &mut 0);
            // A moved point lies a hundredth of a texel in front of the wall,
            // give or take `offset_ray_origin`'s float offset: so at least half
            // a hundredth into the room, and within five hundredths of where
            // it was (the floor's own offset is along the floor's normal).
            match moved {
                Some(q) => assert!(
                    (q - p).dot(into_room) > 0.005 * texel && (q - p).length() < 0.05 * texel,
                    "point {i} moved to {q} from {p}"
                ),
                None => stayed += 1,
            }
        }
        assert_eq!(stayed, 0, "points left on the wall's plane");
    }

    #[test]
    fn onb_is_orthonormal() {
        for n in [Vec3::Z, Vec3::NEG_Z, Vec3::X, Vec3::new(0.3, -0.5, 0.8).normalize()] {
            let (t, b) = onb(n);
            assert!(t.dot(b).abs() < 1e-6 && t.dot(n).abs() < 1e-6 && b.dot(n).abs() < 1e-6);
            assert!((t.length() - 1.0).abs() < 1e-6 && (b.length() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn cosine_hemisphere_has_the_cosine_mean() {
        // E[cos θ] under pdf cos θ / π is 2/3.
        let n = 128;
        let mut s = 0.0;
        for i in 0..n {
            for j in 0..n {
                let d = cosine_hemisphere([(i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32]);
                assert!((d.length() - 1.0).abs() < 1e-5 && d.z >= 0.0);
                s += d.z;
            }
        }
        assert!((s / (n * n) as f32 - 2.0 / 3.0).abs() < 1e-3);
    }
}
