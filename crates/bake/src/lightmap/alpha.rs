//! Partly covered surfaces: glTF `alphaMode` as the bake's rays see it
//! (docs/CONVENTIONS.md, "Alpha").
//!
//! A surface's alpha at a point is its material's alpha factor times its base
//! colour texture's alpha there (bilinear at TEXCOORD_0, as the albedo is read).
//! - `OPAQUE`: always there.
//! - `MASK`: there where alpha ≥ `alphaCutoff` (glTF 2.0 §3.9.4), absent
//!   elsewhere: rays go on through the cut-out parts of a leaf card or a fence.
//! - `BLEND`: there with probability alpha (stochastic transparency: Enderton et
//!   al., "Stochastic Transparency", I3D 2010), so on average it passes
//!   1 − alpha of the light, uncoloured. The draw is a hash of the triangle and
//!   the hit's barycentrics, so it is the same on every run and thread count.
//!
//! The tracer ([`scene_tracer`]) keeps the triangles that are only partly
//! there in a tree of their own, tested at each hit; a material that is there
//! everywhere (no texture, alpha at or above its cutoff) or nowhere (below it)
//! is decided once, so a scene without such materials traces as before. Light
//! sampling weighs an emitter's point by the same coverage
//! ([`coverage`]), so the two strategies of multiple importance sampling
//! estimate the same light.

use crate::texel::geometry::{BakeMaterial, Geometry};
use crate::trace::Tracer;
use crate::trace::sample::mix64;
use glam::Vec2;
use kiln_scene::{AlphaMap, AlphaMode, Scene};

/// How a material covers its triangles, decided before tracing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    /// Every point is there.
    Solid,
    /// No point is there: rays pass, light sampling gets 0.
    Absent,
    /// Decided per point.
    Partial,
}

fn class(m: &BakeMaterial) -> Class {
    let textured = m.albedo_texture.is_some();
    match m.alpha_mode {
        AlphaMode::Opaque => Class::Solid,
        // The texture's alpha is in [0, 1]: below the cutoff at the factor,
        // it is below everywhere.
        AlphaMode::Mask { cutoff } if m.alpha < cutoff => Class::Absent,
        AlphaMode::Mask { .. } if !textured => Class::Solid,
        AlphaMode::Blend if m.alpha == 0.0 => Class::Absent,
        AlphaMode::Blend if m.alpha == 1.0 && !textured => Class::Solid,
        _ => Class::Partial,
    }
}

/// The probability that the surface is there at a point of alpha `alpha`:
/// 1 or 0 for `MASK` (the cutoff test), alpha itself for `BLEND`.
#[inline]
fn covered(mode: AlphaMode, alpha: f32) -> f32 {
    match mode {
        AlphaMode::Opaque => 1.0,
        AlphaMode::Mask { cutoff } => (alpha >= cutoff) as u32 as f32,
        AlphaMode::Blend => alpha,
    }
}

/// The probability that material `m` is there at the point of triangle `tri`
/// at barycentrics (`b1`, `b2`): what light sampling weighs an emitter's
/// point by.
pub fn coverage(scene: &Scene, geom: &Geometry, m: &BakeMaterial, tri: u32, b1: f32, b2: f32) -> f32 {
    match class(m) {
        Class::Solid => 1.0,
        Class::Absent => 0.0,
        Class::Partial => {
            let t = m.albedo_texture.and_then(|t| scene.textures.get(t));
            let a = t.map_or(1.0, |t| t.sample_bilinear(geom.uv0(tri, b1, b2)).w);
            covered(m.alpha_mode, m.alpha * a)
        }
    }
}

/// A partly covered triangle as its hits read it.
struct PartTri {
    uv0: [Vec2; 3],
    alpha: f32,
    mode: AlphaMode,
    /// Into the alpha maps; `u32::MAX`: untextured.
    map: u32,
}

