//! Stage 7b (`--seams on`, the default): light-map seams stitched by least
//! squares (Iwanicki, "Lighting Technology of The Last of Us", SIGGRAPH 2013
//! course "Advances in Real-Time Rendering"; as in ands' `seamoptimizer`).
//!
//! Where a smooth surface is cut into two charts, the edge between them is
//! drawn twice, once from each chart's texels, and bilinear filtering reads
//! different texels on the two sides: their noise, the dilated gutters and
//! the texel grids' different offsets show as a line along the cut. Here each
//! such edge is sampled along its length ([`SAMPLES_PER_TEXEL`] points per
//! texel it crosses); at each point the bilinear lookups of the two sides
//! should agree:
//!
//! Σᵢ wᵢᴬ xᵢ − Σⱼ wⱼᴮ xⱼ = 0,
//!
//! over the texels x of the two 2×2 footprints (the runtime's lookup: texel
//! centres at half-integers, clamped to the atlas). The texels in any footprint
//! move to the least-squares solution of those equations plus λᵢ(xᵢ − x₀ᵢ) = 0
//! for each (x₀ as traced, dilated): [`LAMBDA`] = 0.1 (seamoptimizer's) for a
//! valid texel, [`LAMBDA_FREE`] = 0.01 for one no surface point owns (a
//! gutter's, or one inside geometry), which so takes most of the correction.
//! (RᵀR + Λ) x = Λx₀ is solved by conjugate gradients from x₀, each colour
//! channel (and each directional layer's) on its own. No other texel changes.
//!
//! An edge is a seam when two triangles of one instance share it (the same
//! two corner positions, bit for bit, and no third triangle does), their
//! light-map coordinates differ there, their shading normals agree at both
//! ends (cosine over [`SMOOTH_COS`]), their faces meet at under 41° (the
//! geometric normals' cosine over [`FACE_COS`]), and its two sides read at
//! most [`MAX_STEP`] apart. The last two keep the edges where the light itself
//! steps: a box's corner even where its vertex normals were averaged across
//! it (the PICA PICA diorama's pallets: stitched to their dark bottom faces,
//! on the floor, side faces a texel or two tall went dark), and a shadow or a
//! contact along a cut.
//!
//! Light maps are E/π, so stitched RGB is held at 0 or above. The valid
//! texels' change is a bias of its own, added to the error estimate in
//! quadrature ([`stitch`]). Every atlas is solved in texel order on one
//! thread: deterministic on any thread count. The shadow mask (8-bit
//! visibility) is not stitched.

use super::Atlas;
use crate::texel::coverage::texel_coords;
use crate::texel::geometry::{Geometry, UvSet};
use crate::texel::placement::Placement;
use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;
use std::collections::HashMap;

/// Weight of a valid texel's own value against the seam equations
/// (seamoptimizer's, for every texel).
pub const LAMBDA: f32 = 0.1;
/// The same for a texel no surface point owns (a gutter's, or one inside
/// geometry, A = 0): nearly free, so the seam's correction goes there first
/// and the traced texels move less.
pub const LAMBDA_FREE: f32 = 0.01;
/// Points per texel of an edge's length (the longer of its two sides').
pub const SAMPLES_PER_TEXEL: f32 = 3.0;
/// Shading normals of the two sides agree at an end: cos 8.1°.
pub const SMOOTH_COS: f32 = 0.99;
/// The two faces meet at under 41.4°: a 12-sided cylinder's (30°) seams are
/// stitched, a box's (90°) and a 45° chamfer's are not.
pub const FACE_COS: f32 = 0.75;
/// Sides further apart than this (relative RMS over an edge's points) show a
/// step in the light itself, not a seam, and are left as they are. Without
/// it, on the PICA PICA diorama (512², 2.4 texels per unit, where a console's
/// screen recess is a texel or two deep) the recesses' dark inner walls were
/// stitched onto the white panels around them as grey smudges: there, half
/// of the candidate edges' sides were over 33 % apart and a third over 50 %
/// (on the DamagedHelmet 4 % over 50 %, its median 6 %; the sphere of
/// tests/seams.rs 1.3 % overall).
pub const MAX_STEP: f32 = 0.5;
/// The darkest mean a step is measured against, as a fraction of the
/// atlas's mean |RGB|: without it, 18 of the 164 seams of tests/seams.rs's
/// sphere, along its terminator, read as steps.
pub const STEP_FLOOR: f32 = 0.1;
/// Light-map coordinates closer than this (texels) at both ends are one edge,
/// not a seam.
const SAME_UV: f32 = 1e-3;
/// Conjugate-gradient iterations at most, and the residual (relative to λx₀)
/// at which they stop.
const MAX_ITERATIONS: usize = 1000;
const TOLERANCE: f32 = 1e-5;

