//! Choosing an emissive triangle by what the shading point sees: a bounding
//! volume hierarchy over the emitters whose nodes bound position, power and
//! emission directions, descended by each child's importance at the point
//! (pbrt-v4 §12.6.3, `BVHLightSampler`; Conty Estevez & Kulla, "Importance
//! Sampling of Many Lights with Adaptive Tree Splitting", 2018).
//!
//! The importance is pbrt-v4's `LightBounds::Importance`: power over clamped
//! squared distance, times the cosine of the smallest angle between the
//! emission cone and the direction to the point, times the cosine of the
//! smallest angle between the receiver's normal and the bounds, each angle
//! widened by the angle the bounds subtend. It is conservative: a cluster that
//! can light the point never gets importance 0, so the estimator stays
//! unbiased; only its variance depends on the tree. The receiver is
//! one-sided (a Lambertian light-map texel), so the normal term uses the
//! signed cosine and bounds wholly below the horizon get 0.
//!
//! The tree is built top-down with pbrt's surface-area-orientation heuristic
//! over 12 buckets per axis. The probability of a given triangle at a point
//! (needed for multiple importance sampling when a BSDF ray hits an emitter)
//! is the product of the branch probabilities from the root to its leaf, found
//! by walking up the parent links. A texel's samples, which all start within
//! its square, take the root's branch once at the texel's own point
//! ([`LightTree::root_at`]); sampling and the pmf take the same branch, so the
//! estimator stays unbiased.

use glam::{Quat, Vec3};
use std::f32::consts::PI;

/// Bounds of one emitter or a cluster (pbrt-v4 `LightBounds`).
#[derive(Clone, Copy, Debug)]
struct Bounds {
    lo: Vec3,
    hi: Vec3,
    /// Power (emitted luminance × area, ×2 when two-sided).
    phi: f32,
    /// Axis of the cone of emission normals, and its half-angle cosine.
    w: Vec3,
    cos_o: f32,
    /// Cosine of the spread of emission around each normal (π/2: cos 0).
    cos_e: f32,
    two_sided: bool,
}

/// `cos(max(θa − θb, 0))` from sines and cosines (pbrt's `cosSubClamped`).
#[inline]
fn cos_sub(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        1.0
    } else {
        cos_a * cos_b + sin_a * sin_b
    }
}

/// `sin(max(θa − θb, 0))` (pbrt's `sinSubClamped`).
#[inline]
fn sin_sub(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        0.0
    } else {
        sin_a * cos_b - cos_a * sin_b
    }
}

#[inline]
fn safe_sqrt(x: f32) -> f32 {
    x.max(0.0).sqrt()
}

impl Bounds {
    fn centre(&self) -> Vec3 {
        (self.lo + self.hi) * 0.5
    }

    fn union(a: &Bounds, b: &Bounds) -> Bounds {
        if a.phi == 0.0 {
            return *b;
        }
        if b.phi == 0.0 {
            return *a;
        }
        let (w, cos_o) = cone_union(a.w, a.cos_o, b.w, b.cos_o);
        Bounds {
            lo: a.lo.min(b.lo),
            hi: a.hi.max(b.hi),
            phi: a.phi + b.phi,
            w,
            cos_o,
            cos_e: a.cos_e.min(b.cos_e),
            two_sided: a.two_sided || b.two_sided,
        }
    }
}

/// A node's bounds as its importance reads them, with what depends on the
/// bounds alone computed once, at the build (the centre, the diagonal and the
/// cone's sine were 2 of the 6 square roots of every call).
#[derive(Clone, Copy, Debug)]
struct Importance {
    centre: Vec3,
    /// Half the diagonal (the squared distance's floor), and its square (the
    /// bounding sphere's radius²).
    half_diag: f32,
    r2: f32,
    phi: f32,
    w: Vec3,
    cos_o: f32,
    sin_o: f32,
    cos_e: f32,
    two_sided: bool,
}

impl Importance {
    fn of(b: &Bounds) -> Importance {
        let diag = (b.hi - b.lo).length();
        Importance {
            centre: b.centre(),
            half_diag: diag * 0.5,
            r2: diag * diag * 0.25,
            phi: b.phi,
            w: b.w,
            cos_o: b.cos_o,
            sin_o: safe_sqrt(1.0 - b.cos_o * b.cos_o),
            cos_e: b.cos_e,
            two_sided: b.two_sided,
        }
    }

