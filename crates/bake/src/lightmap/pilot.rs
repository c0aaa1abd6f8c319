//! Stage 1b of a light-map bake: emitters whose reflected light is negligible
//! next to their own emission get no light map (issue 11, lever 1: "texels
//! where they matter").
//!
//! A lamp's surface shows its emission plus its albedo × the light map there.
//! Where the second is under [`NEGLIGIBLE`] of the first everywhere on the
//! lamp, its texels cannot change what a runtime draws by more than that: the
//! Cornell box's lamp at the walls' density, or a generated atlas of its own,
//! was where issue 11 found 61 % of a bake going. A short pilot measures it
//! before the layout: [`POINTS`] points spread over each candidate's area, each
//! with [`PATHS`] path samples of the bake's own integrator (its lights, sky,
//! bounces and seed, full paths), and the largest ratio of reflected to emitted
//! luminance over those points decides. A noisy pilot errs towards keeping
//! texels: noise raises the largest ratio.
//!
//! Candidates are the instances that would receive a light map and every
//! primitive of whose mesh is emissive (black emitters, which reflect nothing,
//! are skipped before this, see [`super::plan::receivers`]). Everything else
//! keeps its texels. A skipped emitter still emits, casts shadows and is seen
//! by every path: hits on it without texels continue as full paths, as on any
//! surface without a light map, so the rest of the bake is unchanged (tested
//! bit for bit against the same emitter turned off by `extras.kiln.lightmap`).

use super::LightmapSettings;
use super::integrate::Context;
use super::lights::{self, SceneLights, Sky, sample_triangle};
use super::plan::every_material;
use crate::BakeError;
use crate::texel::geometry::Geometry;
use crate::trace::sample::TexelSampler;
use glam::Vec3;
use kiln_scene::Scene;
use rayon::prelude::*;

/// Largest ratio of reflected to emitted luminance at which an emitter's light
/// map is skipped: below the 1.5 % and 3 % errors bakes are judged at.
pub const NEGLIGIBLE: f32 = 0.01;
/// Points per candidate emitter.
pub const POINTS: u32 = 64;
/// Path samples per point.
pub const PATHS: u32 = 32;
/// The sampler's "atlas" of pilot points (light-map atlases count from 0).
const PILOT_ATLAS: u32 = u32::MAX - 1;

/// An emitter that gets no light map: its instance and the skip's reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Negligible {
    pub instance: usize,
    /// The largest reflected / emitted luminance ratio the pilot measured.
    pub ratio: f32,
}

impl Negligible {
    /// The reason bake.json and the summary give.
    pub fn reason(&self) -> String {
        format!(
            "emissive, reflecting at most {:.2} % of its own emission (pilot: {POINTS} points × {PATHS} paths; under {} % its light map would not show)",
            self.ratio * 100.0,
            NEGLIGIBLE * 100.0
        )
    }
}

/// Instances that would receive a light map (`receive`) and whose every
/// primitive is emissive.
fn candidates(scene: &Scene, receive: &[bool]) -> Vec<usize> {
    scene
        .instances
        .iter()
        .enumerate()
        .filter(|(i, inst)| receive[*i] && every_material(scene, inst.mesh, |m| m.emissive != Vec3::ZERO))
        .map(|(i, _)| i)
        .collect()
}

/// The emitters among `scene`'s receivers (`receive`) whose reflected light the
/// pilot finds negligible (see the module docs), in instance order; None when
/// the scene has no candidate (and no pilot ran).
pub fn negligible_emitters(
    scene: &Scene,
    settings: &LightmapSettings,
    sky: &Sky,
    receive: &[bool],
) -> Result<Option<Vec<Negligible>>, BakeError> {
    let cands = candidates(scene, receive);
    if cands.is_empty() {
        return Ok(None);
    }
    let geom = Geometry::build(scene);
    if geom.is_empty() {
        return Ok(None);
    }
    let modes = lights::light_modes(scene, &settings.light_modes, settings.mixed)?;
    let lights = SceneLights::gather(scene, &geom, sky.clone(), &modes, settings.mixed);
    let tracer = super::alpha::scene_tracer(scene, &geom);
    // Full paths: all the light the surface reflects, mixed lights' direct light too.
    let ctx = Context::full_paths(scene, &geom, &tracer, &lights, (PATHS, settings.bounces, settings.seed));
    // Each candidate's triangles, in one sweep over the geometry.
    let mut tris: Vec<Vec<u32>> = vec![Vec::new(); cands.len()];
    for (t, src) in geom.source.iter().enumerate() {
        if let Ok(k) = cands.binary_search(&(src.instance as usize)) {
            tris[k].push(t as u32);
        }
    }
    let ratios: Vec<Option<f32>> = cands
        .par_iter()
        .zip(&tris)
        .with_max_len(1)
        .map(|(&i, tris)| largest_ratio(&ctx, i as u32, tris))
        .collect();
    Ok(Some(
        cands
            .into_iter()
            .zip(ratios)
            .filter_map(|(instance, r)| {
                r.filter(|&r| r <= NEGLIGIBLE)
                    .map(|ratio| Negligible { instance, ratio })
            })
            .collect(),
    ))
}

/// Rec. 709 luminance.
fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// The largest reflected / emitted luminance over the pilot points of
/// `instance` (its triangles `tris`); None when no point is valid (every one
/// inside geometry) or a point does not emit (an emission texture's black
/// part): keep the texels.
fn largest_ratio(ctx: &Context, instance: u32, tris: &[u32]) -> Option<f32> {
    let geom = ctx.geom;
    // Area CDF over the instance's triangles `tris`.
    let mut cdf = Vec::with_capacity(tris.len());
    let mut total = 0.0f64;
    for &t in tris {
        total += geom.area[t as usize] as f64;
        cdf.push(total);
    }
    if tris.is_empty() || total <= 0.0 {
        return None;
    }
    let points = TexelSampler::new(ctx.seed, PILOT_ATLAS, instance, u32::MAX);
    let (mut largest, mut valid) = (0.0f32, 0u32);
    for k in 0..POINTS {
        let [u, _] = points.get_2d(k, 0);
        let target = u as f64 * total;
        let at = cdf.partition_point(|&c| c <= target).min(tris.len() - 1);
        let (b1, b2) = sample_triangle(points.get_2d(k, 1));
        let sampler = TexelSampler::new(ctx.seed, PILOT_ATLAS, instance, k);
        let s = ctx.surface_light(tris[at], b1, b2, &sampler, PATHS);
        if !s.valid {
            continue;
        }
        let emitted = luminance(s.emission);
        if emitted <= 0.0 {
            return None;
        }
        valid += 1;
        largest = largest.max(luminance(s.albedo * s.light) / emitted);
    }
    (valid > 0).then_some(largest)
}