/// What stitching did, over all atlases (bake.json `stats.seams`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeamStats {
    /// Edges stitched, and the points sampled along them.
    pub edges: u64,
    pub points: u64,
    /// Texels in any point's footprint: the ones that may change.
    pub texels: u64,
    /// Relative RMS mismatch over the points, before and after: √(Σ|A − B|²)
    /// / √(Σ|(A + B)/2|²) of the two sides' bilinear RGB.
    pub mismatch_before: f64,
    pub mismatch_after: f64,
    /// How far the valid texels moved, relative RMS over every valid texel
    /// (√(Σ|x − x₀|²) / √(Σ|x₀|²), RGB): added in quadrature to the bake's
    /// estimated error, as a bias of its own.
    pub change: f64,
}

/// One edge of a light-mapped triangle, keyed by its two corner positions.
struct EdgeEnd {
    key: ([u32; 3], [u32; 3]),
    tri: u32,
    /// Atlas texel coordinates and shading normals at the key's two ends.
    uv: [Vec2; 2],
    n: [Vec3; 2],
    /// The triangle's geometric normal.
    ng: Vec3,
}

/// A bilinear footprint: four (texel, weight).
type Footprint = [(u32, f32); 4];

/// A seam equation: the 8 texels of the two footprints, with weights +wᴬ
/// and −wᴮ (unknown indices).
type Row = [(u32, f32); 8];

/// The seam equations of one atlas over its unknown texels.
struct System {
    rows: Vec<Row>,
    /// Atlas texel index of each unknown.
    texels: Vec<u32>,
}

/// Stitch every atlas's seams (see the module docs), in place. Each atlas's
/// estimated error, and the bake's (`estimate`), take the valid texels'
/// change in quadrature: √(e² + Σ|x − x₀|² / Σ|x₀|²).
pub fn stitch(
    geom: &Geometry,
    by_instance: &[Vec<u32>],
    placements: &[Placement],
    atlases: &mut [Atlas],
    estimate: &mut f64,
) -> SeamStats {
    let per_atlas: Vec<(SeamStats, [f64; 6])> = atlases
        .par_iter_mut()
        .enumerate()
        .map(|(a, atlas)| {
            let mut edges = 0u64;
            let system = system(geom, by_instance, placements, a as u32, atlas, &mut edges);
            stitch_atlas(&system, atlas, edges)
        })
        .collect();
    let mut out = SeamStats::default();
    let mut sums = [0.0f64; 6];
    for (s, m) in per_atlas {
        out.edges += s.edges;
        out.points += s.points;
        out.texels += s.texels;
        for k in 0..6 {
            sums[k] += m[k];
        }
    }
    let rel = |d: f64, m: f64| if m > 0.0 { (d / m).sqrt() } else { 0.0 };
    out.mismatch_before = rel(sums[0], sums[1]);
    out.mismatch_after = rel(sums[2], sums[3]);
    out.change = rel(sums[4], sums[5]);
    if sums[4] > 0.0 {
        *estimate = (*estimate * *estimate + out.change * out.change).sqrt();
    }
    out
}

