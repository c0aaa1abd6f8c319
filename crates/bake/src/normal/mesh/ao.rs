//! Ambient occlusion of the high-poly at a found surface point: cosine-weighted
//! rays around the shading normal within a fixed distance, the fraction that
//! escape.

use crate::texel::geometry::Geometry;
use crate::trace::sample::{TexelSampler, cosine_hemisphere, onb};
use crate::trace::{Hit, Tracer, offset_ray_origin};
use glam::Vec3;

/// AO at hit `h` (position `q`, shading normal `nh`) with `count` rays of length
/// `dist`, from sample `k` of the texel's `sampler`. Directions below the facet's
/// geometric plane are an artefact of faceting, not occlusion, and are not counted.
#[allow(clippy::too_many_arguments)]
pub fn occlusion(
    tracer: &Tracer,
    high: &Geometry,
    h: &Hit,
    q: Vec3,
    nh: Vec3,
    sampler: &TexelSampler,
    k: u32,
    count: u32,
    dist: f32,
    rays: &mut u64,
) -> f32 {
    let ng = high.shading[h.tri as usize].ng;
    let ng = if ng.dot(nh) < 0.0 { -ng } else { ng };
    let origin = offset_ray_origin(q, ng);
    let (ta, ba) = onb(nh);
    let (mut open, mut counted) = (0u32, 0u32);
    for a in 0..count {
        let l = cosine_hemisphere(sampler.get_2d(k * count + a, 1));
        let d = ta * l.x + ba * l.y + nh * l.z;
        if d.dot(ng) <= 0.0 {
            continue;
        }
        *rays += 1;
        counted += 1;
        open += !tracer.occluded(origin, d, dist) as u32;
    }
    if counted > 0 { open as f32 / counted as f32 } else { 1.0 }
}
