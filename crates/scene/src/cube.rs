//! Cube maps (docs/CONVENTIONS.md, "Reflection probes"): the one definition of
//! how a direction picks a face and a texel, shared by the baker, the runtime's
//! CPU reference and the tests.
//!
//! The lecture's rule: a direction (x, y, z) lands on the face of the axis of
//! max(|x|, |y|, |z|) =: m, at (u, v, w)/m on it. Faces in the KTX2, Vulkan and
//! wgpu order +X, −X, +Y, −Y, +Z, −Z, and on each face (s, t) ∈ [0, 1]² with t
//! down the image (row 0 first), as the Vulkan specification's table "Cube map
//! face selection" defines them (§16.5.4), so a cube texture a GPU samples along
//! a direction returns the texel this module names:
//!
//! | face | major axis | s_c | t_c |
//! |---|---|---|---|
//! | 0 +X | x > 0 | −z | −y |
//! | 1 −X | x < 0 | +z | −y |
//! | 2 +Y | y > 0 | +x | +z |
//! | 3 −Y | y < 0 | +x | −z |
//! | 4 +Z | z > 0 | +x | −y |
//! | 5 −Z | z < 0 | −x | −y |
//!
//! s = (s_c/m + 1)/2, t = (t_c/m + 1)/2. Ties (edges and corners) go to the
//! first axis of x, y, z among the largest; either face's (s, t) lies on its
//! border and names the same direction.
//!
//! These are directions in the cube map's own space, which is left-handed as
//! KTX2's and OpenGL's cube maps are: a direction (x, y, z) of the right-handed
//! glTF world (Y up) is stored at the cube direction (x, y, −z)
//! ([`world_to_cube`]), the lookup Bevy's environment maps and light probes make
//! (`vec3(R.xy, -R.z)`), so Kiln's cube maps load into Bevy as they are.

use glam::{Vec2, Vec3};

/// Faces of a cube map.
pub const FACES: usize = 6;

/// The cube-map direction a world direction is stored at: (x, y, −z) (see
/// the module docs). Its own inverse.
pub fn world_to_cube(d: Vec3) -> Vec3 {
    Vec3::new(d.x, d.y, -d.z)
}

/// The world direction of a cube-map direction: (x, y, −z).
pub fn cube_to_world(c: Vec3) -> Vec3 {
    world_to_cube(c)
}

/// The face and (s, t) ∈ [0, 1]² of a non-zero direction `d`.
pub fn face_st(d: Vec3) -> (usize, Vec2) {
    let a = d.abs();
    let (face, m, sc, tc) = if a.x >= a.y && a.x >= a.z {
        if d.x > 0.0 {
            (0, a.x, -d.z, -d.y)
        } else {
            (1, a.x, d.z, -d.y)
        }
    } else if a.y >= a.z {
        if d.y > 0.0 {
            (2, a.y, d.x, d.z)
        } else {
            (3, a.y, d.x, -d.z)
        }
    } else if d.z > 0.0 {
        (4, a.z, d.x, -d.y)
    } else {
        (5, a.z, -d.x, -d.y)
    };
    let m = m.max(f32::MIN_POSITIVE);
    (face, Vec2::new(sc / m + 1.0, tc / m + 1.0) * 0.5)
}

/// The unit direction of (s, t) ∈ [0, 1]² on `face` (the inverse of [`face_st`]).
pub fn direction(face: usize, st: Vec2) -> Vec3 {
    let (sc, tc) = (2.0 * st.x - 1.0, 2.0 * st.y - 1.0);
    let d = match face {
        0 => Vec3::new(1.0, -tc, -sc),
        1 => Vec3::new(-1.0, -tc, sc),
        2 => Vec3::new(sc, 1.0, tc),
        3 => Vec3::new(sc, -1.0, -tc),
        4 => Vec3::new(sc, -tc, 1.0),
        _ => Vec3::new(-sc, -tc, -1.0),
    };
    d.normalize()
}

/// The direction through the centre of texel (x, y) of a `size`² face.
pub fn texel_direction(face: usize, x: usize, y: usize, size: usize) -> Vec3 {
    let st = (Vec2::new(x as f32, y as f32) + 0.5) / size as f32;
    direction(face, st)
}

/// The texel (x, y) of a `size`² face that direction `d` falls in.
pub fn texel_of(d: Vec3, size: usize) -> (usize, usize, usize) {
    let (face, st) = face_st(d);
    let last = size.saturating_sub(1);
    let x = ((st.x * size as f32) as usize).min(last);
    let y = ((st.y * size as f32) as usize).min(last);
    (face, x, y)
}

/// Solid angle of texel (x, y) of a `size`² face: the exact area on the unit
/// sphere of the square [a, b]² on the face plane at distance 1, from
/// ∫∫ (1 + u² + v²)^(−3/2) du dv = atan(uv / √(1 + u² + v²)) at its corners.
pub fn texel_solid_angle(x: usize, y: usize, size: usize) -> f32 {
    let f = |u: f64, v: f64| (u * v / (1.0 + u * u + v * v).sqrt()).atan();
    let c = |i: usize| 2.0 * i as f64 / size as f64 - 1.0;
    let (u0, u1, v0, v1) = (c(x), c(x + 1), c(y), c(y + 1));
    (f(u1, v1) - f(u0, v1) - f(u1, v0) + f(u0, v0)) as f32
}