/// The seam equations of atlas `a`; `edges` counts its seams.
fn system(
    geom: &Geometry,
    by_instance: &[Vec<u32>],
    placements: &[Placement],
    a: u32,
    atlas: &Atlas,
    edges: &mut u64,
) -> System {
    let (w, h) = (atlas.width, atlas.height);
    let mut unknown = HashMap::new();
    let mut sys = System {
        rows: Vec::new(),
        texels: Vec::new(),
    };
    // Differences are judged against a tenth of the atlas's mean |RGB| at
    // least (see [`step`]).
    let (sum, n) = atlas
        .rgba
        .iter()
        .filter(|t| t[3] == 1.0)
        .fold((0.0f64, 0u64), |(s, n), t| {
            (s + Vec3::from_slice(&t[..3]).length() as f64, n + 1)
        });
    let floor = STEP_FLOOR * (sum / n.max(1) as f64) as f32;
    for pl in placements.iter().filter(|p| p.atlas == a) {
        let mut ends = edge_ends(geom, &by_instance[pl.instance as usize], pl.scale_offset, w, h);
        ends.sort_unstable_by(|x, y| x.key.cmp(&y.key).then(x.tri.cmp(&y.tri)));
        let mut i = 0;
        while i < ends.len() {
            let j = i + ends[i..].iter().take_while(|e| e.key == ends[i].key).count();
            // Only a manifold edge: two triangles, no third.
            if j - i == 2 && ends[i].tri != ends[i + 1].tri {
                let (p, q) = (&ends[i], &ends[i + 1]);
                let moved = (0..2).any(|k| p.uv[k].distance(q.uv[k]) > SAME_UV);
                let smooth = (0..2).all(|k| p.n[k].dot(q.n[k]) > SMOOTH_COS) && p.ng.dot(q.ng) > FACE_COS;
                if moved && smooth && step(atlas, p.uv, q.uv, floor) <= MAX_STEP {
                    *edges += 1;
                    add_rows(&mut sys, &mut unknown, (w, h), p.uv, q.uv);
                }
            }
            i = j;
        }
    }
    sys
}

/// The three edges of each light-mapped triangle of `tris` in atlas texel
/// coordinates (`so`: the instance's scale_offset; `w` × `h`: the atlas).
fn edge_ends(geom: &Geometry, tris: &[u32], so: [f32; 4], w: u32, h: u32) -> Vec<EdgeEnd> {
    // Bits of a position, −0 as +0, so that equal points have equal keys.
    let bits = |p: Vec3| (p + Vec3::ZERO).to_array().map(f32::to_bits);
    let mut out = Vec::with_capacity(tris.len() * 3);
    for &t in tris {
        let Some(st) =
            texel_coords(geom, UvSet::Lightmap, t as usize, so, w, h).filter(|st| st.iter().all(|v| v.is_finite()))
        else {
            continue;
        };
        let (p, sh) = (&geom.positions[t as usize], &geom.shading[t as usize]);
        for k in 0..3 {
            let (a, b) = (k, (k + 1) % 3);
            let (ka, kb) = (bits(p[a]), bits(p[b]));
            if ka == kb {
                continue;
            }
            let (lo, hi) = if ka < kb { (a, b) } else { (b, a) };
            out.push(EdgeEnd {
                key: (bits(p[lo]), bits(p[hi])),
                tri: t,
                uv: [st[lo], st[hi]],
                n: [sh.n[lo], sh.n[hi]],
                ng: sh.ng,
            });
        }
    }
    out
}

/// The points along an edge of sides `a` and `b` ([`SAMPLES_PER_TEXEL`] per
/// texel of its longer side): each point's t and its footprints on both sides.
fn points(a: [Vec2; 2], b: [Vec2; 2], size: (u32, u32)) -> impl Iterator<Item = (Footprint, Footprint)> {
    let len = a[0].distance(a[1]).max(b[0].distance(b[1]));
    let n = ((len * SAMPLES_PER_TEXEL).ceil() as usize).clamp(2, 1 << 16);
    (0..n).map(move |k| {
        let t = (k as f32 + 0.5) / n as f32;
        (footprint(a[0].lerp(a[1], t), size), footprint(b[0].lerp(b[1], t), size))
    })
}

