//! The lightmapped glTF: the input scene rewritten, keeping everything Kiln does
//! not understand (docs/CONVENTIONS.md, "Bake output").
//!
//! Every buffer is merged into one `<stem>.bin`, external images are embedded so
//! the output directory is self-contained, primitives whose light-map UVs Kiln
//! generated are re-indexed with their new TEXCOORD_1, and every lightmapped node
//! gets `extras.kiln_lightmap` (the root `extras.kiln_lightmaps`). OBJ input has no
//! glTF to rewrite and is written afresh ([`super::gltf_fresh`]).

use super::out_err;
use crate::BakeError;
use crate::texel::placement::Placement;
use glam::Vec2;
use kiln_scene::{Scene, SourceFormat};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::Path;

/// One primitive after generating texture coordinates for it (a light-map
/// unwrap, or a projection mapping): its vertices split where the new UVs need
/// it, every other attribute carried over through `xref`.
#[derive(Debug, Clone)]
pub struct GeneratedPrimitive {
    /// Input vertex of each output vertex.
    pub xref: Vec<u32>,
    pub triangles: Vec<[u32; 3]>,
    /// The set `uv` is written as: TEXCOORD_`texcoord`.
    pub texcoord: u32,
    /// The generated UVs, one per output vertex.
    pub uv: Vec<Vec2>,
    /// What becomes of the TANGENT attribute.
    pub tangents: Tangents,
}

/// TANGENT of a [`GeneratedPrimitive`].
#[derive(Debug, Clone, PartialEq)]
pub enum Tangents {
    /// Carried over through `xref` (the UVs generated are not the ones tangents follow).
    Keep,
    /// Regenerated (MikkTSpace), one per output vertex.
    Write(Vec<[f32; 4]>),
    /// Removed: new TEXCOORD_0 without the NORMAL that tangents need.
    Drop,
}

/// Primitives whose UVs were generated, and the scene with them in place.
#[derive(Clone, Copy)]
pub struct Rewrite<'a> {
    pub scene: &'a Scene,
    /// `(mesh, primitive)` → what was generated for it. Mesh indices at or past
    /// the input's mesh count name the `clones`.
    pub primitives: &'a [((usize, usize), GeneratedPrimitive)],
    /// `(node, mesh)`: a copy of `mesh` appended to the meshes (in this order, so
    /// clone k is mesh `meshes.len() + k`) and given to `node` alone, for a node
    /// whose UVs differ from the other nodes drawing that mesh.
    pub clones: &'a [(usize, usize)],
}

/// File name of light-map atlas `i`'s EXR (docs/CONVENTIONS.md, "Bake output").
pub fn atlas_file(i: usize) -> String {
    format!("lightmap-{i}.exr")
}

/// File name of directional atlas `i`'s L1 image (docs/CONVENTIONS.md,
/// "Directional light maps").
pub fn dir_file(i: usize) -> String {
    format!("lightmap-{i}-dir.exr")
}

/// File name of atlas `i`'s shadow mask (docs/CONVENTIONS.md, "Mixed lighting").
pub fn mask_file(i: usize) -> String {
    format!("shadowmask-{i}.png")
}

/// An atlas as the root's `kiln_lightmaps` lists it: its size and its compact copies.
#[derive(Debug, Clone, Default)]
pub struct AtlasRef {
    pub width: u32,
    pub height: u32,
    pub encoded: Vec<super::compact::Encoded>,
    /// A directional bake's mode (`mono-sh`, `sh`); None: L0 only.
    pub directional: Option<&'static str>,
    /// A shadow mask's channels (light names); None: no mask.
    pub shadowmask: Option<Vec<String>>,
}

/// The `shadowmask` object of atlas `i`.
fn mask_ref(i: usize, channels: &[String]) -> Value {
    json!({"uri": mask_file(i), "channels": channels})
}

/// The `directional` object of atlas `i` of a directional bake.
fn directional_ref(i: usize, mode: &str) -> Value {
    let layers = if mode == "sh" { 3 } else { 1 };
    json!({"mode": mode, "uri": dir_file(i), "layers": layers})
}

