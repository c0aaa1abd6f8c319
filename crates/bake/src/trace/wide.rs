//! The tracer's acceleration structure: a 4-wide BVH with float boxes and
//! 4-triangle leaf packets, traversed and intersected four lanes at a time.
//!
//! - Build: obvhs builds the binary tree (PLOC, Meister & Bittner 2018, with
//!   reinsertion, Meister et al. 2021) over triangle boxes pre-split along their
//!   longest axis (obvhs `split_aabbs_preset`, after Dammertz & Keller's early
//!   split clipping), and this module collapses it into 4-wide nodes, opening the
//!   child of largest surface area first (Wald, Benthin, Boulos, "Getting Rid of
//!   Packets", 2008). A subtree of at most four triangles becomes one leaf packet.
//!   Each node's children are then ordered for occlusion rays by their chance
//!   of blocking a ray over the cost of finding out (Ize & Hansen's RTSAH order,
//!   2011; see `Bvh4::order_for_occlusion`). Closest-hit rays visit a node's
//!   hit children nearest first: sorted by entry distance in trees that fit a
//!   core's L2, and in larger ones in a per-octant order stored in the node
//!   (front to back along the collapsed binary splits, as the QBVH of
//!   Dammertz, Hanika & Keller's "Shallow Bounding Volume Hierarchies", EGSR
//!   2008, orders its children by their split axes), pushed without a branch
//!   per child (see `OCTANT_ORDER_BYTES` for the measurements).
//! - Layout: one node is six `Vec4`s of child slab planes and four child
//!   references, 128 bytes, cache-line aligned; a leaf packet holds its
//!   triangles' vertices structure-of-arrays (`v[vertex][axis]` over the four
//!   lanes), so the per-ray axis permutation of the watertight test picks arrays
//!   instead of shuffling lanes. This is Embree's BVH4 + triangle4 design (Wald et
//!   al., "Embree: A Kernel Framework for Efficient CPU Ray Tracing", SIGGRAPH 2014).
//! - Box test: slabs with the reciprocal direction; the far distance is scaled by
//!   1 + 2γ₃ so that rounding never culls a box the ray touches (Ize, "Robust BVH
//!   Ray Traversal", JCGT 2(2), 2013). Boxes are also padded at build time
//!   (see `Tracer::build_subset`).
//! - Triangle test: Woop, Benthin & Wald's watertight test on four lanes. Every
//!   lane computes exactly the operations of the scalar [`super::RayPre`] test,
//!   in the same order and without fused multiply-adds, so it returns the same
//!   bits; lanes where an edge function is exactly zero are redone by the scalar
//!   test, which falls back to double precision there.
//!
//! `glam::Vec4` is SSE2 on x86-64, NEON on AArch64 and scalar elsewhere, so this
//! needs no intrinsics and no target features.

use super::RayPre;
use glam::{BVec4A, Vec3A, Vec4};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::{Bvh2, node::Bvh2Node},
    triangle::Triangle,
};
use std::mem::MaybeUninit;

/// Child reference: a node index, or `LEAF | packet index`.
const LEAF: u32 = 1 << 31;
/// Most triangles in one leaf packet (the lane count).
const LANES: usize = 4;
/// 1 + 2γ₃ (γₙ = nu/(1 − nu), u = 2⁻²⁴): Ize's conservative far-distance factor.
const FAR_SCALE: f32 = 1.0 + 2.0 * (3.0 * f32::EPSILON * 0.5) / (1.0 - 3.0 * f32::EPSILON * 0.5);
/// Smallest |direction component| before its reciprocal is clamped (keeps
/// slab distances finite: no 0·∞).
const MIN_DIR: f32 = 1e-20;

/// Four children's slabs: `b[0..2]` = min/max x, `b[2..4]` y, `b[4..6]` z.
/// Empty slots hold min = +∞, max = −∞, which no ray hits.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Node {
    b: [Vec4; 6],
    child: [u32; 4],
    /// Per ray octant (direction signs: bit 0 x < 0, bit 1 y, bit 2 z), the
    /// lanes front to back along the collapsed binary tree's splits, two bits
    /// a lane, the first to visit lowest.
    order: [u8; 8],
}

/// Up to four triangles, structure of arrays: `v[vertex][axis]` holds that
/// coordinate for the four lanes. Unused lanes repeat the last triangle.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Packet {
    v: [[Vec4; 3]; 3],
    /// The caller's triangle index per lane.
    id: [u32; 4],
}

/// Which of a tree's hits count: every one ([`Solid`], the plain traversal),
/// or those a test accepts ([`Test`]: alpha-tested or translucent triangles,
/// kept in a tree of their own so that opaque rays never pay for the test).
pub trait Cover {
    /// Every hit counts: no test, and the plain traversal's code.
    const ALL: bool;
    /// Whether the hit on triangle `tri` (the caller's index) at barycentrics
    /// (`b1`, `b2`) counts.
    fn covers(&self, tri: u32, b1: f32, b2: f32) -> bool;
}

/// Every hit counts.
pub struct Solid;

impl Cover for Solid {
    const ALL: bool = true;
    #[inline(always)]
    fn covers(&self, _: u32, _: f32, _: f32) -> bool {
        true
    }
}

/// The hits a function accepts.
pub struct Test<'a>(pub &'a (dyn Fn(u32, f32, f32) -> bool + Send + Sync));

impl Cover for Test<'_> {
    const ALL: bool = false;
    #[inline]
    fn covers(&self, tri: u32, b1: f32, b2: f32) -> bool {
        (self.0)(tri, b1, b2)
    }
}

/// A 4-wide BVH over triangles.
pub struct Bvh4 {
    nodes: Vec<Node>,
    packets: Vec<Packet>,
    /// The root reference (a node, or a leaf for scenes of up to four triangles).
    root: u32,
    /// Whether closest-hit rays visit children in their octant order
    /// ([`Node::order`]) rather than sorted by entry distance: for trees of
    /// more than [`OCTANT_ORDER_BYTES`].
    octant_ordered: bool,
}

