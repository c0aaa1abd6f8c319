//! MikkTSpace tangent frames, exactly as glTF engines generate them.
//!
//! Tangents come from `bevy_mikktspace` (byte-identical to Mikkelsen's C
//! reference) on the primitive's object-space positions, normals and TEXCOORD_0,
//! per face corner. glTF's UV origin is the image's top-left but its normal maps are
//! +Y up, so the texture coordinates handed to MikkTSpace are (u, 1 − v): the
//! bitangent then points up the image, as glTF, Blender and Bevy expect.
//! At run time (and when Kiln encodes), per fragment:
//! t, n = barycentric interpolation of the per-vertex values (not renormalised),
//! b = w · cross(n, t), and the mapped normal is normalize(x·t + y·b + z·n).

use crate::Primitive;

struct Mikk<'a> {
    prim: &'a Primitive,
    normals: &'a [glam::Vec3],
    uv: &'a [glam::Vec2],
    out: Vec<[f32; 4]>,
}

impl bevy_mikktspace::Geometry for Mikk<'_> {
    fn num_faces(&self) -> usize {
        self.prim.triangles.len()
    }
    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }
    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        self.prim.positions[self.prim.triangles[face][vert] as usize].to_array()
    }
    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        self.normals[self.prim.triangles[face][vert] as usize].to_array()
    }
    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        let t = self.uv[self.prim.triangles[face][vert] as usize];
        [t.x, 1.0 - t.y]
    }
    fn set_tangent(&mut self, ts: Option<bevy_mikktspace::TangentSpace>, face: usize, vert: usize) {
        self.out[face * 3 + vert] = ts.unwrap_or_default().tangent_encoded();
    }
}

/// Per face-corner tangents (xyz, w) of a primitive in object space, indexed
/// `triangle * 3 + corner`. None when the primitive lacks normals or TEXCOORD_0.
pub fn mikktspace(prim: &Primitive) -> Option<Vec<[f32; 4]>> {
    let (normals, uv) = (prim.normals.as_ref()?, prim.uv0.as_ref()?);
    let mut g = Mikk {
        prim,
        normals,
        uv,
        out: vec![[1.0, 0.0, 0.0, 1.0]; prim.triangles.len() * 3],
    };
    bevy_mikktspace::generate_tangents(&mut g).ok()?;
    Some(g.out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Vec2, Vec3};

    #[test]
    fn plane_tangent_is_plus_u_and_bitangent_points_up_the_image() {
        // Plane facing +Y, u along +X, glTF v along +Z (down the image): the tangent
        // is +X and w·cross(n, t) is −Z, i.e. towards decreasing v, up the image.
        let prim = Primitive {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 1.0),
                Vec3::new(0.0, 0.0, 1.0),
            ],
            normals: Some(vec![Vec3::Y; 4]),
            uv0: Some(vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.0, 1.0),
            ]),
            uv1: None,
            tangents: None,
            triangles: vec![[0, 2, 1], [0, 3, 2]],
            material: None,
        };
        let t = mikktspace(&prim).unwrap();
        for c in &t {
            let tan = Vec3::new(c[0], c[1], c[2]);
            assert!((tan - Vec3::X).length() < 1e-5, "{tan}");
            let b = Vec3::Y.cross(tan) * c[3];
            assert!((b - Vec3::NEG_Z).length() < 1e-5, "bitangent {b}");
        }
    }
}