/// Per node: its `kiln_lightmap` extras; and the root's `kiln_lightmaps`.
fn lightmap_refs(scene: &Scene, placements: &[Placement], atlases: &[AtlasRef]) -> (HashMap<usize, Value>, Value) {
    let nodes = placements
        .iter()
        .map(|p| {
            let i = p.atlas as usize;
            let mut lm = json!({"atlas": p.atlas, "scale_offset": p.scale_offset, "uri": atlas_file(i)});
            if let Some(mode) = atlases.get(i).and_then(|a| a.directional) {
                lm["directional"] = directional_ref(i, mode);
            }
            if let Some(ch) = atlases.get(i).and_then(|a| a.shadowmask.as_ref()) {
                lm["shadowmask"] = mask_ref(i, ch);
            }
            (scene.instances[p.instance as usize].node, lm)
        })
        .collect();
    let atlases: Vec<Value> = atlases
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let mut v = json!({"uri": atlas_file(i), "width": a.width, "height": a.height});
            if !a.encoded.is_empty() {
                v["encoded"] = json!(a.encoded);
            }
            if let Some(mode) = a.directional {
                v["directional"] = directional_ref(i, mode);
            }
            if let Some(ch) = &a.shadowmask {
                v["shadowmask"] = mask_ref(i, ch);
            }
            v
        })
        .collect();
    let root = json!({
        "format": super::manifest::FORMAT_VERSION,
        "encoding": "RGBA32F: RGB = irradiance / pi (scene-linear), A = 1 valid texel, 0 gutter or invalid",
        "texcoord": 1,
        "atlases": atlases,
    });
    (nodes, root)
}

/// glTF component size in bytes and component count of an accessor.
fn element_layout(accessor: &Value) -> Option<(usize, usize)> {
    let size = match accessor["componentType"].as_u64()? {
        5120 | 5121 => 1,
        5122 | 5123 => 2,
        5125 | 5126 => 4,
        _ => return None,
    };
    let comps = match accessor["type"].as_str()? {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" | "MAT2" => 4,
        "MAT3" => 9,
        "MAT4" => 16,
        _ => return None,
    };
    Some((size, comps))
}

/// Append an accessor holding `elements` (each `elem` bytes, 4-byte aligned as
/// glTF requires of vertex attributes) to the document. Returns its index.
fn push_accessor(
    root: &mut Value,
    bin: &mut Vec<u8>,
    template: Value,
    elements: &[&[u8]],
    elem: usize,
    target: u32,
) -> usize {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let stride = if target == 34962 { elem.div_ceil(4) * 4 } else { elem };
    let offset = bin.len();
    for e in elements {
        bin.extend_from_slice(e);
        bin.extend(std::iter::repeat_n(0u8, stride - elem));
    }
    let mut view = json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset, "target": target});
    if stride != elem {
        view["byteStride"] = json!(stride);
    }
    let views = root["bufferViews"].as_array_mut().expect("bufferViews is an array");
    views.push(view);
    let mut a = template;
    a["bufferView"] = json!(views.len() - 1);
    a["count"] = json!(elements.len());
    let accessors = root["accessors"].as_array_mut().expect("accessors is an array");
    accessors.push(a);
    accessors.len() - 1
}