/// A face's size at MIP level `level` (at least 1).
pub fn level_size(size: usize, level: usize) -> usize {
    (size >> level).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Vulkan table read directly: the face whose major axis `d` points along.
    fn expected_face(d: Vec3) -> usize {
        let a = d.abs();
        let m = a.max_element();
        if a.x == m {
            if d.x > 0.0 { 0 } else { 1 }
        } else if a.y == m {
            if d.y > 0.0 { 2 } else { 3 }
        } else if d.z > 0.0 {
            4
        } else {
            5
        }
    }

    #[test]
    fn faces_edges_and_corners_follow_the_max_axis_rule_and_the_vulkan_table() {
        // Face centres, and where the rule puts the four corners of +X.
        for (face, axis) in [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z]
            .into_iter()
            .enumerate()
        {
            assert_eq!(face_st(axis), (face, Vec2::splat(0.5)));
        }
        // +X: s grows towards −z, t towards −y; +Y: s towards +x, t towards +z.
        assert_eq!(face_st(Vec3::new(1.0, 0.0, -1.0)).1, Vec2::new(1.0, 0.5));
        let (f, st) = face_st(Vec3::new(1.0, -0.999, 0.0));
        assert!(f == 0 && (st - Vec2::new(0.5, 0.9995)).abs().max_element() < 1e-6);
        assert_eq!(face_st(Vec3::new(0.5, 1.0, 0.0)), (2, Vec2::new(0.75, 0.5)));
        assert_eq!(face_st(Vec3::new(0.0, 1.0, 0.5)), (2, Vec2::new(0.5, 0.75)));
        assert_eq!(face_st(Vec3::new(0.0, -1.0, 0.5)), (3, Vec2::new(0.5, 0.25)));
        assert_eq!(face_st(Vec3::new(0.5, 0.0, -1.0)), (5, Vec2::new(0.25, 0.5)));
        // All 12 edges and 8 corners, and points near them on either side: the
        // face is the max-axis face, (s, t) lies in [0, 1]² and maps back.
        let mut dirs = Vec::new();
        for a in [-1.0f32, 1.0] {
            for b in [-1.0f32, 1.0] {
                for c in [-1.0f32, 0.0, 1.0, 0.3, -0.7] {
                    dirs.extend([Vec3::new(a, b, c), Vec3::new(a, c, b), Vec3::new(c, a, b)]);
                }
                for e in [1e-3f32, -1e-3] {
                    dirs.extend([
                        Vec3::new(a, b + e, 0.2),
                        Vec3::new(0.2, a + e, b),
                        Vec3::new(a, 0.2, b + e),
                    ]);
                }
            }
        }
        for d in dirs {
            let (face, st) = face_st(d);
            // On an edge or corner the first largest axis (x, then y) wins.
            assert_eq!(face, expected_face(d), "{d}");
            assert!(st.cmpge(Vec2::ZERO).all() && st.cmple(Vec2::ONE).all(), "{d}: {st}");
            let back = direction(face, st);
            assert!(back.dot(d.normalize()) > 1.0 - 1e-6, "{d} → {face} {st} → {back}");
        }
    }

    #[test]
    fn direction_to_texel_to_direction_stays_within_half_a_texel() {
        for size in [1usize, 2, 7, 64] {
            let half_diag = std::f32::consts::SQRT_2 / size as f32; // in face units of 2/size
            for i in 0..5000 {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / 5000.0;
                let phi = i as f32 * 2.399_963;
                let r = (1.0 - z * z).sqrt();
                let d = Vec3::new(r * phi.cos(), z, r * phi.sin());
                let (face, x, y) = texel_of(d, size);
                let c = texel_direction(face, x, y, size);
                // Both on the face plane: within half a texel's diagonal of the centre.
                let (f2, st) = face_st(d);
                let cst = face_st(c).1;
                if f2 == face {
                    assert!((st - cst).abs().max_element() <= 0.5 / size as f32 + 1e-5, "{d}");
                }
                // On the sphere the angle is below half the largest texel diagonal.
                assert!(d.angle_between(c) <= half_diag.atan() + 1e-4, "{d} {c}");
            }
        }
    }

    #[test]
    fn texel_solid_angles_sum_to_the_sphere() {
        for size in [1usize, 3, 16] {
            let total: f64 = (0..size * size)
                .map(|i| texel_solid_angle(i % size, i / size, size) as f64)
                .sum::<f64>()
                * FACES as f64;
            assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-5, "{size}: {total}");
        }
        // The centre texel of a big face is ~ (2/size)² sr; a corner one ~ 1/√27 of that.
        let s = 512;
        let centre = texel_solid_angle(s / 2, s / 2, s);
        assert!((centre / (4.0 / (s * s) as f32) - 1.0).abs() < 1e-3);
        let corner = texel_solid_angle(0, 0, s) / centre;
        assert!((corner - 1.0 / 27f32.sqrt()).abs() < 1e-2, "{corner}");
    }
}
