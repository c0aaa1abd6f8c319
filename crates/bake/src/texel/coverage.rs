//! Texel coverage of one triangle in UV space, shared by every texel stage
//! (rasterization, authored-layout placement, layout quality, `kiln check`).
//!
//! Texel (x, y) covers uv [x/W, (x+1)/W] × [y/H, (y+1)/H] with its centre at
//! ((x + 0.5)/W, (y + 0.5)/H), uv (0, 0) at the image's top-left
//! (docs/CONVENTIONS.md, "Texture coordinates"). Coverage is conservative: every
//! texel a triangle touches with positive area counts (a separating-axis test of
//! the texel square against the triangle).

use super::geometry::{Geometry, UvSet};
use glam::Vec2;

/// Call `f(x, y)` for every texel of a `w`×`h` grid the triangle (in texel
/// coordinates) overlaps with positive area.
pub fn for_each_covered_texel(t: [Vec2; 3], w: u32, h: u32, mut f: impl FnMut(u32, u32)) {
    let area2 = (t[1] - t[0]).perp_dot(t[2] - t[0]);
    if area2 == 0.0 || !area2.is_finite() {
        return;
    }
    let lo = t[0].min(t[1]).min(t[2]);
    let hi = t[0].max(t[1]).max(t[2]);
    let x0 = lo.x.floor().max(0.0) as i64;
    let y0 = lo.y.floor().max(0.0) as i64;
    let x1 = (hi.x.ceil() as i64).min(w as i64);
    let y1 = (hi.y.ceil() as i64).min(h as i64);
    // Inward edge normals (sign fixed by orientation) and their offsets.
    let s = area2.signum();
    let edges: [(Vec2, f32); 3] = std::array::from_fn(|i| {
        let a = t[i];
        let b = t[(i + 1) % 3];
        let n = Vec2::new(-(b.y - a.y), b.x - a.x) * s;
        (n, n.dot(a))
    });
    for y in y0..y1 {
        for x in x0..x1 {
            // Separating axis: the texel corner furthest along each inward normal must
            // be strictly inside that edge's half-plane.
            let overlaps = edges.iter().all(|(n, d)| {
                let cx = if n.x > 0.0 { x + 1 } else { x } as f32;
                let cy = if n.y > 0.0 { y + 1 } else { y } as f32;
                n.x * cx + n.y * cy > *d
            });
            if overlaps {
                f(x as u32, y as u32);
            }
        }
    }
}

/// Barycentrics (b1, b2) of the point of triangle `t` closest to `p`, and the squared
/// distance to it (Ericson, Real-Time Collision Detection §5.1.5, in 2D).
pub fn closest_point_barycentric(t: [Vec2; 3], p: Vec2) -> (f32, f32, f32) {
    let (a, b, c) = (t[0], t[1], t[2]);
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    let out = |b1: f32, b2: f32| {
        let q = a + ab * b1 + ac * b2;
        (b1, b2, (q - p).length_squared())
    };
    if d1 <= 0.0 && d2 <= 0.0 {
        return out(0.0, 0.0);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return out(1.0, 0.0);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return out(v, 0.0);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return out(0.0, 1.0);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return out(0.0, w);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return out(1.0 - w, w);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    out(v, w)
}

/// Triangle `tri`'s `set` UVs in texel coordinates of a `w`×`h` atlas under `so`.
pub fn texel_coords(geom: &Geometry, set: UvSet, tri: usize, so: [f32; 4], w: u32, h: u32) -> Option<[Vec2; 3]> {
    let uv = geom.uv(set, tri)?;
    Some(uv.map(|u| Vec2::new((u.x * so[0] + so[2]) * w as f32, (u.y * so[1] + so[3]) * h as f32)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn covered(t: [Vec2; 3], w: u32, h: u32) -> Vec<(u32, u32)> {
        let mut v = Vec::new();
        for_each_covered_texel(t, w, h, |x, y| v.push((x, y)));
        v
    }

    #[test]
    fn conservative_coverage_includes_partly_covered_texels() {
        // A thin triangle inside texel (1, 1) that holds no texel centre.
        let t = [Vec2::new(1.1, 1.1), Vec2::new(1.3, 1.1), Vec2::new(1.1, 1.2)];
        assert_eq!(covered(t, 4, 4), vec![(1, 1)]);
        // The half-square lower-left triangle of a 2×2 block: the diagonal texels and
        // the one below the diagonal; the upper-right texel only touches at a corner.
        let t = [Vec2::new(0.0, 0.0), Vec2::new(0.0, 2.0), Vec2::new(2.0, 2.0)];
        let mut c = covered(t, 4, 4);
        c.sort();
        assert_eq!(c, vec![(0, 0), (0, 1), (1, 1)]);
        // Winding does not matter.
        let t = [Vec2::new(0.0, 0.0), Vec2::new(2.0, 2.0), Vec2::new(0.0, 2.0)];
        assert_eq!(covered(t, 4, 4).len(), 3);
    }

    #[test]
    fn closest_point_is_inside_the_triangle() {
        let t = [Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0), Vec2::new(0.0, 2.0)];
        let (b1, b2, d2) = closest_point_barycentric(t, Vec2::new(0.5, 0.5));
        assert_eq!(d2, 0.0);
        assert!((b1 - 0.25).abs() < 1e-6 && (b2 - 0.25).abs() < 1e-6);
        // Beyond the hypotenuse: projects onto it.
        let (b1, b2, d2) = closest_point_barycentric(t, Vec2::new(2.0, 2.0));
        assert!((b1 - 0.5).abs() < 1e-6 && (b2 - 0.5).abs() < 1e-6 && (d2 - 2.0).abs() < 1e-5);
        // Beyond a vertex.
        assert_eq!(closest_point_barycentric(t, Vec2::new(-1.0, -1.0)), (0.0, 0.0, 2.0));
    }
}
