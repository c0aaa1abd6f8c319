//! A scene written as a fresh glTF: positions, normals, TEXCOORD_0/1, optional
//! MikkTSpace TANGENTs, indices, factor-only materials and one node per instance.
//!
//! Used for `kiln bake normal --write-mesh` (the low-poly with the exact tangents
//! the map was baked in, and the map as normalTexture) and for light-map output of
//! scenes that were not glTF to begin with (OBJ). Vertices are split where face
//! corners sharing a vertex got different tangents, as MikkTSpace requires.

use crate::BakeError;
use glam::{Vec3, Vec4};
use kiln_scene::Scene;
use serde_json::{Value, json};
use std::collections::HashMap;

/// What to add to the written scene.
#[derive(Default)]
pub struct Extras<'a> {
    /// MikkTSpace tangents per (mesh, primitive) face corner: written as TANGENT.
    pub tangents: Option<&'a HashMap<(usize, usize), Vec<[f32; 4]>>>,
    /// A tangent-space normal map every material references as normalTexture.
    pub normal_map_uri: Option<&'a str>,
    /// Per node index: JSON merged into that node's `extras`.
    pub node_extras: HashMap<usize, Value>,
    /// JSON merged into the root's `extras`.
    pub root_extras: Option<Value>,
}

/// (glTF JSON, binary buffer) for `scene`; the buffer is referenced as `bin_uri`.
pub fn scene_gltf(low: &Scene, extras: &Extras, bin_uri: &str) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    let no_tangents = HashMap::new();
    let tangents = extras.tangents.unwrap_or(&no_tangents);
    let tangent_space = extras.normal_map_uri.is_some();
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
    let mut uses_strength = false;
    let mut meshes = Vec::new();
    let mut mesh_index = HashMap::new();
    for inst in &low.instances {
        if mesh_index.contains_key(&inst.mesh) {
            continue;
        }
        let mut prims = Vec::new();
        for (pi, p) in low.meshes[inst.mesh].primitives.iter().enumerate() {
            if p.triangles.is_empty() {
                continue;
            }
            let tg = tangents.get(&(inst.mesh, pi));
            // Split vertices by (original index, tangent).
            let mut remap: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
            let (mut pos, mut nor, mut tex, mut tex1, mut tan, mut idx) =
                (vec![], vec![], vec![], vec![], vec![], vec![]);
            for (t, tri) in p.triangles.iter().enumerate() {
                for c in 0..3 {
                    let v = tri[c];
                    let tv = tg.map_or([0.0; 4], |tg| tg[t * 3 + c]);
                    let key = (v, tv.map(f32::to_bits));
                    let next = pos.len() as u32;
                    let id = *remap.entry(key).or_insert_with(|| {
                        pos.push(p.positions[v as usize]);
                        if let Some(n) = &p.normals {
                            nor.push(n[v as usize].normalize_or(Vec3::Z));
                        }
                        if let Some(uv) = &p.uv0 {
                            tex.push(uv[v as usize]);
                        }
                        if let Some(uv) = &p.uv1 {
                            tex1.push(uv[v as usize]);
                        }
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
            let mut attributes = json!({"POSITION": a_pos});
            if !nor.is_empty() {
                attributes["NORMAL"] = json!(add(
                    &mut bin,
                    f32s(nor.iter().flat_map(|v| v.to_array()).collect()),
                    n,
                    "VEC3",
                    5126,
                    34962,
                    None
                ));
            }
            if tex.is_empty() && !tex1.is_empty() {
                // glTF texture-coordinate sets must be continuous from 0: without
                // material UVs, TEXCOORD_0 repeats the light-map UVs.
                tex = tex1.clone();
            }
            if !tex.is_empty() {
                attributes["TEXCOORD_0"] = json!(add(
                    &mut bin,
                    f32s(tex.iter().flat_map(|v| v.to_array()).collect()),
                    n,
                    "VEC2",
                    5126,
                    34962,
                    None
                ));
            }
            if !tex1.is_empty() {
                attributes["TEXCOORD_1"] = json!(add(
                    &mut bin,
                    f32s(tex1.iter().flat_map(|v| v.to_array()).collect()),
                    n,
                    "VEC2",
                    5126,
                    34962,
                    None
                ));
            }
            if tg.is_some() {
                attributes["TANGENT"] = json!(add(
                    &mut bin,
                    f32s(tan.iter().flat_map(|v| v.to_array()).collect()),
                    n,
                    "VEC4",
                    5126,
                    34962,
                    None
                ));
            }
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
            let peak = src.emissive.max_element();
            if peak > 0.0 {
                m["emissiveFactor"] = json!((src.emissive / peak.max(1.0)).to_array());
                if peak > 1.0 {
                    m["extensions"] = json!({"KHR_materials_emissive_strength": {"emissiveStrength": peak}});
                    uses_strength = true;
                }
            }
            if tangent_space {
                m["normalTexture"] = json!({"index": 0});
            }
            materials.push(m);
            prims.push(json!({"attributes": attributes, "indices": a_idx, "material": materials.len() - 1}));
        }
        mesh_index.insert(inst.mesh, meshes.len());
        meshes.push(json!({"name": low.meshes[inst.mesh].name, "primitives": prims}));
    }
    let nodes: Vec<Value> = low
        .instances
        .iter()
        .map(|i| {
            let mut n = json!({"name": i.name, "mesh": mesh_index[&i.mesh]});
            if let Some(e) = extras.node_extras.get(&i.node) {
                n["extras"] = e.clone();
            }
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
    if uses_strength {
        root["extensionsUsed"] = json!(["KHR_materials_emissive_strength"]);
    }
    if let Some(e) = &extras.root_extras {
        root["extras"] = e.clone();
    }
    if let Some(map_uri) = extras.normal_map_uri {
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
