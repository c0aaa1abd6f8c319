//! Ray tracing against the scene: an obvhs CWBVH with a watertight ray–triangle
//! test and self-intersection-free ray origins. This is the only module that
//! knows about obvhs, so the BVH can be swapped. [`sample`] holds the per-texel
//! sample sequences and the directions drawn from them.
//!
//! - Watertight intersection: Woop, Benthin, Wald, "Watertight Ray/Triangle
//!   Intersection", JCGT 2(1), 2013. Rays through a shared edge or vertex hit at
//!   least one of the triangles that meet there.
//! - Origin offset: Wächter & Binder, "A Fast and Robust Method for Avoiding
//!   Self-Intersection", Ray Tracing Gems ch. 6 (2019): the offset grows with the
//!   coordinate's magnitude (a fixed number of ulps), so it works at any scale.

pub mod sample;

use glam::{Vec3, Vec3A};
use obvhs::{BvhBuildParams, cwbvh::CwBvh, ray::Ray, ray::RayHit};

/// A closest hit: triangle index (in the caller's order), distance and barycentrics
/// (weights of vertices 1 and 2; vertex 0 gets `1 - b1 - b2`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub tri: u32,
    pub t: f32,
    pub b1: f32,
    pub b2: f32,
}

/// Per-ray constants of the watertight test (§3 of Woop et al.).
#[derive(Clone, Copy)]
struct RayPre {
    org: Vec3A,
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

impl RayPre {
    #[inline]
    fn new(org: Vec3A, dir: Vec3A) -> Self {
        let a = dir.abs();
        let kz = if a.x > a.y {
            if a.x > a.z { 0 } else { 2 }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        RayPre {
            org,
            kx,
            ky,
            kz,
            sx: dir[kx] / dir[kz],
            sy: dir[ky] / dir[kz],
            sz: 1.0 / dir[kz],
        }
    }

    /// Returns (t, b1, b2) or None. Both faces are hit; `tmax` is exclusive.
    #[inline]
    fn intersect(&self, v: &[Vec3A; 3], tmax: f32) -> Option<(f32, f32, f32)> {
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let a = v[0] - self.org;
        let b = v[1] - self.org;
        let c = v[2] - self.org;
        let ax = a[kx] - self.sx * a[kz];
        let ay = a[ky] - self.sy * a[kz];
        let bx = b[kx] - self.sx * b[kz];
        let by = b[ky] - self.sy * b[kz];
        let cx = c[kx] - self.sx * c[kz];
        let cy = c[ky] - self.sy * c[kz];
        let mut u = cx * by - cy * bx;
        let mut vv = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        // Edge cases fall back to double precision so that shared edges stay watertight.
        if u == 0.0 || vv == 0.0 || w == 0.0 {
            u = (cx as f64 * by as f64 - cy as f64 * bx as f64) as f32;
            vv = (ax as f64 * cy as f64 - ay as f64 * cx as f64) as f32;
            w = (bx as f64 * ay as f64 - by as f64 * ax as f64) as f32;
        }
        if (u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + vv + w;
        if det == 0.0 {
            return None;
        }
        let az = self.sz * a[kz];
        let bz = self.sz * b[kz];
        let cz = self.sz * c[kz];
        let t_scaled = u * az + vv * bz + w * cz;
        // Compare before dividing (sign-corrected), as the paper does.
        let sign = det.signum();
        let ts = t_scaled * sign;
        let ds = det * sign;
        if ts <= 0.0 || ts >= tmax * ds {
            return None;
        }
        let inv = 1.0 / det;
        Some((t_scaled * inv, vv * inv, w * inv))
    }
}

/// Offset `p` off the surface with geometric normal `n` (pointing to the side the ray
/// leaves from). Ray Tracing Gems ch. 6, listing 6-1, verbatim constants.
#[inline]
pub fn offset_ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let of = |pc: f32, nc: f32| -> f32 {
        let oi = (INT_SCALE * nc) as i32;
        let pi = f32::from_bits((pc.to_bits() as i32).wrapping_add(if pc < 0.0 { -oi } else { oi }) as u32);
        if pc.abs() < ORIGIN { pc + FLOAT_SCALE * nc } else { pi }
    };
    Vec3::new(of(p.x, n.x), of(p.y, n.y), of(p.z, n.z))
}

/// Minimum padding of triangle boxes, in the tracer's length units (the bake frame,
/// where the scene spans 1): twice obvhs's CWBVH node epsilon of 1e-4.
pub const BOX_PAD: f32 = 2e-4;

/// Unit direction for traversal. obvhs 0.4 computes 1/d with `signum`, which is
/// −1 for −0.0, while its slab test picks near and far planes by `d < 0`, false
/// for −0.0: a −0.0 component inverts that slab and culls the whole tree. Such
/// components are common (an orthonormal basis around +Y has them), so they are
/// made +0.0 here.
#[inline]
fn traversal_dir(dir: Vec3, len: f32) -> Vec3A {
    let d = dir / len;
    let fix = |c: f32| if c == 0.0 { 0.0 } else { c };
    Vec3A::new(fix(d.x), fix(d.y), fix(d.z))
}

/// The scene's triangles in a CWBVH.
pub struct Tracer {
    bvh: Option<CwBvh>,
    /// Triangle vertices in BVH order.
    tris: Vec<[Vec3A; 3]>,
    /// BVH order → caller's triangle index.
    order: Vec<u32>,
}

impl Tracer {
    /// Build over triangles given by their vertices.
    pub fn build(tris: &[[Vec3; 3]]) -> Tracer {
        Self::build_subset(tris, |_| true)
    }