/// Copies of the elements `xref` picks from accessor `ai` (raw bytes, any type),
/// with a sparse accessor's substitutions applied (glTF 2.0 §3.6.2.3).
fn gather(root: &Value, bin: &[u8], ai: usize, xref: &[u32]) -> Result<(Value, Vec<Vec<u8>>, usize), String> {
    let a = &root["accessors"][ai];
    let (size, comps) = element_layout(a).ok_or_else(|| format!("accessor {ai} has an unknown type"))?;
    let elem = size * comps;
    let view_base = |view: &Value, extra: &Value| -> (usize, Option<usize>) {
        let base = view["byteOffset"].as_u64().unwrap_or(0) as usize + extra.as_u64().unwrap_or(0) as usize;
        (base, view["byteStride"].as_u64().map(|s| s as usize))
    };
    let (base, stride) = match a["bufferView"].as_u64() {
        Some(v) => {
            let (b, s) = view_base(&root["bufferViews"][v as usize], &a["byteOffset"]);
            (Some(b), s.unwrap_or(elem))
        }
        None => (None, elem),
    };
    let element = |x: u32| -> Result<Vec<u8>, String> {
        match base {
            None => Ok(vec![0u8; elem]),
            Some(b) => {
                let o = b + x as usize * stride;
                bin.get(o..o + elem)
                    .map(<[u8]>::to_vec)
                    .ok_or_else(|| format!("accessor {ai} lies outside its buffer"))
            }
        }
    };
    // Sparse substitutions: element index → replacement bytes.
    let mut sparse: HashMap<u32, Vec<u8>> = HashMap::new();
    if let Some(sp) = a.get("sparse") {
        let count = sp["count"]
            .as_u64()
            .ok_or_else(|| format!("accessor {ai}: sparse without count"))? as usize;
        let (ib, _) = view_base(
            &root["bufferViews"][sp["indices"]["bufferView"].as_u64().unwrap_or(u64::MAX) as usize],
            &sp["indices"]["byteOffset"],
        );
        let (vb, _) = view_base(
            &root["bufferViews"][sp["values"]["bufferView"].as_u64().unwrap_or(u64::MAX) as usize],
            &sp["values"]["byteOffset"],
        );
        let isize = match sp["indices"]["componentType"].as_u64() {
            Some(5121) => 1,
            Some(5123) => 2,
            Some(5125) => 4,
            _ => return Err(format!("accessor {ai}: sparse indices of an unknown type")),
        };
        let outside = || format!("accessor {ai}: sparse data lies outside its buffer");
        for k in 0..count {
            let ib = bin.get(ib + k * isize..ib + (k + 1) * isize).ok_or_else(outside)?;
            let mut le = [0u8; 4];
            le[..isize].copy_from_slice(ib);
            let index = u32::from_le_bytes(le);
            let v = bin.get(vb + k * elem..vb + (k + 1) * elem).ok_or_else(outside)?;
            sparse.insert(index, v.to_vec());
        }
    }
    let mut out = Vec::with_capacity(xref.len());
    for &x in xref {
        out.push(match sparse.get(&x) {
            Some(v) => v.clone(),
            None => element(x)?,
        });
    }
    let mut template = json!({"componentType": a["componentType"], "type": a["type"]});
    if a["normalized"].as_bool() == Some(true) {
        template["normalized"] = json!(true);
    }
    Ok((template, out, elem))
}