/// Trees larger than this (nodes and packets) take the octant order for
/// closest-hit rays. About a core's L2 on the machines measured (512 KiB):
/// a tree that fits is traversed at the speed of its instructions, and the
/// distance sort, which enters the nearest child without a push and a pop,
/// wins (raw closest-hit rays, `kiln-bench raw`, octant against distance,
/// medians of 5–7 interleaved runs, 2026-12-18: demo 1.03×, Cornell box
/// 1.00×, an 8k-triangle terrain 1.01× and its camera rays 0.77×); a tree
/// that does not waits on memory, where the order's branch-free push keeps
/// the core running ahead instead of mispredicting on distances just loaded
/// (damaged helmet, 15k triangles: 1.23×; PICA PICA diorama 1.07–1.17×;
/// terrains of 32k–524k triangles 1.05–1.25×, diffuse bounces 0.98–1.12×,
/// camera rays 0.84–0.95×).
const OCTANT_ORDER_BYTES: usize = 512 << 10;

/// A closest hit in the caller's numbering: triangle, distance, barycentrics.
#[derive(Clone, Copy)]
pub struct WideHit {
    pub tri: u32,
    pub t: f32,
    pub b1: f32,
    pub b2: f32,
}

/// Per-ray constants of the box test.
struct RayBox {
    org: [Vec4; 3],
    inv: [Vec4; 3],
    /// Index into `Node::b` of the near plane per axis (0/1, 2/3, 4/5).
    near: [usize; 3],
    /// The direction's octant, as [`Node::order`] indexes it.
    octant: usize,
}

impl RayBox {
    #[inline(always)]
    fn new(org: Vec3A, dir: Vec3A) -> Self {
        // One vector division for the three reciprocals (each lane exactly the
        // scalar 1/d).
        let d = Vec3A::select(
            dir.abs().cmplt(Vec3A::splat(MIN_DIR)),
            Vec3A::splat(MIN_DIR).copysign(dir),
            dir,
        );
        let inv = Vec3A::ONE / d;
        RayBox {
            org: [Vec4::splat(org.x), Vec4::splat(org.y), Vec4::splat(org.z)],
            inv: [Vec4::splat(inv.x), Vec4::splat(inv.y), Vec4::splat(inv.z)],
            near: [
                usize::from(dir.x.is_sign_negative()),
                2 + usize::from(dir.y.is_sign_negative()),
                4 + usize::from(dir.z.is_sign_negative()),
            ],
            octant: usize::from(dir.x.is_sign_negative())
                | usize::from(dir.y.is_sign_negative()) << 1
                | usize::from(dir.z.is_sign_negative()) << 2,
        }
    }

    /// The four children's intervals along the ray: entry (at least 0) and
    /// exit, the exit scaled by `FAR_SCALE` (conservative); entry > exit where
    /// the ray misses a child.
    #[inline(always)]
    fn interval(&self, n: &Node) -> (Vec4, Vec4) {
        let slab = |axis: usize| {
            let near = self.near[axis];
            (
                (n.b[near] - self.org[axis]) * self.inv[axis],
                (n.b[near ^ 1] - self.org[axis]) * self.inv[axis],
            )
        };
        let (nx, fx) = slab(0);
        let (ny, fy) = slab(1);
        let (nz, fz) = slab(2);
        (nx.max(ny).max(nz.max(Vec4::ZERO)), fx.min(fy).min(fz) * FAR_SCALE)
    }

    /// Entry distances of the four children and the mask of those the ray
    /// enters within (0, `tmax`).
    #[inline(always)]
    fn hit(&self, n: &Node, tmax: f32) -> (Vec4, u32) {
        let (t0, t1) = self.interval(n);
        let t1 = t1.min(Vec4::splat(tmax));
        (t0, t0.cmple(t1).bitmask())
    }

    /// For [`Bvh4::nearest_both_ways`]: per child, the point of its interval
    /// nearest `pivot` (the interval's entry or exit, or `pivot` inside it),
    /// and the mask of children whose interval meets (`lo`, `hi`).
    #[inline(always)]
    fn nearest_to(&self, n: &Node, pivot: f32, lo: f32, hi: f32) -> (Vec4, u32) {
        let (t0, t1) = self.interval(n);
        let near = t0.max(Vec4::splat(pivot)).min(t1);
        let inside = t0.cmple(t1) & near.cmpgt(Vec4::splat(lo)) & near.cmplt(Vec4::splat(hi));
        (near, inside.bitmask())
    }
}

/// Per-ray constants of the four-lane watertight test.
struct RayTri {
    pre: RayPre,
    o: [Vec4; 3],
    sx: Vec4,
    sy: Vec4,
    sz: Vec4,
}

impl RayTri {
    #[inline(always)]
    fn new(pre: RayPre) -> Self {
        // From an array: `Vec3A`'s index is a branchy `match`.
        let org = pre.org.to_array();
        let o = [
            Vec4::splat(org[pre.kx]),
            Vec4::splat(org[pre.ky]),
            Vec4::splat(org[pre.kz]),
        ];
        RayTri {
            o,
            sx: Vec4::splat(pre.sx),
            sy: Vec4::splat(pre.sy),
            sz: Vec4::splat(pre.sz),
            pre,
        }
    }

