//! Light probes (`--probes`): SH L2 of the light arriving at the points of a
//! grid over the scene, for what the light maps do not cover: objects that move
//! (docs/CONVENTIONS.md, "Light probes"; the schema is [`kiln_scene::probes`]).
//!
//! Steps, per probe, each probe on its own (rayon, ordered: bit-identical on any
//! thread count):
//! 1. [`grid`]: cells of `spacing` over the scene's bounds, a probe at each
//!    cell's centre (default spacing: the largest extent / 8).
//! 2. `samples` directions, uniform over the sphere (the sampler's Sobol points
//!    through the equal-area map), each traced as `Context::incident`: the
//!    sky, or the hit's emission plus its albedo × the E/π a light-map path from
//!    there gathers with `bounces − 1` bounces. Projected onto SH L2 with weight
//!    4π/N (Monte Carlo, unbiased).
//! 3. Every baked punctual light the probe sees adds its irradiance as a delta:
//!    c_k += E·Y_k(ω_l). Mixed and realtime lights do not: the runtime draws
//!    their direct light on dynamic objects as it does on light-mapped ones
//!    (their bounced light is in the probes, as in the light maps).
//! 4. Validity: a probe more than 10 % of whose rays hit back faces of
//!    single-sided surfaces is inside geometry: kept with `valid: false`
//!    (no weight at runtime) and counted.
//! 5. Visibility: a 16×16 octahedral map of the mean and mean square of its rays'
//!    hit distances (clamped at 1.5 diagonal cell sizes), for the Chebyshev test
//!    against leaks through walls (DDGI: Majercik et al., "Dynamic Diffuse Global
//!    Illumination with Ray-Traced Irradiance Fields", JCGT 2019).

use super::integrate::Context;
use super::lights::Punctual;
use crate::BakeError;
use crate::texel::geometry::Frame;
use crate::trace::sample::TexelSampler;
use glam::Vec3;
use kiln_scene::LightMode;
use kiln_scene::probes::{
    MAX_PROBES, PROBE_FORMAT, PointProbe, Probe, ProbeFile, ProbeGrid, SH_COEFFS, VISIBILITY_SIDE, sh_basis,
    visibility_texel,
};
use rayon::prelude::*;

/// Most directions per probe.
pub const MAX_PROBE_SAMPLES: u32 = 1 << 16;
/// Share of back-face hits above which a probe is inside geometry.
const INSIDE: f32 = 0.1;
/// Sampler "atlas" of probes and the dimension pair of their directions (apart
/// from the paths' pairs, depth · 4 + 0…3).
const PROBE_ATLAS: u32 = 0xfffe;
const DIRECTION_PAIR: u32 = 0x0b0e_0000;

/// How probes are placed and traced (`--probes`, `--probe-spacing`, `--probe-samples`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeSettings {
    /// Grid spacing in scene units; None: the scene's largest extent / 8.
    pub spacing: Option<f32>,
    /// Directions per probe.
    pub samples: u32,
}

impl Default for ProbeSettings {
    fn default() -> Self {
        ProbeSettings {
            spacing: None,
            samples: 1024,
        }
    }
}

impl ProbeSettings {
    pub fn validate(&self) -> Result<(), BakeError> {
        if let Some(s) = self.spacing
            && !(s.is_finite() && s > 0.0)
        {
            return Err(BakeError::setting(
                "probe_spacing",
                format!("must be positive, got {s}"),
            ));
        }
        if self.samples == 0 || self.samples > MAX_PROBE_SAMPLES {
            return Err(BakeError::setting(
                "probe_samples",
                format!("must be 1..={MAX_PROBE_SAMPLES}, got {}", self.samples),
            ));
        }
        Ok(())
    }
}