    /// Importance of the bounds for a receiver at `p` with unit normal `n`.
    #[inline]
    fn at(&self, p: Vec3, n: Vec3) -> f32 {
        let pc = self.centre;
        let dc2 = p.distance_squared(pc);
        let d2 = dc2.max(self.half_diag);
        // Direction from the bounds to the receiver.
        let to_p = (p - pc).normalize_or_zero();
        let mut cos_w = self.w.dot(to_p);
        if self.two_sided {
            cos_w = cos_w.abs();
        }
        let sin_w = safe_sqrt(1.0 - cos_w * cos_w);
        // Angle the bounds subtend at p (its bounding sphere; all directions inside).
        let r2 = self.r2;
        let cos_b = if dc2 < r2 { -1.0 } else { safe_sqrt(1.0 - r2 / dc2) };
        let sin_b = safe_sqrt(1.0 - cos_b * cos_b);
        // Smallest angle between the emission cone and the direction to p.
        let cos_x = cos_sub(sin_w, cos_w, self.sin_o, self.cos_o);
        let sin_x = sin_sub(sin_w, cos_w, self.sin_o, self.cos_o);
        let cos_p = cos_sub(sin_x, cos_x, sin_b, cos_b);
        if cos_p <= self.cos_e {
            return 0.0;
        }
        // The receiver's side: signed, the texel sees its upper hemisphere only.
        let cos_i = n.dot(-to_p);
        let sin_i = safe_sqrt(1.0 - cos_i * cos_i);
        let cos_pi = cos_sub(sin_i, cos_i, sin_b, cos_b);
        (self.phi * cos_p / d2 * cos_pi).max(0.0)
    }
}

/// The smallest cone holding two cones (pbrt-v4 `Union(DirectionCone, DirectionCone)`).
fn cone_union(wa: Vec3, cos_a: f32, wb: Vec3, cos_b: f32) -> (Vec3, f32) {
    let theta_a = cos_a.clamp(-1.0, 1.0).acos();
    let theta_b = cos_b.clamp(-1.0, 1.0).acos();
    let theta_d = wa.dot(wb).clamp(-1.0, 1.0).acos();
    if (theta_d + theta_b).min(PI) <= theta_a {
        return (wa, cos_a);
    }
    if (theta_d + theta_a).min(PI) <= theta_b {
        return (wb, cos_b);
    }
    let theta_o = (theta_a + theta_d + theta_b) / 2.0;
    if theta_o >= PI {
        return (wa, -1.0);
    }
    let axis = wa.cross(wb);
    if axis.length_squared() == 0.0 {
        return (wa, -1.0);
    }
    let w = Quat::from_axis_angle(axis.normalize(), theta_o - theta_a) * wa;
    (w.normalize(), theta_o.cos())
}

/// pbrt-v4's `EvaluateCost`: power × orientation measure × surface area, with
/// the aspect factor for splitting along `axis` of `extent`.
fn cost(b: &Bounds, extent: Vec3, axis: usize) -> f32 {
    let theta_o = b.cos_o.clamp(-1.0, 1.0).acos();
    let theta_e = b.cos_e.clamp(-1.0, 1.0).acos();
    let theta_w = (theta_o + theta_e).min(PI);
    let sin_o = safe_sqrt(1.0 - b.cos_o * b.cos_o);
    let m_omega = 2.0 * PI * (1.0 - b.cos_o)
        + PI / 2.0 * (2.0 * theta_w * sin_o - (theta_o - 2.0 * theta_w).cos() - 2.0 * theta_o * sin_o + b.cos_o);
    let kr = extent.max_element() / extent[axis].max(f32::MIN_POSITIVE);
    let d = b.hi - b.lo;
    let area = 2.0 * (d.x * d.y + d.y * d.z + d.z * d.x);
    b.phi * m_omega * kr * area
}

/// A node: its bounds (as the importance reads them), and either two
/// children or one emitter.
#[derive(Clone, Copy, Debug)]
struct Node {
    imp: Importance,
    /// Children `(left, right)`, or `None` for a leaf.
    kids: Option<(u32, u32)>,
    /// The emitter (index into the build's list) of a leaf.
    emitter: u32,
    parent: u32,
}

/// One emitter as the tree takes it.
pub struct Emitter {
    pub lo: Vec3,
    pub hi: Vec3,
    pub power: f32,
    /// Unit geometric normal.
    pub normal: Vec3,
    pub two_sided: bool,
}