/// Rewrite each generated primitive: every attribute (and morph target) re-indexed
/// through `xref`, the generated TEXCOORD_n (and TANGENT), and a triangle-list
/// index buffer. Clones are made first, so their primitives can be rewritten.
fn rewrite_generated(scene: &Scene, root: &mut Value, bin: &mut Vec<u8>, g: Rewrite) -> Result<(), BakeError> {
    for key in ["bufferViews", "accessors", "meshes"] {
        if root.get(key).is_none() {
            root[key] = json!([]);
        }
    }
    for &(node, mesh) in g.clones {
        let copy = root["meshes"][mesh].clone();
        let meshes = root["meshes"].as_array_mut().expect("meshes is an array");
        meshes.push(copy);
        let index = meshes.len() - 1;
        root["nodes"][node]["mesh"] = json!(index);
    }
    for ((m, pi), gp) in g.primitives {
        let bad = |msg: String| out_err(&scene.path, format!("mesh {m}, primitive {pi}: {msg}"));
        let prim = root["meshes"][*m]["primitives"][*pi].clone();
        let mut new_prim = prim.clone();
        let uv_name = format!("TEXCOORD_{}", gp.texcoord);
        let mut replaced = vec![uv_name.as_str()];
        if gp.tangents != Tangents::Keep {
            replaced.push("TANGENT");
        }
        let mut attributes = remap_attributes(&prim["attributes"], root, bin, gp, &replaced).map_err(&bad)?;
        let floats = |v: &mut dyn Iterator<Item = f32>| -> Vec<u8> { v.flat_map(f32::to_le_bytes).collect() };
        let uv: Vec<Vec<u8>> = gp.uv.iter().map(|u| floats(&mut u.to_array().into_iter())).collect();
        let refs: Vec<&[u8]> = uv.iter().map(Vec::as_slice).collect();
        let uv_acc = push_accessor(
            root,
            bin,
            json!({"componentType": 5126, "type": "VEC2"}),
            &refs,
            8,
            34962,
        );
        attributes[uv_name.as_str()] = json!(uv_acc);
        if attributes.get("TEXCOORD_0").is_none() {
            // Texture-coordinate sets must be continuous from 0 (glTF §3.7.2.1).
            attributes["TEXCOORD_0"] = json!(uv_acc);
        }
        if let Tangents::Write(t) = &gp.tangents {
            let tb: Vec<Vec<u8>> = t.iter().map(|t| floats(&mut t.iter().copied())).collect();
            let refs: Vec<&[u8]> = tb.iter().map(Vec::as_slice).collect();
            let acc = push_accessor(
                root,
                bin,
                json!({"componentType": 5126, "type": "VEC4"}),
                &refs,
                16,
                34962,
            );
            attributes["TANGENT"] = json!(acc);
        }
        new_prim["attributes"] = attributes;
        if let Some(targets) = prim["targets"].as_array() {
            let mut nt = Vec::new();
            for t in targets {
                nt.push(remap_attributes(t, root, bin, gp, &replaced).map_err(&bad)?);
            }
            new_prim["targets"] = json!(nt);
        }
        let idx: Vec<[u8; 4]> = gp.triangles.iter().flatten().map(|i| i.to_le_bytes()).collect();
        let refs: Vec<&[u8]> = idx.iter().map(|b| b.as_slice()).collect();
        let indices = push_accessor(
            root,
            bin,
            json!({"componentType": 5125, "type": "SCALAR"}),
            &refs,
            4,
            34963,
        );
        new_prim["indices"] = json!(indices);
        new_prim["mode"] = json!(4);
        root["meshes"][*m]["primitives"][*pi] = new_prim;
    }
    Ok(())
}

/// One attribute set (a primitive's `attributes` or a morph target) re-indexed
/// through the generated primitive's `xref`, as new accessors; the attributes
/// named in `replaced` are left out (the caller writes new ones).
fn remap_attributes(
    set: &Value,
    root: &mut Value,
    bin: &mut Vec<u8>,
    gp: &GeneratedPrimitive,
    replaced: &[&str],
) -> Result<Value, String> {
    let mut out = serde_json::Map::new();
    for (name, acc) in set.as_object().into_iter().flatten() {
        if replaced.contains(&name.as_str()) {
            continue;
        }
        let ai = acc
            .as_u64()
            .ok_or_else(|| format!("attribute {name} is not an accessor index"))? as usize;
        let (mut template, elements, elem) = gather(root, bin, ai, &gp.xref).map_err(|e| format!("{name}: {e}"))?;
        if name == "POSITION" {
            let f = |e: &[u8], c: usize| f32::from_le_bytes(e[c * 4..c * 4 + 4].try_into().expect("4 bytes"));
            let lo: Vec<f32> = (0..3)
                .map(|c| elements.iter().map(|e| f(e, c)).fold(f32::MAX, f32::min))
                .collect();
            let hi: Vec<f32> = (0..3)
                .map(|c| elements.iter().map(|e| f(e, c)).fold(f32::MIN, f32::max))
                .collect();
            template["min"] = json!(lo);
            template["max"] = json!(hi);
        }
        let refs: Vec<&[u8]> = elements.iter().map(Vec::as_slice).collect();
        out.insert(
            name.clone(),
            json!(push_accessor(root, bin, template, &refs, elem, 34962)),
        );
    }
    Ok(Value::Object(out))
}