/// How far apart the two sides of an edge read, before stitching: the
/// relative RMS of their bilinear RGB's difference over its points, against
/// their mean, or against `floor` where that is darker (near a terminator or
/// in a shadow, where a small difference is a large fraction of nothing).
fn step(atlas: &Atlas, a: [Vec2; 2], b: [Vec2; 2], floor: f32) -> f32 {
    let read = |f: Footprint| -> Vec3 {
        f.iter()
            .map(|&(i, w)| w * Vec3::from_slice(&atlas.rgba[i as usize][..3]))
            .sum()
    };
    let (mut d2, mut m2) = (0.0f32, 0.0f32);
    for (fa, fb) in points(a, b, (atlas.width, atlas.height)) {
        let (x, y) = (read(fa), read(fb));
        d2 += (x - y).length_squared();
        m2 += ((x + y) * 0.5).length_squared().max(floor * floor);
    }
    if d2 == 0.0 {
        0.0
    } else {
        (d2 / m2.max(f32::MIN_POSITIVE)).sqrt()
    }
}

/// The bilinear footprint at atlas texel coordinates `q` (texel centres at
/// half-integers, clamped to the `w` × `h` atlas): four (texel, weight).
fn footprint(q: Vec2, (w, h): (u32, u32)) -> Footprint {
    let (x, y) = (q.x - 0.5, q.y - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let at = |i: f32, j: f32| {
        let i = (i as i64).clamp(0, w as i64 - 1) as u32;
        let j = (j as i64).clamp(0, h as i64 - 1) as u32;
        j * w + i
    };
    [
        (at(x0, y0), (1.0 - fx) * (1.0 - fy)),
        (at(x0 + 1.0, y0), fx * (1.0 - fy)),
        (at(x0, y0 + 1.0), (1.0 - fx) * fy),
        (at(x0 + 1.0, y0 + 1.0), fx * fy),
    ]
}

/// The equations of one seam, sides `a` and `b` (each edge's two ends in
/// atlas texel coordinates, in the same order along the edge).
fn add_rows(sys: &mut System, unknown: &mut HashMap<u32, u32>, size: (u32, u32), a: [Vec2; 2], b: [Vec2; 2]) {
    for (fa, fb) in points(a, b, size) {
        let mut row = [(0u32, 0.0f32); 8];
        for (slot, (texel, weight)) in fa
            .iter()
            .map(|&(i, w)| (i, w))
            .chain(fb.iter().map(|&(i, w)| (i, -w)))
            .enumerate()
        {
            // Unknowns are numbered in the order the rows first meet them.
            let u = *unknown.entry(texel).or_insert_with(|| {
                sys.texels.push(texel);
                sys.texels.len() as u32 - 1
            });
            row[slot] = (u, weight);
        }
        sys.rows.push(row);
    }
}

/// y = Rᵀ(R x) + λx.
fn apply(rows: &[Row], lambda: &[f32], x: &[Vec4], y: &mut [Vec4]) {
    for ((y, x), l) in y.iter_mut().zip(x).zip(lambda) {
        *y = *l * *x;
    }
    for row in rows {
        let d: Vec4 = row.iter().map(|&(i, w)| w * x[i as usize]).sum();
        for &(i, w) in row {
            y[i as usize] += w * d;
        }
    }
}

/// Σ |R x|² per lane: the squared mismatch summed over the points.
fn mismatch2(rows: &[Row], x: &[Vec4]) -> Vec4 {
    rows.iter()
        .map(|row| {
            let d: Vec4 = row.iter().map(|&(i, w)| w * x[i as usize]).sum();
            d * d
        })
        .sum()
}

/// Σ |(A + B)/2|² per lane: the squared mean of the two sides over the points.
fn level2(rows: &[Row], x: &[Vec4]) -> Vec4 {
    rows.iter()
        .map(|row| {
            let m: Vec4 = row.iter().map(|&(i, w)| 0.5 * w.abs() * x[i as usize]).sum();
            m * m
        })
        .sum()
}

/// (RᵀR + λI) x = λx₀ by conjugate gradients from x₀, each of the four lanes
/// on its own (Shewchuk, "An Introduction to the Conjugate Gradient Method
/// Without the Agonizing Pain", 1994, B2).
fn solve(rows: &[Row], lambda: &[f32], x0: &[Vec4]) -> Vec<Vec4> {
    let n = x0.len();
    let mut x = x0.to_vec();
    let mut ap = vec![Vec4::ZERO; n];
    apply(rows, lambda, &x, &mut ap);
    // r = λx₀ − A x₀ = −RᵀR x₀.
    let mut r: Vec<Vec4> = x0.iter().zip(&ap).zip(lambda).map(|((x, a), l)| *l * *x - *a).collect();
    let dot = |a: &[Vec4], b: &[Vec4]| -> Vec4 { a.iter().zip(b).map(|(a, b)| *a * *b).sum() };
    let b2: Vec4 = x0.iter().zip(lambda).map(|(x, l)| *l * *l * *x * *x).sum();
    let tol2 = b2 * (TOLERANCE * TOLERANCE);
    let mut p = r.clone();
    let mut rr = dot(&r, &r);
    for _ in 0..MAX_ITERATIONS {
        if rr.cmple(tol2).all() {
            break;
        }
        apply(rows, lambda, &p, &mut ap);
        let pap = dot(&p, &ap);
        // Lanes already converged (or with nothing to solve) stand still.
        let alpha = Vec4::select(pap.cmpgt(Vec4::ZERO) & rr.cmpgt(tol2), rr / pap, Vec4::ZERO);
        for ((x, r), (p, ap)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&ap)) {
            *x += alpha * *p;
            *r -= alpha * *ap;
        }
        let next = dot(&r, &r);
        let beta = Vec4::select(rr.cmpgt(Vec4::ZERO), next / rr, Vec4::ZERO);
        for (p, r) in p.iter_mut().zip(&r) {
            *p = *r + beta * *p;
        }
        rr = next;
    }
    if x.iter().all(|v| v.is_finite()) {
        x
    } else {
        x0.to_vec()
    }
}