/// The light tree over a bake's emissive triangles.
pub struct LightTree {
    nodes: Vec<Node>,
    /// Leaf node of each emitter.
    leaf: Vec<u32>,
}

const BUCKETS: usize = 12;

impl LightTree {
    /// Build over `emitters` (none may have zero power).
    pub fn build(emitters: &[Emitter]) -> LightTree {
        let leaf_bounds: Vec<Bounds> = emitters
            .iter()
            .map(|e| Bounds {
                lo: e.lo,
                hi: e.hi,
                phi: e.power,
                w: e.normal,
                cos_o: 1.0,
                cos_e: 0.0,
                two_sided: e.two_sided,
            })
            .collect();
        let mut tree = LightTree {
            nodes: Vec::with_capacity(2 * emitters.len()),
            leaf: vec![0; emitters.len()],
        };
        if emitters.is_empty() {
            return tree;
        }
        let mut ids: Vec<u32> = (0..emitters.len() as u32).collect();
        let union = |ids: &[u32]| {
            ids.iter()
                .map(|&i| leaf_bounds[i as usize])
                .reduce(|a, b| Bounds::union(&a, &b))
                .expect("non-empty range")
        };
        // Each node is pushed with its bounds and parent when its range is
        // known, and becomes a leaf or gets its children when the work list
        // (iterative, so any depth is safe) reaches it.
        let node = |b: &Bounds, parent: u32| Node {
            imp: Importance::of(b),
            kids: None,
            emitter: u32::MAX,
            parent,
        };
        // Each node's full bounds, which only the split reads (the build's alone).
        let mut bounds = vec![union(&ids)];
        tree.nodes.push(node(&bounds[0], u32::MAX));
        let mut work = vec![(0usize, ids.len(), 0u32)];
        while let Some((start, end, slot)) = work.pop() {
            if end - start == 1 {
                tree.nodes[slot as usize].emitter = ids[start];
                tree.leaf[ids[start] as usize] = slot;
                continue;
            }
            let mid = start + split(&mut ids[start..end], &bounds[slot as usize], &leaf_bounds);
            let l = tree.nodes.len() as u32;
            let (lb, rb) = (union(&ids[start..mid]), union(&ids[mid..end]));
            tree.nodes.push(node(&lb, slot));
            tree.nodes.push(node(&rb, slot));
            bounds.extend([lb, rb]);
            tree.nodes[slot as usize].kids = Some((l, l + 1));
            work.push((start, mid, l));
            work.push((mid, end, l + 1));
        }
        tree
    }

    /// Probability of descending into the left child of interior node `node`
    /// at (`p`, `n`): by importance, or by power where both children have
    /// importance 0 (pbrt-v4 gives up there; on a scattered soup that threw
    /// away over half of the draws at some points, see the tests).
    #[inline]
    fn left_probability(&self, l: u32, r: u32, p: Vec3, n: Vec3) -> f32 {
        let (nl, nr) = (&self.nodes[l as usize].imp, &self.nodes[r as usize].imp);
        let (il, ir) = (nl.at(p, n), nr.at(p, n));
        let sum = il + ir;
        if sum > 0.0 && sum.is_finite() {
            il / sum
        } else {
            nl.phi / (nl.phi + nr.phi)
        }
    }

    /// The probability of descending into the root's left child at (`p`,
    /// `n`); None where the root is a leaf (one emitter) or the tree is empty.
    /// A texel's samples, all within its square, take it once at the texel's
    /// own point ([`Self::sample`]'s `root`).
    pub fn root_at(&self, p: Vec3, n: Vec3) -> Option<f32> {
        let (l, r) = self.nodes.first()?.kids?;
        Some(self.left_probability(l, r, p, n))
    }

    /// Choose an emitter for the receiver at `p` with normal `n` using `u` in
    /// [0, 1): the emitter's index and the probability of choosing it. None
    /// only for an empty tree. With `root` (from [`Self::root_at`] at a point
    /// nearby), the root's branch is taken by it instead of at `p`: another
    /// distribution over the same emitters, as unbiased, which [`Self::pmf`]
    /// with the same `root` gives the probabilities of.
    #[inline]
    pub fn sample(&self, mut u: f32, p: Vec3, n: Vec3, root: Option<f32>) -> Option<(u32, f32)> {
        let mut node = self.nodes.first()?;
        let mut pmf = 1.0f32;
        // The given branch serves the root only: taken on the first level.
        let mut root = root;
        while let Some((l, r)) = node.kids {
            let pl = root.take().unwrap_or_else(|| self.left_probability(l, r, p, n));
            if u < pl {
                u = (u / pl).min(ONE_BELOW);
                pmf *= pl;
                node = &self.nodes[l as usize];
            } else {
                let pr = 1.0 - pl;
                u = ((u - pl) / pr).clamp(0.0, ONE_BELOW);
                pmf *= pr;
                node = &self.nodes[r as usize];
            }
        }
        Some((node.emitter, pmf))
    }