    /// Build over the triangles `keep` accepts; hits still report indices into `tris`.
    /// Rays pass through the others (Kiln's non-shadow-casting instances).
    pub fn build_subset(all: &[[Vec3; 3]], keep: impl Fn(usize) -> bool) -> Tracer {
        let ids: Vec<u32> = (0..all.len() as u32).filter(|&i| keep(i as usize)).collect();
        let tris: Vec<[Vec3; 3]> = ids.iter().map(|&i| all[i as usize]).collect();
        if tris.is_empty() {
            return Tracer {
                bvh: None,
                tris: Vec::new(),
                order: Vec::new(),
            };
        }
        // Triangle boxes are padded so the BVH never culls a triangle the watertight
        // test would hit: by a few ulps of their coordinates' magnitude (a ray through
        // a vertex or edge on the box face), and by at least BOX_PAD because obvhs's
        // CWBVH node test ignores boxes whose exit distance is below 1e-4 — without
        // the pad a flat triangle 1e-5 in front of a ray's origin is invisible to it.
        let boxes: Vec<obvhs::aabb::Aabb> = tris
            .iter()
            .map(|t| {
                let lo = Vec3A::from(t[0].min(t[1]).min(t[2]));
                let hi = Vec3A::from(t[0].max(t[1]).max(t[2]));
                let pad = (lo.abs().max(hi.abs()).max_element() * (16.0 * f32::EPSILON)).max(BOX_PAD);
                obvhs::aabb::Aabb::new(lo - pad, hi + pad)
            })
            .collect();
        let bvh = obvhs::cwbvh::builder::build_cwbvh(
            &boxes,
            BvhBuildParams::medium_build(),
            &mut std::time::Duration::default(),
        );
        let order: Vec<u32> = bvh.primitive_indices.iter().map(|&i| ids[i as usize]).collect();
        let tris = order.iter().map(|&i| all[i as usize].map(Vec3A::from)).collect();
        Tracer {
            bvh: Some(bvh),
            tris,
            order,
        }
    }

    /// Closest hit along `origin + t·dir`, `t` in (0, `tmax`). `dir` need not be unit
    /// length; the returned `t` is in its units.
    #[inline]
    pub fn closest_hit(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        // obvhs clamps inverse-direction components below f32::EPSILON in absolute
        // terms, so traverse with a unit direction and convert t back.
        let len = dir.length();
        if !(len > 0.0 && len.is_finite()) {
            return None;
        }
        let (o, d) = (Vec3A::from(origin), traversal_dir(dir, len));
        let tmax_unit = tmax * len;
        let pre = RayPre::new(o, d);
        let mut bary = (0.0f32, 0.0f32);
        let mut hit = RayHit::none();
        let tris = &self.tris;
        bvh.ray_traverse(Ray::new(o, d, 0.0, tmax_unit), &mut hit, |r, id| {
            match pre.intersect(&tris[id], r.tmax) {
                Some((t, b1, b2)) => {
                    bary = (b1, b2);
                    t
                }
                None => f32::INFINITY,
            }
        });
        (hit.t < tmax_unit).then(|| Hit {
            tri: self.order[hit.primitive_id as usize],
            t: hit.t / len,
            b1: bary.0,
            b2: bary.1,
        })
    }