/// The output glTF as (JSON bytes, buffer), its buffer named `<bin_stem>.bin`;
/// `lights` (a JSON array, may be empty) becomes the root's `kiln_lightmaps.lights`,
/// and each field of `extra` (a JSON object, may be empty or null) a field of
/// `kiln_lightmaps` (`probes`, `reflections`).
pub fn lightmapped_gltf(
    scene: &Scene,
    bin_stem: &str,
    placements: &[Placement],
    (atlases, lights, extra): (&[AtlasRef], &Value, &Value),
    generated: Option<Rewrite>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    let (node_refs, mut root_refs) = lightmap_refs(scene, placements, atlases);
    for (k, v) in extra.as_object().into_iter().flatten() {
        root_refs[k] = v.clone();
    }
    // Every light's bake mode (and node), when any is not `baked`: what a runtime
    // draws in real time (docs/CONVENTIONS.md, "Mixed lighting").
    if lights.as_array().is_some_and(|l| !l.is_empty()) {
        root_refs["lights"] = lights.clone();
    }
    if scene.format == SourceFormat::Obj {
        let extras = super::gltf_fresh::Extras {
            node_extras: node_refs
                .into_iter()
                .map(|(n, lm)| (n, json!({"kiln_lightmap": lm})))
                .collect(),
            root_extras: Some(json!({"kiln_lightmaps": root_refs})),
            ..Default::default()
        };
        return fresh_gltf(generated.map_or(scene, |g| g.scene), bin_stem, &extras);
    }
    let mut root_bin = rewritten(scene, generated, warnings)?;
    attach_refs(&mut root_bin.0, node_refs, root_refs).map_err(|e| out_err(&scene.path, e))?;
    finish(scene, root_bin, bin_stem)
}

/// The scene with generated texture coordinates (`kiln unwrap --project`) as
/// (JSON bytes, buffer). OBJ input is written afresh with `tangents` (per face
/// corner of the generated scene's primitives) as TANGENT.
pub fn projected_gltf(
    g: Rewrite,
    tangents: &crate::normal::mesh::frames::Tangents,
    bin_stem: &str,
    warnings: &mut Vec<String>,
) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    if g.scene.format == SourceFormat::Obj {
        let extras = super::gltf_fresh::Extras {
            tangents: Some(tangents),
            ..Default::default()
        };
        return fresh_gltf(g.scene, bin_stem, &extras);
    }
    let root_bin = rewritten(g.scene, Some(g), warnings)?;
    finish(g.scene, root_bin, bin_stem)
}

/// The input glTF with its buffers merged, images embedded and the generated
/// primitives rewritten.
fn rewritten(
    scene: &Scene,
    generated: Option<Rewrite>,
    warnings: &mut Vec<String>,
) -> Result<(Value, Vec<u8>), BakeError> {
    let (mut root, buffers) = kiln_scene::read_gltf_raw(&scene.path)?;
    let mut bin = merge_buffers(&mut root, &buffers);
    embed_images(
        &mut root,
        &mut bin,
        scene.path.parent().unwrap_or(Path::new(".")),
        warnings,
    )
    .map_err(|e| out_err(&scene.path, e))?;
    if let Some(g) = generated {
        rewrite_generated(scene, &mut root, &mut bin, g)?;
    }
    Ok((root, bin))
}

/// The one buffer named, what the validator rejects tidied, and the JSON text.
fn finish(scene: &Scene, (mut root, bin): (Value, Vec<u8>), bin_stem: &str) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    root["buffers"] = json!([{"byteLength": bin.len(), "uri": format!("{bin_stem}.bin")}]);
    // Tidy what the validator rejects and Kiln would pass through: empty `children` arrays.
    for n in root
        .get_mut("nodes")
        .and_then(Value::as_array_mut)
        .into_iter()
        .flatten()
        .filter_map(Value::as_object_mut)
    {
        if n.get("children").and_then(Value::as_array).is_some_and(Vec::is_empty) {
            n.remove("children");
        }
    }
    let text = serde_json::to_vec_pretty(&root).map_err(|e| out_err(&scene.path, e))?;
    Ok((text, bin))
}