    /// The probability that [`Self::sample`] at (`p`, `n`) with `root`
    /// chooses `emitter`: the same branch probabilities, multiplied from its
    /// leaf up to the root.
    #[inline]
    pub fn pmf(&self, emitter: u32, p: Vec3, n: Vec3, root: Option<f32>) -> f32 {
        let mut node = self.leaf[emitter as usize];
        let mut pmf = 1.0f32;
        while node != 0 {
            let parent = self.nodes[node as usize].parent;
            let (l, r) = self.nodes[parent as usize].kids.expect("parent has children");
            let pl = match root.filter(|_| parent == 0) {
                Some(pl) => pl,
                None => self.left_probability(l, r, p, n),
            };
            pmf *= if node == l { pl } else { 1.0 - pl };
            node = parent;
        }
        pmf
    }
}

/// The largest f32 below 1.
const ONE_BELOW: f32 = 1.0 - f32::EPSILON / 2.0;

/// Reorder `ids` and return the split point by the surface-area-orientation
/// heuristic over [`BUCKETS`] buckets on each axis of the centroid bounds (a
/// median split where all centroids coincide).
fn split(ids: &mut [u32], all: &Bounds, leaf: &[Bounds]) -> usize {
    let (clo, chi) = ids.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &i| {
        let c = leaf[i as usize].centre();
        (lo.min(c), hi.max(c))
    });
    let extent = all.hi - all.lo;
    // The bucket of emitter `i` along `axis`, or None where the centroids do
    // not spread along it.
    let bucket = |i: u32, axis: usize| {
        let w = chi[axis] - clo[axis];
        (w > 0.0)
            .then(|| (((leaf[i as usize].centre()[axis] - clo[axis]) / w * BUCKETS as f32) as usize).min(BUCKETS - 1))
    };
    let mut best: Option<(f32, usize, usize)> = None;
    for axis in 0..3 {
        let mut bins: [Option<Bounds>; BUCKETS] = [None; BUCKETS];
        for &i in ids.iter() {
            let Some(k) = bucket(i, axis) else { break };
            let b = leaf[i as usize];
            bins[k] = Some(bins[k].map_or(b, |a| Bounds::union(&a, &b)));
        }
        for cut in 1..BUCKETS {
            let side =
                |r: std::ops::Range<usize>| bins[r].iter().flatten().copied().reduce(|a, b| Bounds::union(&a, &b));
            let (Some(a), Some(b)) = (side(0..cut), side(cut..BUCKETS)) else {
                continue;
            };
            let c = cost(&a, extent, axis) + cost(&b, extent, axis);
            if c.is_finite() && best.is_none_or(|(bc, _, _)| c < bc) {
                best = Some((c, axis, cut));
            }
        }
    }
    let mid = match best {
        Some((_, axis, cut)) => {
            // Stable partition: deterministic and order-preserving.
            let (l, r): (Vec<u32>, Vec<u32>) = ids.iter().partition(|&&i| bucket(i, axis).is_some_and(|k| k < cut));
            ids[..l.len()].copy_from_slice(&l);
            ids[l.len()..].copy_from_slice(&r);
            l.len()
        }
        None => ids.len() / 2,
    };
    if mid == 0 || mid == ids.len() {
        ids.len() / 2
    } else {
        mid
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::sample::mix64;

    fn unit(i: u64) -> f32 {
        (mix64(i) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// 200 small emitters scattered over a box, facing every way.
    fn soup() -> Vec<Emitter> {
        (0..200u64)
            .map(|k| {
                let c = Vec3::new(unit(k * 8), unit(k * 8 + 1), unit(k * 8 + 2)) * 4.0 - 2.0;
                let n = (Vec3::new(unit(k * 8 + 3), unit(k * 8 + 4), unit(k * 8 + 5)) - 0.5).normalize_or(Vec3::Y);
                Emitter {
                    lo: c - 0.05,
                    hi: c + 0.05,
                    power: 0.1 + unit(k * 8 + 6) * 10.0,
                    normal: n,
                    two_sided: k % 5 == 0,
                }
            })
            .collect()
    }

    #[test]
    fn probabilities_sum_to_one_and_match_sampling() {
        let e = soup();
        let t = LightTree::build(&e);
        for q in 0..20u64 {
            let p = Vec3::new(unit(900 + q * 3), unit(901 + q * 3), unit(902 + q * 3)) * 6.0 - 3.0;
            let n = (Vec3::new(unit(990 + q * 3), unit(991 + q * 3), unit(992 + q * 3)) - 0.5).normalize_or(Vec3::Y);
            // The root's branch at the point itself, and taken at another
            // point (as a texel's samples take it at the texel's own point).
            let elsewhere = t.root_at(Vec3::new(p.y, p.z, p.x) * 0.5, Vec3::new(n.z, n.x, n.y));
            assert!(elsewhere.is_some_and(|pl| (0.0..=1.0).contains(&pl)));
            for root in [None, elsewhere] {
                let total: f64 = (0..e.len() as u32).map(|i| t.pmf(i, p, n, root) as f64).sum();
                // The pmf returned with each sample is the one `pmf` gives.
                let mut counts = vec![0u32; e.len()];
                let (m, mut none) = (20_000, 0);
                for k in 0..m {
                    if let Some((i, pmf)) = t.sample((k as f32 + 0.5) / m as f32, p, n, root) {
                        let want = t.pmf(i, p, n, root);
                        assert!((pmf - want).abs() <= 1e-5 * want.max(1e-3), "{pmf} vs {want}");
                        counts[i as usize] += 1;
                    } else {
                        none += 1;
                    }
                }
                assert_eq!(none, 0);
                assert!((total - 1.0).abs() < 1e-4, "point {q}: pmfs sum to {total}");
                // Stratified u: each emitter's share is its pmf within 1/m per leaf boundary crossing.
                for (i, &c) in counts.iter().enumerate() {
                    let want = t.pmf(i as u32, p, n, root) as f64 * m as f64;
                    assert!(
                        (c as f64 - want).abs() <= 2.0 + want * 1e-3,
                        "point {q}, emitter {i}: {c} draws, {want:.1} expected"
                    );
                }
            }
            // Taken at the point itself, the root's branch is the tree's own.
            let own = t.root_at(p, n);
            for i in 0..e.len() as u32 {
                assert_eq!(t.pmf(i, p, n, own).to_bits(), t.pmf(i, p, n, None).to_bits());
            }
        }
    }

    #[test]
    fn an_emitter_that_can_light_the_point_is_never_skipped() {
        // Conservativeness: every emitter whose front faces the point and lies
        // above the point's horizon has pmf > 0.
        let e = soup();
        let t = LightTree::build(&e);
        let mut checked = 0;
        for q in 0..200u64 {
            let p = Vec3::new(unit(5000 + q * 3), unit(5001 + q * 3), unit(5002 + q * 3)) * 6.0 - 3.0;
            let n = (Vec3::new(unit(6000 + q * 3), unit(6001 + q * 3), unit(6002 + q * 3)) - 0.5).normalize_or(Vec3::Y);
            for (i, em) in e.iter().enumerate() {
                // Any corner of the emitter's box visible and facing: it can light p.
                let c = (em.lo + em.hi) * 0.5;
                let to_p = (p - c).normalize();
                let facing = if em.two_sided {
                    em.normal.dot(to_p) != 0.0
                } else {
                    em.normal.dot(to_p) > 0.0
                };
                if facing && n.dot(-to_p) > 0.0 {
                    checked += 1;
                    assert!(t.pmf(i as u32, p, n, None) > 0.0, "point {q}: emitter {i} skipped");
                }
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn a_single_emitter_is_always_chosen() {
        let e = [Emitter {
            lo: Vec3::new(-1.0, 1.0, -1.0),
            hi: Vec3::new(1.0, 1.0, 1.0),
            power: 1.0,
            normal: Vec3::NEG_Y,
            two_sided: false,
        }];
        let t = LightTree::build(&e);
        assert_eq!(t.sample(0.3, Vec3::ZERO, Vec3::Y, None), Some((0, 1.0)));
        assert_eq!(t.root_at(Vec3::ZERO, Vec3::Y), None);
        assert_eq!(t.pmf(0, Vec3::ZERO, Vec3::Y, None), 1.0);
        assert!(LightTree::build(&[]).sample(0.3, Vec3::ZERO, Vec3::Y, None).is_none());
    }
}