/// What the tracer's coverage test owns: the partly covered triangles (by
/// slot) and their textures' alpha.
struct Partial {
    /// Per triangle of the geometry, its slot in `tris` (`u32::MAX`: none).
    slot: Vec<u32>,
    tris: Vec<PartTri>,
    maps: Vec<AlphaMap>,
}

impl Partial {
    /// Whether the surface is there at the hit on `tri` at (`b1`, `b2`).
    fn covers(&self, tri: u32, b1: f32, b2: f32) -> bool {
        let Some(p) = self.slot.get(tri as usize).and_then(|&s| self.tris.get(s as usize)) else {
            return true;
        };
        let a = match self.maps.get(p.map as usize) {
            Some(map) => {
                let uv = p.uv0[0] * (1.0 - b1 - b2) + p.uv0[1] * b1 + p.uv0[2] * b2;
                p.alpha * map.sample_bilinear(uv)
            }
            None => p.alpha,
        };
        match p.mode {
            AlphaMode::Blend => {
                // A uniform draw in [0, 1) from the hit itself.
                let key = ((tri as u64) << 32) ^ ((b1.to_bits() as u64) << 16) ^ b2.to_bits() as u64;
                let u = (mix64(key) >> 40) as f32 * (1.0 / (1u64 << 24) as f32);
                u < a
            }
            mode => covered(mode, a) > 0.0,
        }
    }
}

/// The bake's tracer: the triangles of the instances that cast shadows, each
/// as much there as its material's alpha says (see the module docs).
pub fn scene_tracer(scene: &Scene, geom: &Geometry) -> Tracer {
    let casts: Vec<bool> = scene.instances.iter().map(|i| i.flags.cast_shadows).collect();
    covered_tracer(scene, geom, |i| casts[i])
}

/// The triangles of the instances `instance` accepts (by index), each as
/// much there as its material's alpha says: [`scene_tracer`], and the normal
/// bake's high-poly (whose cut-out parts its rays pass through).
pub fn covered_tracer(scene: &Scene, geom: &Geometry, instance: impl Fn(usize) -> bool) -> Tracer {
    let classes: Vec<Class> = geom.materials.iter().map(class).collect();
    let class_of = |t: usize| classes[geom.shading[t].material as usize];
    let keep = |t: usize| instance(geom.source[t].instance as usize) && class_of(t) != Class::Absent;
    if !(0..geom.positions.len()).any(|t| keep(t) && class_of(t) == Class::Partial) {
        return Tracer::build_subset(&geom.positions, keep);
    }
    // Each textured material's alpha, copied once per texture.
    let mut maps: Vec<AlphaMap> = Vec::new();
    let mut map_of: Vec<Option<u32>> = vec![None; scene.textures.len()];
    let mut slot = vec![u32::MAX; geom.positions.len()];
    let mut tris = Vec::new();
    for (t, sh) in geom.shading.iter().enumerate() {
        if !(keep(t) && class_of(t) == Class::Partial) {
            continue;
        }
        let m = &geom.materials[sh.material as usize];
        let map = match m.albedo_texture.filter(|&i| i < scene.textures.len()) {
            Some(i) => *map_of[i].get_or_insert_with(|| {
                maps.push(scene.textures[i].alpha_map());
                (maps.len() - 1) as u32
            }),
            None => u32::MAX,
        };
        slot[t] = tris.len() as u32;
        tris.push(PartTri {
            uv0: sh.uv0,
            alpha: m.alpha,
            mode: m.alpha_mode,
            map,
        });
    }
    let partial = Partial { slot, tris, maps };
    let is_partial = |t: usize| partial.slot[t] != u32::MAX;
    let picked: Vec<bool> = (0..geom.positions.len()).map(is_partial).collect();
    Tracer::build_covered(
        &geom.positions,
        keep,
        |t| picked[t],
        Box::new(move |tri, b1, b2| partial.covers(tri, b1, b2)),
    )
}