/// The grid over world bounds (lo, hi): cells of `spacing` (default the largest
/// extent / 8) from lo, a probe at each cell's centre (so a probe never sits on
/// a flat scene's plane); an error past MAX_PROBES.
pub fn grid((lo, hi): (Vec3, Vec3), spacing: Option<f32>) -> Result<ProbeGrid, BakeError> {
    let extent = hi - lo;
    let spacing = spacing.unwrap_or((extent.max_element() / 8.0).max(1e-6));
    let cells = extent / spacing;
    let counts = cells.to_array().map(|c| (c.ceil() as u64).max(1));
    let total = counts.iter().try_fold(1u64, |a, &c| a.checked_mul(c));
    if total.is_none_or(|t| t > MAX_PROBES as u64) || !cells.is_finite() {
        return Err(BakeError::setting(
            "probe_spacing",
            format!(
                "{spacing} makes a grid of {counts:?} probes over the scene's {extent} extent: at most {MAX_PROBES}"
            ),
        ));
    }
    let counts = counts.map(|c| c as u32);
    let origin = lo + Vec3::splat(spacing * 0.5);
    Ok(ProbeGrid {
        origin: origin.to_array(),
        spacing,
        counts,
    })
}

/// The scene's light-probe nodes, each inside its bounds `(lo, hi)` (1 ‰ of
/// the extent of slack), at most [`MAX_PROBES`].
pub fn check_points(
    points: &[kiln_scene::LightProbeNode],
    (lo, hi): (glam::DVec3, glam::DVec3),
) -> Result<(), BakeError> {
    if points.len() > MAX_PROBES {
        return Err(BakeError::setting(
            "probes",
            format!("{} light-probe nodes: at most {MAX_PROBES}", points.len()),
        ));
    }
    let slack = glam::DVec3::splat((hi - lo).max_element() * 1e-3);
    for p in points {
        let inside = p.position.cmpge(lo - slack).all() && p.position.cmple(hi + slack).all();
        if !(p.position.is_finite() && inside) {
            return Err(BakeError::setting(
                "probes",
                format!(
                    "light-probe node {} '{}' at {} lies outside the scene's bounds {lo}..{hi}",
                    p.node, p.name, p.position
                ),
            ));
        }
    }
    Ok(())
}