    /// True when anything lies on the open segment `origin + t·dir`, `t` in (0, `tmax`).
    #[inline]
    pub fn occluded(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        let len = dir.length();
        if !(len > 0.0 && len.is_finite()) {
            return false;
        }
        let (o, d) = (Vec3A::from(origin), traversal_dir(dir, len));
        let pre = RayPre::new(o, d);
        let tris = &self.tris;
        !bvh.ray_traverse_miss(Ray::new(o, d, 0.0, tmax * len), |r, id| {
            pre.intersect(&tris[id], r.tmax).map_or(f32::INFINITY, |h| h.0)
        })
    }

    /// Number of triangles in the BVH.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hits_the_nearer_of_two_triangles_with_barycentrics() {
        let t0 = [
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let t1 = t0.map(|v| v + Vec3::Z * 2.0);
        let tr = Tracer::build(&[t1, t0]);
        let h = tr
            .closest_hit(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, f32::INFINITY)
            .unwrap();
        assert_eq!(h.tri, 1);
        assert!((h.t - 3.0).abs() < 1e-6);
        // (0,0) = 0.25·v0 + 0.25·v1 + 0.5·v2.
        assert!((h.b1 - 0.25).abs() < 1e-6 && (h.b2 - 0.5).abs() < 1e-6);
        assert!(tr.occluded(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 3.5));
        assert!(!tr.occluded(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 2.9));
    }

    #[test]
    fn offset_moves_off_the_surface_at_any_magnitude() {
        for &s in &[1e-3f32, 1.0, 1e3, 1e5] {
            let p = Vec3::new(0.3 * s, -0.7 * s, 0.5 * s);
            let q = offset_ray_origin(p, Vec3::Y);
            assert!(q.y > p.y, "scale {s}");
            // A few hundred ulps, never more than ~1e-4 relative.
            assert!((q.y - p.y).abs() <= p.y.abs() * 1e-4 + 1e-4, "scale {s}: {}", q.y - p.y);
        }
    }

