//! A scene written as a fresh glTF: positions, normals, TEXCOORD_0/1, optional
//! MikkTSpace TANGENTs, indices, materials (factors and the base-colour and
//! emissive textures, embedded) and one node per instance.
//!
//! Used for `kiln bake normal --write-mesh` (the low-poly with the exact tangents
//! the map was baked in, and the map as normalTexture) and for light-map output of
//! scenes that were not glTF to begin with (OBJ). Vertices are split where face
//! corners sharing a vertex got different tangents, as MikkTSpace requires.

use crate::BakeError;
use glam::{Vec2, Vec3, Vec4};
use kiln_scene::{Primitive, Scene};
use serde_json::{Value, json};
use std::collections::HashMap;

/// What to add to the written scene.
#[derive(Default)]
pub struct Extras<'a> {
    /// MikkTSpace tangents per (mesh, primitive) face corner: written as TANGENT.
    pub tangents: Option<&'a crate::normal::mesh::frames::Tangents>,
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
    let mut w = Buffers::default();
    let mut tex = Textures::default();
    if let Some(map_uri) = extras.normal_map_uri {
        tex.images.push(json!({"uri": map_uri}));
        let sampler = tex.sampler((kiln_scene::Wrap::Repeat, kiln_scene::Wrap::Repeat));
        tex.textures.push(json!({"source": 0, "sampler": sampler}));
    }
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
            let Some(mut prim) = primitive(&mut w, p, tangents.get(&(inst.mesh, pi))) else {
                continue;
            };
            let src = low.material(p);
            let base_texture = src.base_color_texture.and_then(|t| tex.embed(low, &mut w, t));
            // A texture scales the emission; it is written only where there is some.
            let emissive_texture = src
                .emissive_texture
                .filter(|_| src.emissive.max_element() > 0.0)
                .and_then(|t| tex.embed(low, &mut w, t));
            // The material's own normal map, unless a normal bake gives one.
            let normal_texture = src
                .normal_texture
                .filter(|_| !tangent_space)
                .and_then(|t| tex.embed_linear(low, &mut w, t));
            let (mut m, strength) = material(src, tangent_space);
            if let Some(i) = normal_texture {
                m["normalTexture"] = json!({"index": i, "scale": src.normal_scale});
            }
            if let Some(i) = base_texture {
                m["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": i});
            }
            if let Some(i) = emissive_texture {
                m["emissiveTexture"] = json!({"index": i});
            }
            uses_strength |= strength;
            materials.push(m);
            prim["material"] = json!(materials.len() - 1);
            prims.push(prim);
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
    w.pad();
    let mut root = json!({
        "asset": {"version": "2.0", "generator": concat!("Kiln ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": w.accessors,
        "bufferViews": w.views,
        "buffers": [{"byteLength": w.bin.len(), "uri": bin_uri}],
    });
    if uses_strength {
        root["extensionsUsed"] = json!(["KHR_materials_emissive_strength"]);
    }
    if let Some(e) = &extras.root_extras {
        root["extras"] = e.clone();
    }
    if !tex.images.is_empty() {
        root["images"] = json!(tex.images);
        root["textures"] = json!(tex.textures);
        root["samplers"] = json!(tex.samplers);
    }
    let text = serde_json::to_vec_pretty(&root).map_err(|e| BakeError::Output {
        path: bin_uri.into(),
        message: e.to_string(),
    })?;
    Ok((text, w.bin))
}

/// The written glTF's images and textures; the scene's textures (OBJ map_Kd,
/// map_Ke) embedded in the buffer once each.
#[derive(Default)]
struct Textures {
    images: Vec<Value>,
    textures: Vec<Value>,
    /// Scene texture index → glTF texture index.
    embedded: HashMap<usize, usize>,
    /// One sampler per pair of wrap modes used (linear filters, mipmapped).
    samplers: Vec<Value>,
    wraps: Vec<(kiln_scene::Wrap, kiln_scene::Wrap)>,
}

/// glTF's code of a wrap mode (glTF 2.0 §5.26: the OpenGL enums).
fn wrap_code(w: kiln_scene::Wrap) -> u32 {
    match w {
        kiln_scene::Wrap::Repeat => 10497,
        kiln_scene::Wrap::ClampToEdge => 33071,
        kiln_scene::Wrap::MirroredRepeat => 33648,
    }
}

impl Textures {
    /// The glTF texture of scene texture `t`, its image embedded in `w` on
    /// first use; None where its bytes cannot be had.
    fn embed(&mut self, low: &Scene, w: &mut Buffers, t: kiln_scene::TextureRef) -> Option<usize> {
        self.embed_as(low, w, t, true)
    }

    /// [`Self::embed`] for a texture of linear values (a normal map).
    fn embed_linear(&mut self, low: &Scene, w: &mut Buffers, t: kiln_scene::TextureRef) -> Option<usize> {
        self.embed_as(low, w, t, false)
    }

    fn embed_as(&mut self, low: &Scene, w: &mut Buffers, t: kiln_scene::TextureRef, srgb: bool) -> Option<usize> {
        if let Some(&i) = self.embedded.get(&t.texture) {
            return Some(i);
        }
        let (bytes, mime) = image_bytes(low, t.texture, srgb)?;
        w.pad();
        w.views
            .push(json!({"buffer": 0, "byteOffset": w.bin.len(), "byteLength": bytes.len()}));
        w.bin.extend_from_slice(&bytes);
        self.images
            .push(json!({"bufferView": w.views.len() - 1, "mimeType": mime}));
        let tx = &low.textures[t.texture];
        let sampler = self.sampler((tx.wrap_s, tx.wrap_t));
        self.textures
            .push(json!({"source": self.images.len() - 1, "sampler": sampler}));
        self.embedded.insert(t.texture, self.textures.len() - 1);
        Some(self.textures.len() - 1)
    }

    /// The sampler of these wrap modes (S, T), added on first use.
    fn sampler(&mut self, wrap: (kiln_scene::Wrap, kiln_scene::Wrap)) -> usize {
        if let Some(k) = self.wraps.iter().position(|&w| w == wrap) {
            return k;
        }
        self.wraps.push(wrap);
        self.samplers.push(json!({
            "magFilter": 9729, "minFilter": 9987,
            "wrapS": wrap_code(wrap.0), "wrapT": wrap_code(wrap.1),
        }));
        self.wraps.len() - 1
    }
}

/// The buffer being written, with its views and accessors.
#[derive(Default)]
struct Buffers {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Buffers {
    fn pad(&mut self) {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
    }

    /// Append `bytes` as a view and an accessor of `count` elements; its index.
    fn add(
        &mut self,
        bytes: Vec<u8>,
        count: usize,
        ty: &str,
        ctype: u32,
        target: u32,
        mm: Option<(Vec3, Vec3)>,
    ) -> usize {
        self.pad();
        let v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(), "target": target});
        self.views.push(v);
        self.bin.extend_from_slice(&bytes);
        let mut a = json!({"bufferView": self.views.len() - 1, "componentType": ctype, "count": count, "type": ty});
        if let Some((lo, hi)) = mm {
            a["min"] = json!(lo.to_array());
            a["max"] = json!(hi.to_array());
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A float vertex attribute (`ty` VEC2/VEC3/VEC4).
    fn floats(&mut self, values: impl Iterator<Item = f32>, count: usize, ty: &str, mm: Option<(Vec3, Vec3)>) -> usize {
        self.add(values.flat_map(f32::to_le_bytes).collect(), count, ty, 5126, 34962, mm)
    }
}

/// A primitive's vertices split where face corners sharing a vertex got
/// different tangents (as MikkTSpace requires), and its triangle indices.
#[derive(Default)]
struct Split {
    pos: Vec<Vec3>,
    nor: Vec<Vec3>,
    tex: Vec<Vec2>,
    tex1: Vec<Vec2>,
    tan: Vec<Vec4>,
    idx: Vec<u32>,
}

fn split_vertices(p: &Primitive, tg: Option<&Vec<[f32; 4]>>) -> Split {
    let mut s = Split::default();
    let mut remap: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
    for (t, tri) in p.triangles.iter().enumerate() {
        for c in 0..3 {
            let v = tri[c];
            let tv = tg.map_or([0.0; 4], |tg| tg[t * 3 + c]);
            let next = s.pos.len() as u32;
            let id = *remap.entry((v, tv.map(f32::to_bits))).or_insert_with(|| {
                s.pos.push(p.positions[v as usize]);
                if let Some(n) = &p.normals {
                    s.nor.push(n[v as usize].normalize_or(Vec3::Z));
                }
                if let Some(uv) = &p.uv0 {
                    s.tex.push(uv[v as usize]);
                }
                if let Some(uv) = &p.uv1 {
                    s.tex1.push(uv[v as usize]);
                }
                let t3 = Vec3::new(tv[0], tv[1], tv[2]).normalize_or(Vec3::X);
                s.tan
                    .push(Vec4::new(t3.x, t3.y, t3.z, if tv[3] < 0.0 { -1.0 } else { 1.0 }));
                next
            });
            s.idx.push(id);
        }
    }
    s
}

/// One primitive's attributes and indices written into `w` (None when empty).
fn primitive(w: &mut Buffers, p: &Primitive, tg: Option<&Vec<[f32; 4]>>) -> Option<Value> {
    if p.triangles.is_empty() {
        return None;
    }
    let mut s = split_vertices(p, tg);
    if s.pos.is_empty() {
        return None;
    }
    let (lo, hi) = s
        .pos
        .iter()
        .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), p| {
            (a.min(*p), b.max(*p))
        });
    let n = s.pos.len();
    let a_pos = w.floats(s.pos.iter().flat_map(|v| v.to_array()), n, "VEC3", Some((lo, hi)));
    let mut attributes = json!({"POSITION": a_pos});
    if !s.nor.is_empty() {
        attributes["NORMAL"] = json!(w.floats(s.nor.iter().flat_map(|v| v.to_array()), n, "VEC3", None));
    }
    if s.tex.is_empty() && !s.tex1.is_empty() {
        // glTF texture-coordinate sets must be continuous from 0: without
        // material UVs, TEXCOORD_0 repeats the light-map UVs.
        s.tex = s.tex1.clone();
    }
    if !s.tex.is_empty() {
        attributes["TEXCOORD_0"] = json!(w.floats(s.tex.iter().flat_map(|v| v.to_array()), n, "VEC2", None));
    }
    if !s.tex1.is_empty() {
        attributes["TEXCOORD_1"] = json!(w.floats(s.tex1.iter().flat_map(|v| v.to_array()), n, "VEC2", None));
    }
    if tg.is_some() {
        attributes["TANGENT"] = json!(w.floats(s.tan.iter().flat_map(|v| v.to_array()), n, "VEC4", None));
    }
    let indices = w.add(
        s.idx.iter().flat_map(|i| i.to_le_bytes()).collect(),
        s.idx.len(),
        "SCALAR",
        5125,
        34963,
        None,
    );
    Some(json!({"attributes": attributes, "indices": indices}))
}