/// A scene that was not glTF to begin with (OBJ), written afresh.
fn fresh_gltf(s: &Scene, bin_stem: &str, extras: &super::gltf_fresh::Extras) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    super::gltf_fresh::scene_gltf(s, extras, &format!("{bin_stem}.bin"))
}

fn pad4(bin: &mut Vec<u8>) {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
}

/// Every buffer appended into one (4-byte aligned), bufferViews pointed into it.
fn merge_buffers(root: &mut Value, buffers: &[Vec<u8>]) -> Vec<u8> {
    let mut bin: Vec<u8> = Vec::new();
    let mut base = Vec::new();
    for b in buffers {
        base.push(bin.len());
        bin.extend_from_slice(b);
        pad4(&mut bin);
    }
    if let Some(views) = root.get_mut("bufferViews").and_then(Value::as_array_mut) {
        for v in views {
            let old = v.get("buffer").and_then(Value::as_u64).unwrap_or(0) as usize;
            let off = v.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
            v["buffer"] = json!(0);
            v["byteOffset"] = json!(base.get(old).copied().unwrap_or(0) + off);
        }
    }
    bin
}

/// Embed external images so the output directory is self-contained. Their new
/// bufferViews go after the existing ones; an unreadable image stays external,
/// with a warning.
fn embed_images(
    root: &mut Value,
    bin: &mut Vec<u8>,
    base_dir: &Path,
    warnings: &mut Vec<String>,
) -> Result<(), String> {
    if root.get("bufferViews").is_none() {
        root["bufferViews"] = json!([]);
    }
    let first_view = root["bufferViews"].as_array().map_or(0, Vec::len);
    let mut new_views = Vec::new();
    if let Some(images) = root.get_mut("images").and_then(Value::as_array_mut) {
        for (i, img) in images.iter_mut().enumerate() {
            let Some(uri) = img.get("uri").and_then(Value::as_str).map(str::to_string) else {
                continue;
            };
            if uri.starts_with("data:") {
                continue;
            }
            let p = base_dir.join(uri.replace("%20", " "));
            match std::fs::read(&p) {
                Ok(bytes) => {
                    let mime = if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
                        "image/png"
                    } else {
                        "image/jpeg"
                    };
                    let off = bin.len();
                    bin.extend_from_slice(&bytes);
                    pad4(bin);
                    let obj = img.as_object_mut().expect("image is an object");
                    obj.remove("uri");
                    obj.insert("bufferView".into(), json!(first_view + new_views.len()));
                    obj.insert("mimeType".into(), json!(mime));
                    new_views.push(json!({"buffer": 0, "byteOffset": off, "byteLength": bytes.len()}));
                }
                Err(e) => warnings.push(format!(
                    "image {i} ({}): {e}; left as an external reference",
                    p.display()
                )),
            }
        }
    }
    root["bufferViews"]
        .as_array_mut()
        .ok_or("bufferViews is not an array")?
        .extend(new_views);
    Ok(())
}

/// Light-map references: per node, and the atlas list at the root.
fn attach_refs(root: &mut Value, node_refs: HashMap<usize, Value>, root_refs: Value) -> Result<(), String> {
    let nodes = root.get_mut("nodes").and_then(Value::as_array_mut).ok_or("no nodes")?;
    for (node_index, lm) in node_refs {
        let Some(node) = nodes.get_mut(node_index).and_then(Value::as_object_mut) else {
            continue;
        };
        let extras = node.entry("extras").or_insert_with(|| json!({}));
        if !extras.is_object() {
            let old = extras.take();
            *extras = json!({"kiln_original_extras": old});
        }
        extras["kiln_lightmap"] = lm;
    }
    let obj = root.as_object_mut().ok_or("the glTF root is not an object")?;
    let extras = obj.entry("extras").or_insert_with(|| json!({}));
    if extras.is_object() {
        extras["kiln_lightmaps"] = root_refs;
    }
    Ok(())
}