    #[test]
    fn rays_through_shared_edges_and_vertices_never_slip_through() {
        // A closed octahedron under pseudo-random rotation, scale (1e-3 … 1e3) and
        // offset (up to 1e4). Rays from the centre towards points on its edges and at
        // its vertices must hit it, as must rays from outside aimed at the same points.
        use crate::trace::sample::mix64;
        let unit = |k: u64, i: u64| (mix64(k * 7919 + i) >> 40) as f32 / (1u64 << 24) as f32;
        let v = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
        let faces = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        let edges: Vec<(usize, usize)> = faces
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .collect();
        let mut misses = 0;
        let mut total = 0;
        for k in 0..200u64 {
            let rot = glam::Quat::from_euler(
                glam::EulerRot::XYZ,
                unit(k, 0) * 6.3,
                unit(k, 1) * 6.3,
                unit(k, 2) * 6.3,
            );
            let scale = 10f32.powf(unit(k, 3) * 6.0 - 3.0);
            let offset = Vec3::new(unit(k, 4), unit(k, 5), unit(k, 6)) * 2e4 - 1e4;
            let w: Vec<Vec3> = v.iter().map(|p| rot * (*p * scale) + offset).collect();
            let tris: Vec<[Vec3; 3]> = faces.iter().map(|f| [w[f[0]], w[f[1]], w[f[2]]]).collect();
            let tr = Tracer::build(&tris);
            for (e, &(a, b)) in edges.iter().enumerate() {
                for t in [0.0, 0.5, unit(k, 10 + e as u64)] {
                    let target = w[a].lerp(w[b], t);
                    let inward = (target - offset).normalize();
                    // From the centre outwards, and from outside inwards.
                    for (o, d) in [(offset, target - offset), (target + inward * (3.0 * scale), -inward)] {
                        total += 1;
                        if tr.closest_hit(o, d, f32::INFINITY).is_none() {
                            misses += 1;
                        }
                    }
                }
            }
        }
        assert_eq!(
            misses, 0,
            "{misses} of {total} rays slipped through a shared edge or vertex"
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// Property form of the test above: any rotation, scale in 1e-3…1e4, an
        /// offset of up to 1e3 times its size, any point along any edge of a closed
        /// octahedron, rays from the inside and from the outside: never a miss.
        /// (Larger offset-to-size ratios run out of f32 precision in the vertices
        /// themselves; scenes far from the origin are recentred in f64 into the bake
        /// frame before they reach the tracer, see `geometry::Frame`. Found by this
        /// test at 1.3e-3 units, 7e4 from the origin.)
        #[test]
        fn watertight_under_any_transform(
            ax in 0.0f32..6.3, ay in 0.0f32..6.3, az in 0.0f32..6.3,
            log_scale in -3.0f32..4.0,
            ox in -1e5f32..1e5, oy in -1e5f32..1e5, oz in -1e5f32..1e5,
            edge in 0usize..24, t in 0.0f32..=1.0,
        ) {
            let v = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
            let faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
            let rot = glam::Quat::from_euler(glam::EulerRot::XYZ, ax, ay, az);
            let scale = 10f32.powf(log_scale);
            let offset = Vec3::new(ox, oy, oz) * (1e-2 * scale);
            let w: Vec<Vec3> = v.iter().map(|p| rot * (*p * scale) + offset).collect();
            let tris: Vec<[Vec3; 3]> = faces.iter().map(|f| [w[f[0]], w[f[1]], w[f[2]]]).collect();
            let tr = Tracer::build(&tris);
            let f = faces[edge / 3];
            let (a, b) = (f[edge % 3], f[(edge + 1) % 3]);
            let target = w[a].lerp(w[b], t);
            let inward = (target - offset).normalize();
            proptest::prop_assert!(tr.closest_hit(offset, target - offset, f32::INFINITY).is_some(), "from inside");
            proptest::prop_assert!(
                tr.closest_hit(target + inward * (3.0 * scale), -inward, f32::INFINITY).is_some(),
                "from outside"
            );
        }
    }

    #[test]
    fn surfaces_right_in_front_of_the_origin_are_hit() {
        // Regression: obvhs culls node boxes that end within 1e-4 of the origin.
        let a = [
            Vec3::new(-0.5, 0.0, -0.5),
            Vec3::new(0.5, 0.0, 0.5),
            Vec3::new(0.5, 0.0, -0.5),
        ];
        let b = [
            Vec3::new(-0.5, 0.0, -0.5),
            Vec3::new(-0.5, 0.0, 0.5),
            Vec3::new(0.5, 0.0, 0.5),
        ];
        let tr = Tracer::build(&[a, b]);
        for y in [1e-6f32, 1e-5, 1e-4, 1e-3] {
            let up = tr
                .closest_hit(Vec3::new(0.1, -y, 0.2), Vec3::Y, 1.0)
                .expect("hit from below");
            assert!((up.t - y).abs() <= y * 1e-3, "{y}: {}", up.t);
            assert!(
                tr.occluded(Vec3::new(0.1, y, 0.2), Vec3::NEG_Y, 1.0),
                "{y}: occluded from above"
            );
        }
    }

    #[test]
    fn negative_zero_direction_components_still_hit() {
        // Regression: obvhs culls everything for a −0.0 direction component.
        let t = [[
            Vec3::new(-1.0, -1.0, 1.0),
            Vec3::new(1.0, -1.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
        ]];
        let tr = Tracer::build(&t);
        assert!(
            tr.closest_hit(Vec3::ZERO, Vec3::new(-0.0, -0.0, 1.0), f32::INFINITY)
                .is_some()
        );
        assert!(tr.occluded(Vec3::ZERO, Vec3::new(-0.0, 0.0, 1.0), f32::INFINITY));
    }

    #[test]
    fn empty_scene_never_hits() {
        let tr = Tracer::build(&[]);
        assert!(tr.closest_hit(Vec3::ZERO, Vec3::X, 1.0).is_none());
        assert!(!tr.occluded(Vec3::ZERO, Vec3::X, 1.0));
    }
}