/// A texture's image as PNG or JPEG bytes and its MIME type: the file it was
/// read from when that is a PNG or JPEG (exact), else the texels as a PNG:
/// an 8-bit colour texture's own bytes, others sRGB-encoded where `srgb`
/// (colour) and as they are otherwise (a normal map): what Kiln read. None when neither works.
fn image_bytes(scene: &Scene, texture: usize, srgb: bool) -> Option<(Vec<u8>, &'static str)> {
    let t = scene.textures.get(texture)?;
    let dir = scene.path.parent().unwrap_or(std::path::Path::new("."));
    if let Ok(bytes) = std::fs::read(dir.join(&t.name)) {
        if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
            return Some((bytes, "image/png"));
        }
        if bytes.starts_with(&[0xff, 0xd8, 0xff]) {
            return Some((bytes, "image/jpeg"));
        }
    }
    let encode = |v: f32| {
        if srgb {
            kiln_scene::texture::linear_to_srgb(v)
        } else {
            v.clamp(0.0, 1.0)
        }
    };
    let to8 = |v: f32| (encode(v) * 255.0).round() as u8;
    // An 8-bit colour texture's own bytes where it has them (exact).
    let rgba: Vec<u8> = (0..t.width as usize * t.height as usize)
        .flat_map(|i| match t.srgb8(i).filter(|_| srgb) {
            Some(p) => p,
            None => {
                let p = t.texel(i);
                [
                    to8(p.x),
                    to8(p.y),
                    to8(p.z),
                    (p.w.clamp(0.0, 1.0) * 255.0).round() as u8,
                ]
            }
        })
        .collect();
    let img = image::RgbaImage::from_raw(t.width, t.height, rgba)?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).ok()?;
    Some((out.into_inner(), "image/png"))
}

/// A factor-only material; true when it needs KHR_materials_emissive_strength.
fn material(src: &kiln_scene::Material, tangent_space: bool) -> (Value, bool) {
    let mut m = json!({
        "name": src.name,
        "pbrMetallicRoughness": {"baseColorFactor": src.base_color.to_array(), "metallicFactor": 0.0, "roughnessFactor": 1.0},
        "doubleSided": src.double_sided,
    });
    match src.alpha_mode {
        kiln_scene::AlphaMode::Opaque => {}
        kiln_scene::AlphaMode::Mask { cutoff } => {
            m["alphaMode"] = json!("MASK");
            m["alphaCutoff"] = json!(cutoff);
        }
        kiln_scene::AlphaMode::Blend => m["alphaMode"] = json!("BLEND"),
    }
    let peak = src.emissive.max_element();
    let mut strength = false;
    if peak > 0.0 {
        m["emissiveFactor"] = json!((src.emissive / peak.max(1.0)).to_array());
        if peak > 1.0 {
            m["extensions"] = json!({"KHR_materials_emissive_strength": {"emissiveStrength": peak}});
            strength = true;
        }
    }
    if tangent_space {
        m["normalTexture"] = json!({"index": 0});
    }
    (m, strength)
}