/// A uniform direction on the sphere from u ∈ [0, 1)² (the equal-area map).
fn sphere(u: [f32; 2]) -> Vec3 {
    let z = 1.0 - 2.0 * u[0];
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * std::f32::consts::PI * u[1];
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Bake every probe of `grid` and the scene's probe nodes `points` (world
/// units; the context's geometry lives in the bake frame `frame`): the probe
/// file, its visibility bytes (the grid's), rays traced.
pub fn bake(
    ctx: &Context,
    reflect: bool,
    (grid, points): (ProbeGrid, &[kiln_scene::LightProbeNode]),
    settings: &ProbeSettings,
    frame: Frame,
) -> (ProbeFile, Vec<u8>, u64) {
    let max_distance = 1.5 * grid.spacing * 3f32.sqrt();
    let results: Vec<(Probe, Vec<[f32; 2]>, u64)> = (0..grid.len())
        .into_par_iter()
        .with_max_len(1)
        .map(|i| {
            bake_one(
                ctx,
                reflect,
                grid.position(i),
                i as u32,
                settings.samples,
                max_distance,
                frame,
            )
        })
        .collect();
    let mut vis = Vec::with_capacity(results.len() * VISIBILITY_SIDE * VISIBILITY_SIDE * 8);
    let mut rays = 0;
    for (_, v, r) in &results {
        rays += r;
        for m in v {
            vis.extend(m[0].to_le_bytes());
            vis.extend(m[1].to_le_bytes());
        }
    }
    let probes: Vec<Probe> = results.into_iter().map(|(p, _, _)| p).collect();
    // Node probes: sampler indices after the grid's.
    let first = grid.len() as u32;
    let points: Vec<(PointProbe, u64)> = points
        .par_iter()
        .enumerate()
        .map(|(k, n)| {
            let at = n.position.as_vec3();
            let (p, _, r) = bake_one(
                ctx,
                reflect,
                at,
                first + k as u32,
                settings.samples,
                max_distance,
                frame,
            );
            let point = PointProbe {
                name: n.name.clone(),
                position: at.to_array(),
                sh: p.sh,
                valid: p.valid,
            };
            (point, r)
        })
        .collect();
    rays += points.iter().map(|p| p.1).sum::<u64>();
    let points: Vec<PointProbe> = points.into_iter().map(|p| p.0).collect();
    let file = ProbeFile {
        format: PROBE_FORMAT.into(),
        invalid: (probes.iter().filter(|p| !p.valid).count() + points.iter().filter(|p| !p.valid).count()) as u32,
        grid,
        samples: settings.samples,
        visibility: "probes-visibility.bin".into(),
        visibility_side: VISIBILITY_SIDE as u32,
        max_distance,
        probes,
        points,
    };
    (file, vis, rays)
}

/// One probe at world point `at`: its SH and validity, its visibility moments
/// (world units), rays traced.
fn bake_one(
    ctx: &Context,
    reflect: bool,
    at: Vec3,
    index: u32,
    samples: u32,
    max_distance: f32,
    frame: Frame,
) -> (Probe, Vec<[f32; 2]>, u64) {
    let p = ((at.as_dvec3() - frame.center) / frame.scale).as_vec3();
    let scale = frame.scale as f32;
    let sampler = TexelSampler::new(ctx.seed, PROBE_ATLAS, index, 0);
    let mut sh = [Vec3::ZERO; SH_COEFFS];
    let mut moments = vec![[0.0f32; 2]; VISIBILITY_SIDE * VISIBILITY_SIDE];
    let mut hits = vec![0u32; moments.len()];
    let (mut back, mut rays) = (0u32, 0u64);
    let w = 4.0 * std::f32::consts::PI / samples as f32;
    for s in 0..samples {
        let d = sphere(sampler.get_2d(s, DIRECTION_PAIR));
        let (l, t, is_back, r) = ctx.incident(p, d, &sampler, s, reflect);
        rays += r;
        back += is_back as u32;
        for (c, y) in sh.iter_mut().zip(sh_basis(d)) {
            *c += l * (y * w);
        }
        let dist = (t * scale).min(max_distance);
        let k = visibility_texel(d);
        moments[k][0] += dist;
        moments[k][1] += dist * dist;
        hits[k] += 1;
    }
    for light in ctx.punctual.iter().filter(|l| l.mode == LightMode::Baked) {
        rays += add_delta(ctx, light, p, &mut sh) as u64;
    }
    for (m, &n) in moments.iter_mut().zip(&hits) {
        // A texel no ray fell in reads as open space.
        *m = if n > 0 {
            [m[0] / n as f32, m[1] / n as f32]
        } else {
            [max_distance, max_distance * max_distance]
        };
    }
    let valid = (back as f32) <= INSIDE * samples as f32;
    let sh = sh.map(|c| c.to_array());
    (Probe { sh, valid }, moments, rays)
}

/// Add a punctual light's direct light at `p` as a delta in its direction;
/// whether a shadow ray was traced.
fn add_delta(ctx: &Context, light: &Punctual, p: Vec3, sh: &mut [Vec3; SH_COEFFS]) -> bool {
    let Ok(ls) = light.sample(p) else {
        return false;
    };
    if ls.irradiance == Vec3::ZERO {
        return false;
    }
    if ctx.sees_from(light, &ls, p) {
        for (c, y) in sh.iter_mut().zip(sh_basis(ls.wi)) {
            *c += ls.irradiance * y;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_covers_the_bounds_with_centred_cells_and_refuses_too_many() {
        let g = grid((Vec3::new(-2.0, 0.0, -1.0), Vec3::new(2.0, 0.0, 1.0)), Some(0.5)).unwrap();
        assert_eq!(g.counts, [8, 1, 4]);
        assert_eq!(g.position(0), Vec3::new(-1.75, 0.25, -0.75));
        assert_eq!(g.position(g.len() - 1), Vec3::new(1.75, 0.25, 0.75));
        assert!(grid((Vec3::ZERO, Vec3::splat(100.0)), Some(0.01)).is_err());
        assert!(grid((Vec3::ZERO, Vec3::ONE), Some(f32::MIN_POSITIVE)).is_err());
        assert!(
            ProbeSettings {
                spacing: Some(f32::NAN),
                samples: 4
            }
            .validate()
            .is_err()
        );
        assert!(
            ProbeSettings {
                spacing: None,
                samples: 0
            }
            .validate()
            .is_err()
        );
    }
}