/// Solve one atlas's system for its RGB and each directional layer, and
/// write the unknowns back (its estimated error taking the change, as in
/// [`stitch`]). Returns its stats and the sums of the RGB mismatch² and
/// level² before and after, and of the valid texels' change² and value².
fn stitch_atlas(sys: &System, atlas: &mut Atlas, edges: u64) -> (SeamStats, [f64; 6]) {
    let stats = SeamStats {
        edges,
        points: sys.rows.len() as u64,
        texels: sys.texels.len() as u64,
        ..Default::default()
    };
    if sys.rows.is_empty() {
        return (stats, [0.0; 6]);
    }
    let rgb = |t: [f32; 4]| Vec4::new(t[0], t[1], t[2], 0.0);
    let x0: Vec<Vec4> = sys.texels.iter().map(|&i| rgb(atlas.rgba[i as usize])).collect();
    // Valid texels are held to their values; texels no surface point owns
    // (gutters, texels inside geometry) are nearly free.
    let lambda: Vec<f32> = sys
        .texels
        .iter()
        .map(|&i| {
            if atlas.rgba[i as usize][3] == 1.0 {
                LAMBDA
            } else {
                LAMBDA_FREE
            }
        })
        .collect();
    let x = solve(&sys.rows, &lambda, &x0)
        .into_iter()
        .map(|v| v.max(Vec4::ZERO))
        .collect::<Vec<_>>();
    let lanes = |v: Vec4| (v.x + v.y + v.z) as f64;
    let change2: f64 = x
        .iter()
        .zip(&x0)
        .zip(&lambda)
        .filter(|(_, l)| **l == LAMBDA)
        .map(|((x, x0), _)| (*x - *x0).length_squared() as f64)
        .sum();
    let value2: f64 = atlas
        .rgba
        .iter()
        .filter(|t| t[3] == 1.0)
        .map(|t| Vec3::from_slice(&t[..3]).length_squared() as f64)
        .sum();
    let sums = [
        lanes(mismatch2(&sys.rows, &x0)),
        lanes(level2(&sys.rows, &x0)),
        lanes(mismatch2(&sys.rows, &x)),
        lanes(level2(&sys.rows, &x)),
        change2,
        value2,
    ];
    if change2 > 0.0 && value2 > 0.0 {
        let e = atlas.stats.estimated_rel_rmse;
        atlas.stats.estimated_rel_rmse = (e * e + change2 / value2).sqrt();
    }
    for (&i, v) in sys.texels.iter().zip(&x) {
        let t = &mut atlas.rgba[i as usize];
        (t[0], t[1], t[2]) = (v.x, v.y, v.z);
    }
    // Each directional layer is an image of the atlas's size, stacked.
    let texels = (atlas.width * atlas.height) as usize;
    if let Some(dir) = &mut atlas.dir {
        for layer in dir.chunks_exact_mut(texels) {
            let x0: Vec<Vec4> = sys.texels.iter().map(|&i| Vec4::from(layer[i as usize])).collect();
            for (&i, v) in sys.texels.iter().zip(solve(&sys.rows, &lambda, &x0)) {
                layer[i as usize] = v.to_array();
            }
        }
    }
    (stats, sums)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 16×8 atlas of one value, `left` in x < 8 and `right` beyond.
    fn halves(left: f32, right: f32) -> Atlas {
        Atlas {
            width: 16,
            height: 8,
            charts: vec![0; 128],
            rgba: (0..128)
                .map(|i| {
                    if i % 16 < 8 {
                        [left, left, left, 1.0]
                    } else {
                        [right, right, right, 1.0]
                    }
                })
                .collect(),
            dir: None,
            shadowmask: None,
            stats: Default::default(),
        }
    }

    /// The two sides of one seam in [`halves`]: a vertical edge at x = 4 and
    /// at x = 12, 6 texels long.
    const SIDES: ([Vec2; 2], [Vec2; 2]) = (
        [Vec2::new(4.0, 1.0), Vec2::new(4.0, 7.0)],
        [Vec2::new(12.0, 1.0), Vec2::new(12.0, 7.0)],
    );

    #[test]
    fn sides_further_apart_than_the_bound_are_a_step_not_a_seam() {
        let (a, b) = SIDES;
        // |1 − 1.4| over their mean 1.2: a third. |1 − 3| over 2: one.
        assert!((step(&halves(1.0, 1.4), a, b, 0.0) - 1.0 / 3.0).abs() < 1e-5);
        assert!((step(&halves(1.0, 3.0), a, b, 0.0) - 1.0).abs() < 1e-5);
        assert_eq!(step(&halves(0.0, 0.0), a, b, 0.0), 0.0);
        // Against a floor of |(4, 4, 4)|, over the mean |(2, 2, 2)|: half.
        assert!((step(&halves(1.0, 3.0), a, b, 4.0 * 3f32.sqrt()) - 0.5).abs() < 1e-5);
        assert!(step(&halves(1.0, 1.4), a, b, 0.0) <= MAX_STEP && step(&halves(1.0, 3.0), a, b, 0.0) > MAX_STEP);
    }

    /// The seam of [`SIDES`] between a chart holding 1 and one holding 1.4
    /// (a difference along the whole edge, each chart's gutter dilated from
    /// it), as equations and the values as traced.
    fn two_charts() -> (System, Vec<Vec4>) {
        let (w, h) = (16u32, 8u32);
        let mut unknown = HashMap::new();
        let mut sys = System {
            rows: Vec::new(),
            texels: Vec::new(),
        };
        add_rows(&mut sys, &mut unknown, (w, h), SIDES.0, SIDES.1);
        let x0 = sys
            .texels
            .iter()
            .map(|&i| Vec4::splat(if i % w < 8 { 1.0 } else { 1.4 }))
            .collect();
        (sys, x0)
    }

    /// The least-squares solution by Gaussian elimination on the dense normal
    /// equations, in f64: (RᵀR + λI) x = λx₀, one lane.
    fn dense(sys: &System, x0: &[f64]) -> Vec<f64> {
        let n = x0.len();
        let mut m = vec![vec![0.0f64; n + 1]; n];
        for (i, row) in m.iter_mut().enumerate() {
            row[i] = LAMBDA as f64;
            row[n] = LAMBDA as f64 * x0[i];
        }
        for r in &sys.rows {
            for &(i, wi) in r {
                for &(j, wj) in r {
                    m[i as usize][j as usize] += wi as f64 * wj as f64;
                }
            }
        }
        for c in 0..n {
            let p = (c..n).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs())).unwrap();
            m.swap(c, p);
            let pivot = m[c].clone();
            for (r, row) in m.iter_mut().enumerate() {
                if r != c {
                    let f = row[c] / pivot[c];
                    for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                        *x -= f * p;
                    }
                }
            }
        }
        (0..n).map(|i| m[i][n] / m[i][i]).collect()
    }

    #[test]
    fn a_seam_between_two_values_takes_the_least_squares_solution_and_a_constant_stays_put() {
        let (sys, x0) = two_charts();
        // 6 texels long: 18 points, each reading 2×2 texels a side (x 3..=4 and
        // 11..=12, rows 0..=7).
        assert_eq!(sys.rows.len(), 18);
        assert_eq!(sys.texels.len(), 32);
        let before = mismatch2(&sys.rows, &x0).x / sys.rows.len() as f32;
        assert!((before - 0.16).abs() < 1e-5, "{before}");
        let lambda = vec![LAMBDA; x0.len()];
        let x = solve(&sys.rows, &lambda, &x0);
        // The exact solution, to f32 round-off over the iterations.
        let exact = dense(&sys, &x0.iter().map(|v| v.x as f64).collect::<Vec<_>>());
        for (v, e) in x.iter().zip(&exact) {
            assert!((v.x as f64 - e).abs() < 1e-4, "{} against {e}", v.x);
        }
        // Each equation's weights sum to 0, so the total is kept exactly: what
        // one side gains the other loses.
        let total: f64 = exact.iter().sum();
        assert!((total - (16.0 + 16.0 * 1.4)).abs() < 1e-5, "{total}");
        // The difference of 0.4 closes to 6 % of it (RMS 0.0233 over the
        // points): what λ = 0.1 leaves against the ~4.5 equations each texel
        // is in.
        let left = (mismatch2(&sys.rows, &x).x / sys.rows.len() as f32).sqrt();
        assert!((left - 0.0233).abs() < 2e-4, "mismatch left {left}");
        // A constant field has no mismatch: every texel keeps its value.
        let flat = vec![Vec4::splat(0.7); x0.len()];
        let x = solve(&sys.rows, &lambda, &flat);
        assert!(x.iter().all(|v| (*v - Vec4::splat(0.7)).abs().max_element() < 1e-6));
    }

    #[test]
    fn footprints_clamp_to_the_atlas_and_their_weights_sum_to_one() {
        for q in [Vec2::new(0.2, 0.1), Vec2::new(15.9, 7.9), Vec2::new(3.7, 2.25)] {
            let f = footprint(q, (16, 8));
            assert!((f.iter().map(|t| t.1).sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(f.iter().all(|t| t.0 < 128));
        }
        // At a texel centre all the weight is that texel's.
        let f = footprint(Vec2::new(3.5, 2.5), (16, 8));
        assert_eq!((f[0].0, f[0].1), (2 * 16 + 3, 1.0));
    }
}
