//! Ray tracing against the scene: a 4-wide BVH (module `wide`, built with obvhs) with
//! a watertight ray–triangle test and self-intersection-free ray origins. This is
//! the only module that knows about obvhs, so the BVH can be swapped. [`sample`]
//! holds the per-texel sample sequences and the directions drawn from them.
//!
//! - Watertight intersection: Woop, Benthin, Wald, "Watertight Ray/Triangle
//!   Intersection", JCGT 2(1), 2013. Rays through a shared edge or vertex hit at
//!   least one of the triangles that meet there.
//! - Origin offset: Wächter & Binder, "A Fast and Robust Method for Avoiding
//!   Self-Intersection", Ray Tracing Gems ch. 6 (2019): the offset grows with the
//!   coordinate's magnitude (a fixed number of ulps), so it works at any scale.

#[cfg(feature = "ray-log")]
pub mod log;
pub mod sample;
mod wide;

use glam::{Vec3, Vec3A};
use wide::{Bvh4, WideHit};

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

/// `AXES[neg][kz]`: (kx, ky) for the dominant axis kz, swapped when the
/// direction along kz is negative (`neg` = 1) to keep the winding (Woop et
/// al., listing 1: kx = kz + 1, ky = kx + 1, mod 3).
const AXES: [[(usize, usize); 3]; 2] = [[(1, 2), (2, 0), (0, 1)], [(2, 1), (0, 2), (1, 0)]];

impl RayPre {
    /// The permutation comes from comparisons and table reads, and components
    /// are read from an array, not through `Vec3A`'s index (a `match` that
    /// LLVM compiled to branches): on random directions each of those
    /// branches is a coin toss, and a ray took a handful of mispredictions
    /// before its first box test. The same axes and the same quotients as the
    /// textbook branches give, bit for bit.
    #[inline]
    fn new(org: Vec3A, dir: Vec3A) -> Self {
        let a = dir.abs();
        // Largest |component|, ties to the later axis between x and y and to
        // z against them, as `if a.x > a.y { if a.x > a.z {0} else {2} } else
        // if a.y > a.z {1} else {2}`; the larger of x and y is the same value
        // whichever wins a tie, so `max` stands for it (no NaN reaches here).
        let xy = usize::from(a.x <= a.y);
        let kz = if a.x.max(a.y) > a.z { xy } else { 2 };
        let d = dir.to_array();
        let (kx, ky) = AXES[usize::from(d[kz] < 0.0)][kz];
        // One vector division for the three quotients, each lane exactly its
        // scalar quotient.
        let q = Vec3A::new(d[kx], d[ky], 1.0) / Vec3A::splat(d[kz]);
        RayPre {
            org,
            kx,
            ky,
            kz,
            sx: q.x,
            sy: q.y,
            sz: q.z,
        }
    }

