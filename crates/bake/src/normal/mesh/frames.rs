//! The low-poly's frames: MikkTSpace tangents per face corner (computed on the
//! exact low-poly the runtime draws, so the map decodes with the engine's own
//! frames), carried into the bake frame per triangle, and the world → object
//! matrices for object-space maps.

use super::input_err;
use crate::BakeError;
use crate::texel::geometry::Geometry;
use glam::{DMat3, Mat3, Vec3};
use kiln_scene::Scene;
use kiln_scene::tangent::mikktspace;
use std::collections::HashMap;

/// MikkTSpace tangents per (mesh, primitive) face corner.
pub type Tangents = HashMap<(usize, usize), Vec<[f32; 4]>>;

/// The low-poly frame at one triangle: per-corner tangents (bake frame) and sign.
#[derive(Clone, Copy)]
pub struct TriFrame {
    pub t: [Vec3; 3],
    pub w: f32,
}

/// Check that the low-poly carries what engines need to read the map (TEXCOORD_0
/// and NORMAL on every drawn primitive) and compute its tangents.
pub fn low_poly_tangents(low: &Scene) -> Result<Tangents, BakeError> {
    let mut tangents = HashMap::new();
    for inst in &low.instances {
        for (pi, prim) in low.meshes[inst.mesh].primitives.iter().enumerate() {
            if prim.triangles.is_empty() || tangents.contains_key(&(inst.mesh, pi)) {
                continue;
            }
            if prim.uv0.is_none() {
                return Err(input_err(low, inst.mesh, pi, "low-poly has no TEXCOORD_0 to bake into"));
            }
            if prim.normals.is_none() {
                return Err(input_err(
                    low,
                    inst.mesh,
                    pi,
                    "low-poly has no NORMAL (its shading normals define the bake)",
                ));
            }
            tangents.insert((inst.mesh, pi), mikktspace(prim).expect("normals and uv0 present"));
        }
    }
    Ok(tangents)
}

/// Per low-poly triangle: tangent frame in the bake frame (t transformed like a
/// direction by the node's matrix, then normalised per vertex; corners reordered
/// where a mirroring matrix flipped the winding).
pub fn triangle_frames(low: &Scene, lg: &Geometry, tangents: &Tangents) -> Vec<TriFrame> {
    lg.source
        .iter()
        .map(|src| {
            let inst = &low.instances[src.instance as usize];
            let m3 = DMat3::from_mat4(inst.world);
            let flip = m3.determinant() < 0.0;
            let corners = if flip { [0, 2, 1] } else { [0, 1, 2] };
            let tg = &tangents[&(inst.mesh, src.primitive as usize)];
            let t = corners.map(|c| {
                let v = tg[src.triangle as usize * 3 + c];
                (m3 * Vec3::new(v[0], v[1], v[2]).as_dvec3())
                    .as_vec3()
                    .normalize_or_zero()
            });
            // The bitangent w·cross(n, t) flips under a mirroring matrix
            // (cross(Mn, Mt) = det(M)·M(n × t)); sign(det) restores it, as the
            // runtime does (docs/CONVENTIONS.md, "Normal maps").
            let sign = if flip { -1.0 } else { 1.0 };
            TriFrame {
                t,
                w: tg[src.triangle as usize * 3][3] * sign,
            }
        })
        .collect()
}

/// Object space: world normal → each low-poly node's object space (n_obj ∝ Mᵀ n_world).
pub fn to_object(low: &Scene) -> Vec<Mat3> {
    low.instances
        .iter()
        .map(|i| DMat3::from_mat4(i.world).transpose().as_mat3())
        .collect()
}

/// `nh` in the tangent frame at barycentrics (b0, b1, b2) with interpolated
/// normal `n_i`: [t b n]·c = nh solved exactly (so the runtime's
/// normalize(x·t + y·b + z·n) reproduces nh), or projected onto the normalised
/// frame where it is singular.
pub fn to_tangent(fr: &TriFrame, b: [f32; 3], n_i: Vec3, n: Vec3, nh: Vec3) -> Vec3 {
    let t = fr.t[0] * b[0] + fr.t[1] * b[1] + fr.t[2] * b[2];
    let bt = n_i.cross(t) * fr.w;
    let m = Mat3::from_cols(t, bt, n_i);
    if m.determinant().abs() > 1e-12 {
        m.inverse() * nh
    } else {
        let tn = t.normalize_or(Vec3::X);
        Vec3::new(nh.dot(tn), nh.dot(n.cross(tn) * fr.w), nh.dot(n))
    }
}
