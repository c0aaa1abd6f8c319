//! Finding the high-poly surface for one low-poly sample point: the nearest hits
//! along the low-poly normal, forward and backward within the search distance,
//! found in one traversal (the hit nearest the low-poly wins, preferring faces
//! that agree with its orientation), or a ray from the cage's matching point
//! towards the low-poly.

use crate::texel::geometry::Geometry;
use crate::trace::{Hit, Tracer};
use glam::Vec3;

/// Everything a search reads.
pub struct Search<'a> {
    pub tracer: &'a Tracer,
    pub high: &'a Geometry,
    /// The cage triangle matching each low-poly triangle, when a cage is given.
    pub cage: Option<&'a [[Vec3; 3]]>,
    /// Search distance and ray start offset (bake frame).
    pub dist: f32,
    pub eps: f32,
}

impl Search<'_> {
    /// The high-poly hit for the low-poly point `p` with unit normal `n` on
    /// triangle `tri` at barycentrics `b`, and its signed distance from `p` along
    /// `n` (bake frame). Counts the rays in `rays`.
    pub fn find(&self, tri: usize, b: [f32; 3], p: Vec3, n: Vec3, rays: &mut u64) -> Option<(Hit, f32)> {
        if let Some(c) = self.cage {
            let cp = c[tri][0] * b[0] + c[tri][1] * b[1] + c[tri][2] * b[2];
            let d = p - cp;
            *rays += 1;
            return self
                .tracer
                .closest_hit(cp, d, 2.0)
                .map(|h| (h, (1.0 - h.t) * d.length()));
        }
        // Both ways in one traversal (the same hits as a closest-hit ray each
        // way from `eps` behind `p`).
        *rays += 1;
        let [fwd, back] = self.tracer.nearest_both_ways(p, n, self.dist, self.eps);
        let (fwd, back) = (fwd.map(|h| (h, h.t)), back.map(|h| (h, h.t)));
        let agrees = |h: &Hit| self.high.shading[h.tri as usize].ng.dot(n) > 0.0;
        match (fwd, back) {
            (Some(f), Some(b)) => {
                let (fa, ba) = (agrees(&f.0), agrees(&b.0));
                if fa != ba {
                    Some(if fa { f } else { b })
                } else if f.1.abs() <= b.1.abs() {
                    Some(f)
                } else {
                    Some(b)
                }
            }
            (f, b) => f.or(b),
        }
    }
}