    /// Returns (t, b1, b2) or None. Both faces are hit; `tmax` is exclusive.
    #[inline]
    fn intersect(&self, v: &[Vec3A; 3], tmax: f32) -> Option<(f32, f32, f32)> {
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let a = (v[0] - self.org).to_array();
        let b = (v[1] - self.org).to_array();
        let c = (v[2] - self.org).to_array();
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

/// Squared length within which a direction counts as unit for traversal
/// (|len − 1| below about 3·10⁻⁵).
const NEAR_UNIT: f32 = 1.0 / 16384.0;

/// The direction traversal takes and the length that converts its `t` back:
/// `dir` itself, length 1, where `dir` is unit to within [`NEAR_UNIT`] (what the
/// integrators pass: the square root and the division of normalising sit at the
/// start of every ray's dependency chain, and skipping them gave the demo's raw
/// occlusion rays 10 % more per second); else `dir / |dir|`, so the box test's
/// reciprocals stay in range. None for a zero or non-finite `dir`.
#[inline]
fn traversal_dir(dir: Vec3) -> Option<(Vec3A, f32)> {
    let l2 = dir.length_squared();
    if !(l2 > 0.0 && l2.is_finite()) {
        return None;
    }
    if (l2 - 1.0).abs() < NEAR_UNIT {
        return Some((Vec3A::from(dir), 1.0));
    }
    let len = l2.sqrt();
    Some((Vec3A::from(dir / len), len))
}

/// Whether a hit on a partly covered triangle counts: `(tri, b1, b2)` → true
/// where the surface is there (see [`Tracer::build_covered`]).
pub type Coverage = Box<dyn Fn(u32, f32, f32) -> bool + Send + Sync>;

/// The 4-wide BVH over the triangles of `all` that `keep` accepts (hits
/// report indices into `all`), and their count; None when there are none.
fn tree(all: &[[Vec3; 3]], keep: impl Fn(usize) -> bool) -> (Option<Bvh4>, usize) {
    let ids: Vec<u32> = (0..all.len() as u32).filter(|&i| keep(i as usize)).collect();
    // A copy only of a true subset (a 326k-triangle mesh's is 12 MB).
    let tris: std::borrow::Cow<[[Vec3; 3]]> = if ids.len() == all.len() {
        all.into()
    } else {
        ids.iter().map(|&i| all[i as usize]).collect::<Vec<_>>().into()
    };
    if tris.is_empty() {
        return (None, 0);
    }
    // Boxes are padded by 16 ulps of their coordinates' magnitude so that
    // the rounding of pre-split boxes never leaves part of a triangle outside
    // its leaf (whole-triangle boxes are exact already); the box test itself
    // is made conservative in `wide`.
    let pad = |lo: Vec3A, hi: Vec3A| {
        let pad = lo.abs().max(hi.abs()).max_element() * (16.0 * f32::EPSILON);
        obvhs::aabb::Aabb::new(lo - pad, hi + pad)
    };
    (Some(Bvh4::build(&tris, &ids, pad)), tris.len())
}

/// The scene's triangles in a 4-wide BVH (module `wide`).
pub struct Tracer {
    bvh: Option<Bvh4>,
    /// Partly covered triangles (alpha-tested, translucent) in a tree of
    /// their own, and the test their hits pass.
    partial: Option<(Bvh4, Coverage)>,
    /// Triangles in the trees (before pre-splitting).
    len: usize,
}

impl Tracer {
    /// Build over triangles given by their vertices.
    pub fn build(tris: &[[Vec3; 3]]) -> Tracer {
        Self::build_subset(tris, |_| true)
    }

    /// Build over the triangles `keep` accepts; hits still report indices into `tris`.
    /// Rays pass through the others (Kiln's non-shadow-casting instances).
    pub fn build_subset(all: &[[Vec3; 3]], keep: impl Fn(usize) -> bool) -> Tracer {
        let (bvh, len) = tree(all, keep);
        Tracer {
            bvh,
            partial: None,
            len,
        }
    }

    /// [`Self::build_subset`], where the triangles `partial` picks are only
    /// partly there: a hit on one counts where `coverage` says so, and rays
    /// go on through it elsewhere (alpha-tested leaves, glass). They get a
    /// tree of their own, so rays through the others take the plain test.
    pub fn build_covered(
        all: &[[Vec3; 3]],
        keep: impl Fn(usize) -> bool,
        partial: impl Fn(usize) -> bool,
        coverage: Coverage,
    ) -> Tracer {
        let (bvh, solid) = tree(all, |t| keep(t) && !partial(t));
        let (cut, cut_len) = tree(all, |t| keep(t) && partial(t));
        Tracer {
            bvh,
            partial: cut.map(|c| (c, coverage)),
            len: solid + cut_len,
        }
    }

    /// Closest hit along `origin + t·dir`, `t` in (0, `tmax`). `dir` need not be unit
    /// length; the returned `t` is in its units.
    #[inline]
    pub fn closest_hit(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Option<Hit> {
        let hit = self.closest_hit_unlogged(origin, dir, tmax);
        #[cfg(feature = "ray-log")]
        log::record(|| log::LoggedRay {
            origin,
            dir,
            tmax,
            occlusion: false,
            answer: hit.map_or(u32::MAX, |h| h.tri),
        });
        hit
    }

    // `inline`, not `always`: LLVM then keeps the traversal out of line, the
    // same code as before the log's wrapper existed.
    #[inline]
    fn closest_hit_unlogged(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Option<Hit> {
        let (d, len) = traversal_dir(dir)?;
        let o = Vec3A::from(origin);
        let mut h = self.bvh.as_ref().and_then(|bvh| bvh.closest(o, d, tmax * len));
        if let Some((cut, cover)) = &self.partial {
            // Only a covered hit nearer than the solid one.
            let reach = h.map_or(tmax * len, |h| h.t);
            h = cut.closest_covered(o, d, reach, &wide::Test(&**cover)).or(h);
        }
        let h = h?;
        Some(Hit {
            tri: h.tri,
            t: h.t / len,
            b1: h.b1,
            b2: h.b2,
        })
    }

    /// The surface nearest `p` on either side along the unit direction `n`,
    /// within `reach`: `[ahead, behind]`, each hit's `t` the signed distance
    /// from `p` along `n`; `ahead` is the least in (−`overlap`, `reach`),
    /// `behind` the greatest in (−`reach`, `overlap`). The same as a closest-hit
    /// ray each way from `p` (their starts `overlap` behind it), in one
    /// traversal (the normal bake's search: the whole bake 1.32× faster than
    /// with the two rays). Partly covered triangles count where they are
    /// there, as for every other query.
    #[inline]
    pub fn nearest_both_ways(&self, p: Vec3, n: Vec3, reach: f32, overlap: f32) -> [Option<Hit>; 2] {
        let Some((d, _)) = traversal_dir(n).filter(|_| reach > 0.0 && reach.is_finite() && overlap >= 0.0) else {
            return [None, None];
        };
        // One ray along the whole segment, from its far end behind `p`.
        let pivot = reach + overlap;
        let org = Vec3A::from(p) - d * pivot;
        let window = (pivot, reach, overlap);
        let mut best = self
            .bvh
            .as_ref()
            .map_or([None, None], |bvh| bvh.nearest_both_ways(org, d, pivot, reach, overlap));
        if let Some((cut, cover)) = &self.partial {
            // Per side, the covered hit where it is nearer the pivot.
            let [ahead, behind] = cut.nearest_both_ways_covered(org, d, window, &wide::Test(&**cover));
            let nearer = |a: Option<WideHit>, b: Option<WideHit>| match (a, b) {
                (Some(a), Some(b)) => Some(if (a.t - pivot).abs() < (b.t - pivot).abs() {
                    a
                } else {
                    b
                }),
                (a, b) => a.or(b),
            };
            best = [nearer(ahead, best[0]), nearer(behind, best[1])];
        }
        best.map(|h| {
            h.map(|h| Hit {
                tri: h.tri,
                t: h.t - pivot,
                b1: h.b1,
                b2: h.b2,
            })
        })
    }

    /// True when anything lies on the open segment `origin + t·dir`, `t` in (0, `tmax`).
    #[inline]
    pub fn occluded(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        let blocked = self.occluded_unlogged(origin, dir, tmax);
        #[cfg(feature = "ray-log")]
        log::record(|| log::LoggedRay {
            origin,
            dir,
            tmax,
            occlusion: true,
            answer: blocked as u32,
        });
        blocked
    }

    #[inline]
    fn occluded_unlogged(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        let Some((d, len)) = traversal_dir(dir) else {
            return false;
        };
        let o = Vec3A::from(origin);
        self.bvh.as_ref().is_some_and(|bvh| bvh.any(o, d, tmax * len))
            || self
                .partial
                .as_ref()
                .is_some_and(|(cut, cover)| cut.any_covered(o, d, tmax * len, &wide::Test(&**cover)))
    }

    /// Number of triangles in the BVH.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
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
        // Regression: obvhs 0.4's CWBVH culled node boxes that end within 1e-4 of
        // the origin; the 4-wide box test starts at 0.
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
        // Regression: obvhs 0.4's CWBVH culled everything for a −0.0 direction
        // component; the 4-wide box test picks planes by the same sign as 1/d.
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

    /// A hashed number in [0, 1).
    fn unit(i: u64) -> f32 {
        (crate::trace::sample::mix64(i) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// A hashed point in [0, 1)³.
    fn point(i: u64) -> Vec3 {
        Vec3::new(unit(3 * i), unit(3 * i + 1), unit(3 * i + 2))
    }

    /// 3000 random triangles in [−1, 1]³ of sizes spread over three decades
    /// (many pre-split, many per leaf).
    fn soup() -> Vec<[Vec3; 3]> {
        (0..3000u64)
            .map(|k| {
                let c = point(k * 10) * 2.0 - Vec3::ONE;
                let s = 10f32.powf(unit(k * 10 + 9) * 3.0 - 3.0);
                [c, c + (point(k * 10 + 3) - 0.5) * s, c + (point(k * 10 + 6) - 0.5) * s]
            })
            .collect()
    }

    #[test]
    fn the_tree_finds_exactly_what_brute_force_finds() {
        // A soup of 3000 random triangles of sizes spread over three decades
        // (many pre-split, many per leaf), 20,000 rays from inside and outside:
        // the closest hit has exactly the brute-force minimum distance (the same
        // bits, the same triangle barring exact ties), and occlusion agrees;
        // closest-hit rays in both child orders (this soup's tree is small
        // enough for the distance sort; the octant order is forced on too).
        let tris = soup();
        let mut tr = Tracer::build(&tris);
        let bvh = tr.bvh.as_mut().expect("a tree");
        assert!(!bvh.octant_ordered(), "the soup should fit the distance sort's size");
        assert!(
            bvh.orders_are_permutations(),
            "every octant order visits each lane once"
        );
        for octant in [false, true] {
            tr.bvh.as_mut().expect("a tree").set_octant_ordered(octant);
            brute_force_agrees(&tris, &tr, octant);
        }
    }

    fn brute_force_agrees(tris: &[[Vec3; 3]], tr: &Tracer, octant: bool) {
        let (mut hits, mut checked) = (0, 0);
        for r in 0..20_000u64 {
            let o = (point(1_000_000 + r) * 2.0 - Vec3::ONE) * if r % 2 == 0 { 1.0 } else { 3.0 };
            let d = (point(2_000_000 + r) - Vec3::splat(0.5)).normalize_or(Vec3::X);
            let d = if r % 2 == 1 {
                (-o + (point(3_000_000 + r) - 0.5) * 0.5).normalize_or(Vec3::X)
            } else {
                d
            };
            let tmax = if r % 3 == 0 { 0.3 } else { f32::INFINITY };
            // The tracer's own unit direction, so both sides compute the same bits.
            let (td, len) = traversal_dir(d).expect("a unit direction");
            let pre = RayPre::new(Vec3A::from(o), td);
            let mut best: Option<(f32, u32)> = None;
            for (i, t) in tris.iter().enumerate() {
                let lim = best.map_or(tmax * len, |b| b.0);
                if let Some((t, _, _)) = pre.intersect(&t.map(Vec3A::from), lim) {
                    best = Some((t, i as u32));
                }
            }
            let best = best.map(|(t, i)| (t / len, i));
            let got = tr.closest_hit(o, d, tmax);
            assert_eq!(
                got.map(|h| h.t.to_bits()),
                best.map(|b| b.0.to_bits()),
                "ray {r}, octant order {octant}"
            );
            if let (Some(g), Some(b)) = (got, best) {
                hits += 1;
                checked += (g.tri == b.1) as u32;
            }
            assert_eq!(tr.occluded(o, d, tmax), best.is_some(), "ray {r}: occlusion");
        }
        assert!(hits > 5000, "{hits} hits: the test must exercise hits");
        assert!(
            checked * 1000 >= hits * 999,
            "{checked} of {hits} hits on the same triangle"
        );
    }

    #[test]
    fn both_ways_finds_what_two_rays_find() {
        // The triangle soup (`soup`); 20,000 points with random directions and
        // reaches: `nearest_both_ways` finds, per side, the hit a brute-force
        // pass over every triangle finds on its own line (the same bits), and
        // the same distances as a closest-hit ray each way (within rounding:
        // those rays start elsewhere on the line).
        let tris = soup();
        let tr = Tracer::build(&tris);
        let (mut found, mut both) = (0, 0);
        for r in 0..20_000u64 {
            let o = point(4_000_000 + r) * 2.0 - Vec3::ONE;
            let n = (point(5_000_000 + r) - Vec3::splat(0.5)).normalize_or(Vec3::X);
            let reach = 0.02 + unit(6_000_000 + r) * 0.3;
            let overlap = if r % 2 == 0 { 0.0 } else { 1e-3 };
            let got = tr.nearest_both_ways(o, n, reach, overlap);
            // Brute force on the traversal's own ray.
            let pivot = reach + overlap;
            let (d, _) = traversal_dir(n).expect("a unit direction");
            let org = Vec3A::from(o) - d * pivot;
            let pre = RayPre::new(org, d);
            let (mut f, mut b): (Option<f32>, Option<f32>) = (None, None);
            for t in &tris {
                if let Some((t, _, _)) = pre.intersect(&t.map(Vec3A::from), 2.0 * reach + overlap + pivot) {
                    let s = t - pivot;
                    if s > -overlap && s < reach && f.is_none_or(|f| s < f) {
                        f = Some(s);
                    }
                    if s < overlap && s > -reach && b.is_none_or(|b| s > b) {
                        b = Some(s);
                    }
                }
            }
            assert_eq!(got[0].map(|h| h.t.to_bits()), f.map(f32::to_bits), "point {r}: ahead");
            assert_eq!(got[1].map(|h| h.t.to_bits()), b.map(f32::to_bits), "point {r}: behind");
            // Two rays from `overlap` behind the point, one each way.
            let fwd = tr
                .closest_hit(o - n * overlap, n, reach + overlap)
                .map(|h| h.t - overlap);
            let back = tr
                .closest_hit(o + n * overlap, -n, reach + overlap)
                .map(|h| overlap - h.t);
            for (g, ray) in [(got[0], fwd), (got[1], back)] {
                if let (Some(g), Some(ray)) = (g, ray) {
                    assert!((g.t - ray).abs() < 1e-5, "point {r}: {} against {ray}", g.t);
                    both += 1;
                }
                found += g.is_some() as u32;
            }
        }
        assert!(
            found > 2000 && both * 100 >= found * 99,
            "{found} found, {both} also by the rays"
        );
    }

    #[test]
    fn empty_scene_never_hits() {
        let tr = Tracer::build(&[]);
        assert!(tr.closest_hit(Vec3::ZERO, Vec3::X, 1.0).is_none());
        assert!(!tr.occluded(Vec3::ZERO, Vec3::X, 1.0));
    }
}