    /// The four lanes' edge functions u, v, w, their sum det, the scaled
    /// distance and the mask of lanes hit in (0, `tmax`); None where an edge
    /// function is exactly 0 (the scalar test decides those). Lane for lane
    /// the same arithmetic as `RayPre::intersect`.
    #[inline(always)]
    fn lanes(&self, p: &Packet, tmax: f32) -> Option<([Vec4; 4], Vec4, BVec4A)> {
        let (kx, ky, kz) = (self.pre.kx, self.pre.ky, self.pre.kz);
        // Vertices relative to the origin, sheared (Woop et al. §3).
        let shear = |v: &[Vec4; 3]| {
            let x = v[kx] - self.o[0];
            let y = v[ky] - self.o[1];
            let z = v[kz] - self.o[2];
            (x - self.sx * z, y - self.sy * z, z)
        };
        let (ax, ay, az) = shear(&p.v[0]);
        let (bx, by, bz) = shear(&p.v[1]);
        let (cx, cy, cz) = shear(&p.v[2]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        let zero = Vec4::ZERO;
        if (u.cmpeq(zero) | v.cmpeq(zero) | w.cmpeq(zero)).any() {
            return None;
        }
        let miss_edge =
            (u.cmplt(zero) | v.cmplt(zero) | w.cmplt(zero)) & (u.cmpgt(zero) | v.cmpgt(zero) | w.cmpgt(zero));
        let det = u + v + w;
        let t_scaled = u * (self.sz * az) + v * (self.sz * bz) + w * (self.sz * cz);
        // Compare before dividing, sign-corrected (multiplying by ±1 is exact).
        let sign = Vec4::select(det.cmplt(zero), Vec4::NEG_ONE, Vec4::ONE);
        let ts = t_scaled * sign;
        let ds = det * sign;
        let ok = !miss_edge & det.cmpne(zero) & ts.cmpgt(zero) & ts.cmplt(Vec4::splat(tmax) * ds);
        Some(([u, v, w, det], t_scaled, ok))
    }

    /// Distances (∞ where missed) and barycentrics of the four lanes.
    #[inline(always)]
    fn hit(&self, p: &Packet, tmax: f32) -> (Vec4, Vec4, Vec4) {
        let Some(([_, v, w, det], t_scaled, ok)) = self.lanes(p, tmax) else {
            return self.hit_scalar(p, tmax);
        };
        let inv = Vec4::ONE / det;
        let t = Vec4::select(ok, t_scaled * inv, Vec4::INFINITY);
        (t, v * inv, w * inv)
    }

    /// Whether any lane is hit in (0, `tmax`): [`Self::hit`] without the
    /// distances and barycentrics (no division), for occlusion rays (+5 % of
    /// the demo's raw occlusion rays per second).
    #[inline(always)]
    fn any(&self, p: &Packet, tmax: f32) -> bool {
        match self.lanes(p, tmax) {
            Some((_, _, ok)) => ok.any(),
            None => self.hit_scalar(p, tmax).0.cmplt(Vec4::INFINITY).any(),
        }
    }

    /// The packet lane by lane through the scalar test (edge functions exactly 0).
    #[cold]
    fn hit_scalar(&self, p: &Packet, tmax: f32) -> (Vec4, Vec4, Vec4) {
        let (mut t, mut b1, mut b2) = ([f32::INFINITY; 4], [0.0; 4], [0.0; 4]);
        for lane in 0..LANES {
            let v = p.v.map(|c| Vec3A::new(c[0][lane], c[1][lane], c[2][lane]));
            if let Some((tl, u, w)) = self.pre.intersect(&v, tmax) {
                (t[lane], b1[lane], b2[lane]) = (tl, u, w);
            }
        }
        (Vec4::from_array(t), Vec4::from_array(b1), Vec4::from_array(b2))
    }
}

/// Traversal stack: [`STACK`] entries inline, left uninitialised (zeroing them would
/// cost as much as a few box tests per ray); deeper trees, which only
/// pathological inputs build, spill into a vector that allocates only then.
#[repr(C)]
struct Stack {
    len: usize,
    spill: Vec<(u32, f32)>,
    /// Last, apart from `len`: next to it, LLVM merged `len = 0` and the
    /// uninitialised buffer into one 776-byte `memset` per ray (2–3 % of a
    /// light-map bake).
    buf: MaybeUninit<[(u32, f32); STACK]>,
}

/// Inline stack entries.
const STACK: usize = 96;

impl Stack {
    #[inline(always)]
    fn new() -> Self {
        Stack {
            buf: MaybeUninit::uninit(),
            len: 0,
            spill: Vec::new(),
        }
    }
    #[inline(always)]
    fn push(&mut self, e: (u32, f32)) {
        if self.len < STACK {
            // SAFETY: `len < STACK`, in bounds of the array.
            unsafe { self.buf.as_mut_ptr().cast::<(u32, f32)>().add(self.len).write(e) };
            self.len += 1;
        } else {
            self.spill.push(e);
        }
    }
    /// Push the children of `child` hit in `mask` (entry distances `t`), in
    /// the reverse of `order` (see [`Node::order`]), so that the first in
    /// that order comes off first; without a branch per child: every lane is
    /// written, and the length grows by its hit bit.
    #[inline(always)]
    fn push_ordered(&mut self, child: &[u32; 4], t: Vec4, mask: u32, order: u8) {
        let t = t.to_array();
        if self.len + LANES > STACK || !self.spill.is_empty() {
            for k in (0..LANES).rev() {
                let lane = (order >> (2 * k) & 3) as usize;
                if mask >> lane & 1 != 0 {
                    self.push((child[lane], t[lane]));
                }
            }
            return;
        }
        let p = self.buf.as_mut_ptr().cast::<(u32, f32)>();
        for k in (0..LANES).rev() {
            let lane = (order >> (2 * k) & 3) as usize;
            // SAFETY: `len + LANES <= STACK`, so every write is in bounds.
            unsafe { p.add(self.len).write((child[lane], t[lane])) };
            self.len += (mask >> lane & 1) as usize;
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<(u32, f32)> {
        if let Some(e) = self.spill.pop() {
            return Some(e);
        }
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        // SAFETY: entries below `len` were written by `push`.
        Some(unsafe { self.buf.as_ptr().cast::<(u32, f32)>().add(self.len).read() })
    }
}

/// The occlusion traversal's stack: node references alone (any occluder will
/// do, so no distances), each node's hit children pushed without a branch per
/// child (every lane is written, and the length grows by its hit bit): the
/// number of hit children is data, and a loop over them mispredicted.
/// [`REFS`] entries inline, uninitialised; a stack that would outgrow them
/// spills into a vector, as [`Stack`] does.
struct RefStack {
    len: usize,
    spill: Vec<u32>,
    buf: MaybeUninit<[u32; REFS]>,
}

/// Inline entries of a [`RefStack`].
const REFS: usize = 128;

impl RefStack {
    #[inline(always)]
    fn new() -> Self {
        RefStack {
            len: 0,
            spill: Vec::new(),
            buf: MaybeUninit::uninit(),
        }
    }

    /// Push the children of `child` whose bit is set in `mask`, the highest
    /// lane first, so that the lowest (the first to try, see
    /// `Bvh4::order_for_occlusion`) comes off first.
    #[inline(always)]
    fn push_masked(&mut self, child: &[u32; 4], mask: u32) {
        if self.len + LANES > REFS || !self.spill.is_empty() {
            for lane in (0..LANES).rev() {
                if mask >> lane & 1 != 0 {
                    self.spill.push(child[lane]);
                }
            }
            return;
        }
        let p = self.buf.as_mut_ptr().cast::<u32>();
        for lane in (0..LANES).rev() {
            // SAFETY: `len + LANES <= REFS`, so every write is in bounds.
            unsafe { p.add(self.len).write(child[lane]) };
            self.len += (mask >> lane & 1) as usize;
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<u32> {
        if let Some(e) = self.spill.pop() {
            return Some(e);
        }
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        // SAFETY: entries below `len` were written by `push_masked`.
        Some(unsafe { self.buf.as_ptr().cast::<u32>().add(self.len).read() })
    }
}

/// True when the subtree of binary node `i` holds at most `limit` (< 8)
/// primitive references. Reads at most 2·`limit` − 1 of its nodes, stopping
/// once the references of the leaves found plus two per pending inner node
/// (each holds two leaves) exceed `limit`; `true` only once every leaf is
/// counted. No count pass over the whole tree, whose random reads cost the
/// 4-wide collapse of a 326k-triangle mesh a third of its time.
fn at_most_refs(n2: &[Bvh2Node], i: usize, limit: u32) -> bool {
    let (mut todo, mut nt) = ([0usize; 16], 1usize);
    todo[0] = i;
    // References found plus the lower bound for the pending inner nodes.
    let floor = |n: &Bvh2Node| if n.is_leaf() { n.prim_count } else { 2 };
    let mut bound = floor(&n2[i]);
    while nt > 0 {
        nt -= 1;
        let n = &n2[todo[nt]];
        if n.is_leaf() {
            continue;
        }
        let c = n.first_index as usize;
        bound = bound - 2 + floor(&n2[c]) + floor(&n2[c + 1]);
        if bound > limit || nt + 2 > todo.len() {
            return false;
        }
        todo[nt] = c;
        todo[nt + 1] = c + 1;
        nt += 2;
    }
    bound <= limit
}

/// [`Node::order`] for octant `oct` of the 4-wide node collapsed from binary
/// node `b` into lanes `kids` (binary nodes): the binary subtree between them
/// walked front to back, each split's nearer side first along the axis that
/// separates its two children's box centres most (the split's axis), lanes
/// missing from `kids` (empty slots) last.
fn octant_order(n2: &[Bvh2Node], b: usize, kids: &[usize], oct: usize) -> u8 {
    let (mut order, mut k) = (0u8, 0usize);
    let mut todo = [0usize; 8];
    let mut nt = 1;
    todo[0] = b;
    let mut placed = [false; LANES];
    while nt > 0 {
        nt -= 1;
        let i = todo[nt];
        if let Some(lane) = kids.iter().position(|&x| x == i) {
            order |= (lane as u8) << (2 * k);
            placed[lane] = true;
            k += 1;
            continue;
        }
        let c = n2[i].first_index as usize;
        let d = n2[c + 1].aabb.center() - n2[c].aabb.center();
        let axis = if d.x.abs() >= d.y.abs() && d.x.abs() >= d.z.abs() {
            0
        } else if d.y.abs() >= d.z.abs() {
            1
        } else {
            2
        };
        // Child c first where the ray runs from c's side towards c + 1's.
        let c_first = (d[axis] >= 0.0) == (oct >> axis & 1 == 0);
        let (first, second) = if c_first { (c, c + 1) } else { (c + 1, c) };
        // A stack: the second goes under the first.
        todo[nt] = second;
        todo[nt + 1] = first;
        nt += 2;
    }
    for (lane, _) in placed.iter().enumerate().filter(|(_, p)| !**p) {
        order |= (lane as u8) << (2 * k);
        k += 1;
    }
    order
}

/// Lanes of `mask` (bits 0..4) in order of their entry distance, nearest first.
#[inline(always)]
fn by_distance(t: Vec4, mut mask: u32, out: &mut [(u32, f32); 4]) -> usize {
    let t = t.to_array();
    let mut n = 0;
    while mask != 0 {
        let lane = mask.trailing_zeros();
        mask &= mask - 1;
        // Insertion into a list of at most four.
        let e = (lane, t[lane as usize]);
        let mut i = n;
        while i > 0 && out[i - 1].1 > e.1 {
            out[i] = out[i - 1];
            i -= 1;
        }
        out[i] = e;
        n += 1;
    }
    n
}

impl Bvh4 {
    /// Build over `tris` (degenerate ones included: the watertight test never
    /// hits them), reporting hits by the caller's indices `ids`; `pad(lo, hi)`
    /// widens each box.
    pub fn build(tris: &[[glam::Vec3; 3]], ids: &[u32], pad: impl Fn(Vec3A, Vec3A) -> Aabb) -> Bvh4 {
        debug_assert!(!tris.is_empty() && tris.len() == ids.len());
        // Pre-split boxes of large triangles (each piece's box is tight around the
        // triangle's part inside it), then pad every piece.
        let mut boxes: Vec<Aabb> = tris
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(Vec3A::from);
                Aabb::new(a.min(b).min(c), a.max(b).max(c))
            })
            .collect();
        let mut refs: Vec<u32> = (0..tris.len() as u32).collect();
        let (mut largest, mut mean) = (0.0f32, 0.0f64);
        for b in &boxes {
            largest = largest.max(b.half_area());
            mean += b.half_area() as f64;
        }
        mean /= boxes.len() as f64;
        // obvhs considers only boxes over three times the mean half area (its
        // own test, in f32): without one (an even mesh) there is nothing to
        // split, and no copy of the triangles to make for it.
        if largest.is_finite() && mean.is_finite() && largest > mean as f32 * 3.0 {
            let ot: Vec<Triangle> = tris
                .iter()
                .map(|t| Triangle {
                    v0: t[0].into(),
                    v1: t[1].into(),
                    v2: t[2].into(),
                })
                .collect();
            obvhs::splits::split_aabbs_preset(&mut boxes, &mut refs, &ot, mean as f32, largest);
        }
        for b in &mut boxes {
            *b = pad(b.min, b.max);
        }
        let p = BvhBuildParams::medium_build();
        let mut bvh2 = obvhs::ploc::PlocBuilder::with_capacity(boxes.len()).build(
            p.ploc_search_distance,
            &boxes,
            refs,
            p.sort_precision,
            p.search_depth_threshold,
        );
        bvh2.uses_spatial_splits = true;
        obvhs::bvh2::reinsertion::ReinsertionOptimizer::default().run(&mut bvh2, p.reinsertion_batch_ratio, None);
        let mut out = Bvh4 {
            nodes: Vec::new(),
            packets: Vec::new(),
            root: 0,
            octant_ordered: false,
        };
        out.root = out.collapse(&bvh2, tris, ids);
        out.order_for_occlusion();
        out.octant_ordered = size_of_val(&out.nodes[..]) + size_of_val(&out.packets[..]) > OCTANT_ORDER_BYTES;
        out
    }

    /// Reorder every node's children for occlusion rays, which visit them in
    /// lane order and stop at the first hit: by decreasing α/C, where α is the
    /// chance that a ray entering the child's box is blocked inside it and C the
    /// expected number of node and packet tests that finds out. For independent
    /// chances that order minimises the expected cost of the search (Ize &
    /// Hansen, "RTSAH Traversal Order for Occlusion Rays", EG 2011). Estimated
    /// bottom up for random rays, whose chance to meet a convex body is
    /// proportional to its surface area: a packet's triangles block
    /// 1 − Π(1 − min(1, aₜ/h)) of the rays through its box (aₜ a triangle's
    /// area, h the box's half area: a flat triangle's surface is 2aₜ, the box's
    /// 2h), at cost 1; a node enters child i with chance hᵢ/h, is blocked with
    /// 1 − Π(1 − (hᵢ/h)·αᵢ) and costs 1 + Σ(hᵢ/h)·Cᵢ. Only occlusion rays see
    /// the order (closest-hit rays take their own, see [`Node::order`]), and whichever
    /// child holds the hit, the answer is the same.
    fn order_for_occlusion(&mut self) {
        let lane_box = |n: &Node, lane: usize| {
            Aabb::new(
                Vec3A::new(n.b[0][lane], n.b[2][lane], n.b[4][lane]),
                Vec3A::new(n.b[1][lane], n.b[3][lane], n.b[5][lane]),
            )
        };
        let packet = |p: &Packet, h: f32| {
            let mut pass = 1.0f32;
            for lane in 0..LANES {
                // Unused lanes repeat the last triangle.
                if p.id[..lane].contains(&p.id[lane]) {
                    continue;
                }
                let v = p.v.map(|c| Vec3A::new(c[0][lane], c[1][lane], c[2][lane]));
                let a = 0.5 * (v[1] - v[0]).cross(v[2] - v[0]).length();
                pass *= 1.0 - if h > 0.0 { (a / h).min(1.0) } else { 1.0 };
            }
            (1.0 - pass, 1.0f32)
        };
        // (α, C) per node; children follow their parent in `nodes`.
        let mut est = vec![(0.0f32, 1.0f32); self.nodes.len()];
        for i in (0..self.nodes.len()).rev() {
            let mut n = self.nodes[i];
            let mut union = Aabb::INVALID;
            for lane in (0..LANES).filter(|&l| n.child[l] != u32::MAX) {
                union = union.union(&lane_box(&n, lane));
            }
            let h = union.half_area();
            let (mut pass, mut cost) = (1.0f32, 1.0f32);
            // Per lane: α/C (empty slots last) and the lane.
            let mut key = [(f32::NEG_INFINITY, 0usize); LANES];
            for (lane, k) in key.iter_mut().enumerate() {
                k.1 = lane;
                let c = n.child[lane];
                if c == u32::MAX {
                    continue;
                }
                let hc = lane_box(&n, lane).half_area();
                let (a, ci) = if c & LEAF != 0 {
                    packet(&self.packets[(c & !LEAF) as usize], hc)
                } else {
                    est[c as usize]
                };
                let enter = if h > 0.0 { (hc / h).min(1.0) } else { 1.0 };
                pass *= 1.0 - enter * a;
                cost += enter * ci;
                k.0 = a / ci;
            }
            est[i] = (1.0 - pass, cost);
            key.sort_by(|x, y| y.0.total_cmp(&x.0));
            let old = n;
            let mut to = [0u8; LANES];
            for (lane, &(_, from)) in key.iter().enumerate() {
                n.child[lane] = old.child[from];
                for plane in 0..6 {
                    n.b[plane][lane] = old.b[plane][from];
                }
                to[from] = lane as u8;
            }
            // The closest-hit order follows its lanes.
            for o in &mut n.order {
                *o = (0..LANES).fold(0, |acc, k| acc | to[(*o >> (2 * k) & 3) as usize] << (2 * k));
            }
            self.nodes[i] = n;
        }
    }

    /// Collapse the binary tree into 4-wide nodes, depth first, with an
    /// explicit work list (no recursion, so tree depth cannot overflow a stack).
    fn collapse(&mut self, bvh2: &Bvh2, tris: &[[glam::Vec3; 3]], ids: &[u32]) -> u32 {
        let n2 = &bvh2.nodes;
        // A binary node becomes a packet when it holds at most four references.
        let is_leaf = |i: usize| n2[i].is_leaf() || at_most_refs(n2, i, LANES as u32);
        if is_leaf(0) {
            return self.leaf(bvh2, 0, tris, ids);
        }
        // A binary tree of n nodes has (n − 1)/2 inner nodes and (n + 1)/2
        // leaves; each 4-wide node takes at least one inner node, each packet
        // at least one leaf. Reserve those bounds once (pages never touched cost
        // nothing) instead of growing by copies.
        self.nodes.reserve(n2.len() / 2);
        self.packets.reserve(n2.len().div_ceil(2));
        crate::mem::huge_pages(&self.nodes);
        crate::mem::huge_pages(&self.packets);
        // (binary node, slot in `nodes` to fill).
        self.nodes.push(Self::empty_node());
        let mut work = vec![(0usize, 0usize)];
        while let Some((b, slot)) = work.pop() {
            // Open the largest inner child until there are four.
            let c = n2[b].first_index as usize;
            let mut kids = [c, c + 1, 0, 0];
            let mut len = 2;
            while len < 4 {
                let best = kids[..len]
                    .iter()
                    .enumerate()
                    .filter(|&(_, &k)| !is_leaf(k))
                    .max_by(|a, b| n2[*a.1].aabb.half_area().total_cmp(&n2[*b.1].aabb.half_area()))
                    .map(|(i, _)| i);
                let Some(i) = best else { break };
                // `Vec::swap_remove`, then two pushes: the order the lanes had.
                let k = kids[i];
                kids[i] = kids[len - 1];
                let kc = n2[k].first_index as usize;
                kids[len - 1] = kc;
                kids[len] = kc + 1;
                len += 1;
            }
            self.nodes[slot].order = std::array::from_fn(|oct| octant_order(n2, b, &kids[..len], oct));
            for (lane, &k) in kids[..len].iter().enumerate() {
                let bb = n2[k].aabb;
                let node = &mut self.nodes[slot];
                for axis in 0..3 {
                    node.b[2 * axis][lane] = bb.min[axis];
                    node.b[2 * axis + 1][lane] = bb.max[axis];
                }
                let r = if is_leaf(k) {
                    self.leaf(bvh2, k, tris, ids)
                } else {
                    self.nodes.push(Self::empty_node());
                    let s = self.nodes.len() - 1;
                    work.push((k, s));
                    s as u32
                };
                self.nodes[slot].child[lane] = r;
            }
        }
        0
    }

    fn empty_node() -> Node {
        let (lo, hi) = (Vec4::INFINITY, Vec4::NEG_INFINITY);
        Node {
            b: [lo, hi, lo, hi, lo, hi],
            child: [u32::MAX; 4],
            // Lanes 0, 1, 2, 3.
            order: [0b11_10_01_00; 8],
        }
    }

    /// One packet of the (at most four, distinct) triangles under binary node `b`.
    fn leaf(&mut self, bvh2: &Bvh2, b: usize, tris: &[[glam::Vec3; 3]], ids: &[u32]) -> u32 {
        // At most four references under `b`, so at most seven binary nodes:
        // fixed arrays, no allocation per leaf.
        let (mut prims, mut np) = ([0u32; LANES], 0usize);
        let (mut todo, mut nt) = ([0usize; 2 * LANES], 1usize);
        todo[0] = b;
        while nt > 0 {
            nt -= 1;
            let n = &bvh2.nodes[todo[nt]];
            if n.is_leaf() {
                for k in 0..n.prim_count {
                    let p = bvh2.primitive_indices[(n.first_index + k) as usize];
                    if !prims[..np].contains(&p) && np < LANES {
                        prims[np] = p;
                        np += 1;
                    }
                }
            } else if nt + 2 <= todo.len() {
                todo[nt] = n.first_index as usize;
                todo[nt + 1] = n.first_index as usize + 1;
                nt += 2;
            }
        }
        debug_assert!(np > 0);
        let prims = &prims[..np];
        let mut pk = Packet {
            v: [[Vec4::ZERO; 3]; 3],
            id: [0; 4],
        };
        for lane in 0..LANES {
            let p = prims[lane.min(prims.len() - 1)] as usize;
            let t = tris[p];
            for (vi, v) in t.iter().enumerate() {
                for axis in 0..3 {
                    pk.v[vi][axis][lane] = v[axis];
                }
            }
            pk.id[lane] = ids[p];
        }
        self.packets.push(pk);
        LEAF | (self.packets.len() - 1) as u32
    }

    /// Whether closest-hit rays take the octant order (see `octant_ordered`).
    #[cfg(test)]
    pub fn octant_ordered(&self) -> bool {
        self.octant_ordered
    }

    /// Force either child order for closest-hit rays (tests of both on one tree).
    #[cfg(test)]
    pub fn set_octant_ordered(&mut self, on: bool) {
        self.octant_ordered = on;
    }

    /// Whether every node's order of every octant holds each lane once.
    #[cfg(test)]
    pub fn orders_are_permutations(&self) -> bool {
        self.nodes.iter().flat_map(|n| n.order).all(|o| {
            let seen = (0..LANES).fold(0u32, |m, k| m | 1 << (o >> (2 * k) & 3));
            seen == 0b1111
        })
    }

    /// Closest hit in (0, `tmax`) along a unit direction `dir` from `org`.
    #[inline]
    pub fn closest(&self, org: Vec3A, dir: Vec3A, tmax: f32) -> Option<WideHit> {
        self.closest_covered(org, dir, tmax, &Solid)
    }

    /// [`Self::closest`] among the hits `cover` accepts.
    #[inline]
    pub fn closest_covered<C: Cover>(&self, org: Vec3A, dir: Vec3A, tmax: f32, cover: &C) -> Option<WideHit> {
        if self.octant_ordered {
            self.closest_in::<true, C>(org, dir, tmax, cover)
        } else {
            self.closest_in::<false, C>(org, dir, tmax, cover)
        }
    }

    /// [`Self::closest`], visiting each node's hit children in their octant
    /// order ([`Node::order`]) where `ORDERED`, by entry distance otherwise.
    /// Either way the first hit children are visited first, no child is
    /// skipped unless it begins beyond the closest hit so far, and the answer
    /// is the least `t`; only which of two hits at one same `t` (a shared
    /// edge) is reported can differ, and for a given tree it is always the same.
    #[inline(always)]
    fn closest_in<const ORDERED: bool, C: Cover>(
        &self,
        org: Vec3A,
        dir: Vec3A,
        tmax: f32,
        cover: &C,
    ) -> Option<WideHit> {
        let rb = RayBox::new(org, dir);
        let rt = RayTri::new(RayPre::new(org, dir));
        let mut best: Option<WideHit> = None;
        let mut tmax = tmax;
        let mut stack = Stack::new();
        let mut cur = self.root;
        let mut sorted = [(0u32, 0.0f32); 4];
        loop {
            if cur & LEAF == 0 {
                let n = &self.nodes[cur as usize];
                let (t0, mask) = rb.hit(n, tmax);
                if ORDERED {
                    stack.push_ordered(&n.child, t0, mask, n.order[rb.octant]);
                } else {
                    let k = by_distance(t0, mask, &mut sorted);
                    if k > 0 {
                        for &(lane, t) in sorted[1..k].iter().rev() {
                            stack.push((n.child[lane as usize], t));
                        }
                        cur = n.child[sorted[0].0 as usize];
                        continue;
                    }
                }
            } else {
                let pi = (cur & !LEAF) as usize;
                let (t, b1, b2) = rt.hit(&self.packets[pi], tmax);
                if C::ALL {
                    let m = t.min_element();
                    if m < tmax {
                        let lane = t.cmpeq(Vec4::splat(m)).bitmask().trailing_zeros() as usize;
                        tmax = m;
                        best = Some(WideHit {
                            tri: self.packets[pi].id[lane],
                            t: m,
                            b1: b1[lane],
                            b2: b2[lane],
                        });
                    }
                } else {
                    // The lanes hit, nearest first, until one is covered.
                    let mut lanes = t.cmplt(Vec4::splat(tmax)).bitmask();
                    while lanes != 0 {
                        let mut lane = lanes.trailing_zeros() as usize;
                        let mut rest = lanes & (lanes - 1);
                        while rest != 0 {
                            let l = rest.trailing_zeros() as usize;
                            rest &= rest - 1;
                            if t[l] < t[lane] {
                                lane = l;
                            }
                        }
                        lanes &= !(1 << lane);
                        let tri = self.packets[pi].id[lane];
                        if cover.covers(tri, b1[lane], b2[lane]) {
                            tmax = t[lane];
                            best = Some(WideHit {
                                tri,
                                t: t[lane],
                                b1: b1[lane],
                                b2: b2[lane],
                            });
                            break;
                        }
                    }
                }
            }
            // Next: the nearest pending child still in front of the closest hit.
            loop {
                match stack.pop() {
                    None => return best,
                    Some((c, t)) if t <= tmax => {
                        cur = c;
                        break;
                    }
                    Some(_) => {}
                }
            }
        }
    }

    /// The hits nearest `org + pivot·dir` on either side (unit `dir`): the
    /// least `t` in (`pivot` − `overlap`, `pivot` + `reach`) and the greatest in
    /// (`pivot` − `reach`, `pivot` + `overlap`), one traversal for the two
    /// (`reach` < `pivot`). What two closest-hit rays from the pivot, one each
    /// way, would find, but the tree is walked once: children are visited in
    /// order of their distance from the pivot, and a subtree is left once its
    /// interval lies beyond both sides' nearest hits.
    #[inline]
    pub fn nearest_both_ways(
        &self,
        org: Vec3A,
        dir: Vec3A,
        pivot: f32,
        reach: f32,
        overlap: f32,
    ) -> [Option<WideHit>; 2] {
        self.nearest_both_ways_covered(org, dir, (pivot, reach, overlap), &Solid)
    }

    /// [`Self::nearest_both_ways`] among the hits `cover` accepts.
    #[inline]
    pub fn nearest_both_ways_covered<C: Cover>(
        &self,
        org: Vec3A,
        dir: Vec3A,
        (pivot, reach, overlap): (f32, f32, f32),
        cover: &C,
    ) -> [Option<WideHit>; 2] {
        let rb = RayBox::new(org, dir);
        let rt = RayTri::new(RayPre::new(org, dir));
        let mut best: [Option<WideHit>; 2] = [None, None];
        // Forward: least t above `pivot − overlap`, below `f`; backward:
        // greatest t below `pivot + overlap`, above `b`.
        let (mut f, mut b) = (pivot + reach, pivot - reach);
        let (f_lo, b_hi) = (pivot - overlap, pivot + overlap);
        let mut stack = Stack::new();
        let mut cur = self.root;
        let mut sorted = [(0u32, 0.0f32); 4];
        loop {
            // Anything nearer than either side's nearest hit lies in (lo, hi).
            let (lo, hi) = (b.min(f_lo), f.max(b_hi));
            if cur & LEAF == 0 {
                let n = &self.nodes[cur as usize];
                let (near, mask) = rb.nearest_to(n, pivot, lo, hi);
                let k = by_distance((near - Vec4::splat(pivot)).abs(), mask, &mut sorted);
                if k > 0 {
                    for &(lane, _) in sorted[1..k].iter().rev() {
                        stack.push((n.child[lane as usize], near[lane as usize]));
                    }
                    cur = n.child[sorted[0].0 as usize];
                    continue;
                }
            } else {
                let pi = (cur & !LEAF) as usize;
                let (t, b1, b2) = rt.hit(&self.packets[pi], hi);
                let mut lanes = t.cmplt(Vec4::splat(hi)).bitmask();
                while lanes != 0 {
                    let lane = lanes.trailing_zeros() as usize;
                    lanes &= lanes - 1;
                    let tl = t[lane];
                    let tri = self.packets[pi].id[lane];
                    let hit = || WideHit {
                        tri,
                        t: tl,
                        b1: b1[lane],
                        b2: b2[lane],
                    };
                    let nearer = (tl > f_lo && tl < f) || (tl < b_hi && tl > b);
                    if !C::ALL && nearer && !cover.covers(tri, b1[lane], b2[lane]) {
                        continue;
                    }
                    if tl > f_lo && tl < f {
                        f = tl;
                        best[0] = Some(hit());
                    }
                    if tl < b_hi && tl > b {
                        b = tl;
                        best[1] = Some(hit());
                    }
                }
            }
            // Next: the nearest pending child still inside the window.
            let (lo, hi) = (b.min(f_lo), f.max(b_hi));
            loop {
                match stack.pop() {
                    None => return best,
                    Some((c, near)) if near > lo && near < hi => {
                        cur = c;
                        break;
                    }
                    Some(_) => {}
                }
            }
        }
    }

    /// True when anything lies in (0, `tmax`) along a unit direction `dir`.
    #[inline]
    pub fn any(&self, org: Vec3A, dir: Vec3A, tmax: f32) -> bool {
        self.any_covered(org, dir, tmax, &Solid)
    }

    /// [`Self::any`] among the hits `cover` accepts.
    #[inline]
    pub fn any_covered<C: Cover>(&self, org: Vec3A, dir: Vec3A, tmax: f32, cover: &C) -> bool {
        let rb = RayBox::new(org, dir);
        let rt = RayTri::new(RayPre::new(org, dir));
        let mut stack = RefStack::new();
        let mut cur = self.root;
        loop {
            if cur & LEAF == 0 {
                let n = &self.nodes[cur as usize];
                let (_, mask) = rb.hit(n, tmax);
                // Any occluder will do: no sorting; the first child hit in
                // the node's occlusion order goes on at once.
                if mask != 0 {
                    stack.push_masked(&n.child, mask & (mask - 1));
                    cur = n.child[mask.trailing_zeros() as usize];
                    continue;
                }
            } else {
                let pi = (cur & !LEAF) as usize;
                if C::ALL {
                    if rt.any(&self.packets[pi], tmax) {
                        return true;
                    }
                } else {
                    let (t, b1, b2) = rt.hit(&self.packets[pi], tmax);
                    let mut lanes = t.cmplt(Vec4::splat(tmax)).bitmask();
                    while lanes != 0 {
                        let lane = lanes.trailing_zeros() as usize;
                        lanes &= lanes - 1;
                        if cover.covers(self.packets[pi].id[lane], b1[lane], b2[lane]) {
                            return true;
                        }
                    }
                }
            }
            match stack.pop() {
                None => return false,
                Some(c) => cur = c,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_occlusion_stack_pops_in_reverse_push_order_through_its_spill() {
        // 3·REFS pushes of hashed masks (so the inline buffer fills, spills,
        // drains and refills), pops mixed in: every pop must be what a plain
        // vector, pushed lane 3 down to lane 0, gives.
        let mut stack = RefStack::new();
        let mut model: Vec<u32> = Vec::new();
        let mut spilled = false;
        for i in 0..3 * REFS as u32 {
            let h = crate::trace::sample::mix64(i as u64);
            let mask = (h & 15) as u32;
            let child = [4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3];
            stack.push_masked(&child, mask);
            model.extend((0..LANES).rev().filter(|&l| mask >> l & 1 != 0).map(|l| child[l]));
            spilled |= !stack.spill.is_empty();
            // Pop now and then, more often in the last third, to drain the spill.
            let pops = if i >= 2 * REFS as u32 { 4 } else { (h >> 8 & 1) as usize };
            pops_match(&mut stack, RefStack::pop, &mut model, pops, i);
        }
        assert!(spilled, "the test never reached the spill");
        pops_match(&mut stack, RefStack::pop, &mut model, usize::MAX, u32::MAX);
    }

    /// `n` pops of `stack` give what `model`'s give, stopping after the first
    /// `None` (which both must answer at once).
    fn pops_match<S, T: PartialEq + std::fmt::Debug>(
        stack: &mut S,
        pop: fn(&mut S) -> Option<T>,
        model: &mut Vec<T>,
        n: usize,
        after: u32,
    ) {
        for _ in 0..n {
            let m = model.pop();
            let done = m.is_none();
            assert_eq!(pop(stack), m, "after push {after}");
            if done {
                break;
            }
        }
    }

    #[test]
    fn the_ordered_stack_pops_hit_children_in_their_order_through_its_spill() {
        // Hashed masks and orders (permutations of the four lanes), 3·STACK
        // pushes with pops mixed in, as above: every pop is what a plain vector
        // gives when the hit lanes are pushed in the reverse of their order.
        let mut stack = Stack::new();
        let mut model: Vec<(u32, f32)> = Vec::new();
        let mut spilled = false;
        for i in 0..3 * STACK as u32 {
            let h = crate::trace::sample::mix64(i as u64);
            let mask = (h & 15) as u32;
            // The permutation's rank in 0..24, as Lehmer code.
            let mut free = vec![0u8, 1, 2, 3];
            let (mut order, mut r) = (0u8, (h >> 4) as usize % 24);
            for k in 0..LANES {
                let f = (1..LANES - k).product::<usize>();
                order |= free.remove(r / f) << (2 * k);
                r %= f;
            }
            let child = [4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3];
            let t = Vec4::new(0.5, 1.5, 2.5, 3.5) + i as f32;
            stack.push_ordered(&child, t, mask, order);
            for k in (0..LANES).rev() {
                let lane = (order >> (2 * k) & 3) as usize;
                if mask >> lane & 1 != 0 {
                    model.push((child[lane], t[lane]));
                }
            }
            spilled |= !stack.spill.is_empty();
            let pops = if i >= 2 * STACK as u32 {
                4
            } else {
                (h >> 12 & 1) as usize
            };
            pops_match(&mut stack, Stack::pop, &mut model, pops, i);
        }
        assert!(spilled, "the test never reached the spill");
        pops_match(&mut stack, Stack::pop, &mut model, usize::MAX, u32::MAX);
    }

    #[test]
    fn trees_larger_than_the_limit_take_the_octant_order() {
        // A 100 × 100 height field (20,000 triangles, 5,000 packets of 144
        // bytes: over OCTANT_ORDER_BYTES) takes the octant order; its every
        // order is a permutation of the lanes.
        let h = |x: usize, z: usize| glam::Vec3::new(x as f32, ((x * 7 + z * 13) % 5) as f32 * 0.1, z as f32);
        let mut tris = Vec::new();
        for x in 0..100 {
            for z in 0..100 {
                tris.push([h(x, z), h(x + 1, z), h(x, z + 1)]);
                tris.push([h(x + 1, z), h(x + 1, z + 1), h(x, z + 1)]);
            }
        }
        let ids: Vec<u32> = (0..tris.len() as u32).collect();
        let bvh = Bvh4::build(&tris, &ids, Aabb::new);
        assert!(bvh.octant_ordered());
        assert!(bvh.orders_are_permutations());
        // A ray straight down onto cell (37, 52) hits one of its triangles.
        let hit = bvh
            .closest(Vec3A::new(37.3, 10.0, 52.4), Vec3A::NEG_Y, f32::INFINITY)
            .expect("a hit");
        assert!(hit.tri / 2 == 37 * 100 + 52, "triangle {}", hit.tri);
    }
}
