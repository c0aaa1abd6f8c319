//! `--write-mesh`: the low-poly as glTF with its MikkTSpace TANGENT attribute and a
//! material whose normalTexture is the baked map, so a glTF viewer shows the map
//! with exactly the frames it was baked in. Vertices are split where face corners
//! sharing a vertex got different tangents (as MikkTSpace requires).

use crate::BakeError;
use glam::{Vec3, Vec4};
use kiln_scene::Scene;
use serde_json::{Value, json};
use std::collections::HashMap;

/// (glTF JSON, binary buffer) for `low` with `tangents` per (mesh, primitive) face
/// corner. `map_uri` is referenced as normalTexture when `tangent_space`.
pub fn low_poly_gltf(
    low: &Scene,
    tangents: &HashMap<(usize, usize), Vec<[f32; 4]>>,
    map_uri: &str,
    bin_uri: &str,
    tangent_space: bool,
) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut add = |bin: &mut Vec<u8>,
                   bytes: Vec<u8>,
                   count: usize,
                   ty: &str,
                   ctype: u32,
                   target: u32,
                   mm: Option<(Vec3, Vec3)>| {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target}));
        bin.extend_from_slice(&bytes);
        let mut a = json!({"bufferView": views.len() - 1, "componentType": ctype, "count": count, "type": ty});
        if let Some((lo, hi)) = mm {
            a["min"] = json!(lo.to_array());
            a["max"] = json!(hi.to_array());
        }
        accessors.push(a);
        accessors.len() - 1
    };
    let f32s = |v: Vec<f32>| v.into_iter().flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let mut materials = Vec::new();
    let mut meshes = Vec::new();
    let mut mesh_index = HashMap::new();
    for inst in &low.instances {
        if mesh_index.contains_key(&inst.mesh) {
            continue;
        }
        let mut prims = Vec::new();
        for (pi, p) in low.meshes[inst.mesh].primitives.iter().enumerate() {
            let (Some(tg), Some(nrm), Some(uv)) = (tangents.get(&(inst.mesh, pi)), p.normals.as_ref(), p.uv0.as_ref())
            else {
                continue;
            };
            // Split vertices by (original index, tangent).
            let mut remap: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
            let (mut pos, mut nor, mut tex, mut tan, mut idx) = (vec![], vec![], vec![], vec![], vec![]);
            for (t, tri) in p.triangles.iter().enumerate() {
                for c in 0..3 {
                    let v = tri[c];
                    let tv = tg[t * 3 + c];
                    let key = (v, tv.map(f32::to_bits));
                    let next = pos.len() as u32;
                    let id = *remap.entry(key).or_insert_with(|| {
                        pos.push(p.positions[v as usize]);
                        nor.push(nrm[v as usize].normalize_or(Vec3::Z));
                        tex.push(uv[v as usize]);
                        let t3 = Vec3::new(tv[0], tv[1], tv[2]).normalize_or(Vec3::X);
                        tan.push(Vec4::new(t3.x, t3.y, t3.z, if tv[3] < 0.0 { -1.0 } else { 1.0 }));
                        next
                    });
                    idx.push(id);
                }
            }
            if pos.is_empty() {
                continue;
            }
            let (lo, hi) = pos
                .iter()
                .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), p| {
                    (a.min(*p), b.max(*p))
                });
            let n = pos.len();
            let a_pos = add(
                &mut bin,
                f32s(pos.iter().flat_map(|v| v.to_array()).collect()),
                n,
                "VEC3",
                5126,
                34962,
                Some((lo, hi)),
            );
            let a_nor = add(
                &mut bin,
                f32s(nor.iter().flat_map(|v| v.to_array()).collect()),
                n,
                "VEC3",
                5126,
                34962,
                None,
            );
            let a_tex = add(
                &mut bin,
                f32s(tex.iter().flat_map(|v| v.to_array()).collect()),
                n,
                "VEC2",
                5126,
                34962,
                None,
            );
            let a_tan = add(
                &mut bin,
                f32s(tan.iter().flat_map(|v| v.to_array()).collect()),
                n,
                "VEC4",
                5126,
                34962,
                None,
            );
            let a_idx = add(
                &mut bin,
                idx.iter().flat_map(|i| i.to_le_bytes()).collect(),
                idx.len(),
                "SCALAR",
                5125,
                34963,
                None,
            );
            let src = low.material(p);
            let mut m = json!({
                "name": src.name,
                "pbrMetallicRoughness": {"baseColorFactor": src.base_color.to_array(), "metallicFactor": 0.0, "roughnessFactor": 1.0},
                "doubleSided": src.double_sided,
            });
            if tangent_space {
                m["normalTexture"] = json!({"index": 0});
            }
            materials.push(m);
            prims.push(json!({
                "attributes": {"POSITION": a_pos, "NORMAL": a_nor, "TEXCOORD_0": a_tex, "TANGENT": a_tan},
                "indices": a_idx,
                "material": materials.len() - 1,
            }));
        }
        mesh_index.insert(inst.mesh, meshes.len());
        meshes.push(json!({"name": low.meshes[inst.mesh].name, "primitives": prims}));
    }
    let nodes: Vec<Value> = low
        .instances
        .iter()
        .map(|i| {
            let mut n = json!({"name": i.name, "mesh": mesh_index[&i.mesh]});
            if i.world != glam::DMat4::IDENTITY {
                n["matrix"] = json!(i.world.as_mat4().to_cols_array());
            }
            n
        })
        .collect();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut root = json!({
        "asset": {"version": "2.0", "generator": concat!("Kiln ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len(), "uri": bin_uri}],
    });
    if tangent_space {
        root["images"] = json!([{"uri": map_uri}]);
        root["textures"] = json!([{"source": 0, "sampler": 0}]);
        root["samplers"] = json!([{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}]);
    }
    let text = serde_json::to_vec_pretty(&root).map_err(|e| BakeError::Output {
        path: bin_uri.into(),
        message: e.to_string(),
    })?;
    Ok((text, bin))
}
