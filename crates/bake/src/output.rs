//! Writing a bake: the output contract (docs/CONVENTIONS.md, "Bake output").
//!
//! `DIR/lightmap-<i>.exr` (RGBA f32: RGB = E/π, A = validity), a tone-mapped
//! `DIR/lightmap-<i>.png` preview, `DIR/<stem>.gltf` + `DIR/<stem>.bin` (the input
//! scene with `extras.kiln_lightmap` on every lightmapped node) and
//! `DIR/bake.json`. Files are written into a temporary sibling directory and
//! moved into place only when all of them succeeded; `bake.json` goes last, so a
//! directory with a `bake.json` is always a complete bake. Files in DIR that are
//! not outputs of a Kiln bake are never overwritten or deleted.

use crate::atlas::Placement;
use crate::{BakeError, LightmapBake};
use kiln_scene::{Scene, SourceFormat};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Version of the files' layout; bumped on incompatible changes.
pub const FORMAT_VERSION: u32 = 1;

fn out_err(path: &Path, e: impl std::fmt::Display) -> BakeError {
    BakeError::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// File name of atlas `i`'s EXR.
pub fn atlas_file(i: usize) -> String {
    format!("lightmap-{i}.exr")
}

/// Encode an RGBA f32 EXR (ZIP compressed) in memory.
pub fn exr_bytes(width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<Vec<u8>, String> {
    use exr::prelude::*;
    let w = width as usize;
    let channels = SpecificChannels::rgba(|p: Vec2<usize>| {
        let t = rgba[p.y() * w + p.x()];
        (t[0], t[1], t[2], t[3])
    });
    let image = Image::from_encoded_channels((w, height as usize), Encoding::SMALL_LOSSLESS, channels);
    let mut out = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut out).map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Write an RGBA f32 EXR (ZIP compressed).
pub fn write_exr(path: &Path, width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<(), BakeError> {
    let bytes = exr_bytes(width, height, rgba).map_err(|e| out_err(path, e))?;
    std::fs::write(path, bytes).map_err(|e| out_err(path, e))
}

/// sRGB preview of an atlas: exposure puts the 99th percentile of valid luminance
/// at 0.9; dilated texels are shown as they are (what bilinear filtering reads).
pub fn write_preview_png(path: &Path, width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<(), BakeError> {
    let mut lum: Vec<f32> = rgba
        .iter()
        .filter(|t| t[3] > 0.0)
        .map(|t| crate::lights::luminance(glam::Vec3::new(t[0], t[1], t[2])))
        .collect();
    lum.sort_by(f32::total_cmp);
    let p99 = lum.get((lum.len() as f64 * 0.99) as usize).copied().unwrap_or(1.0);
    let exposure = if p99 > 0.0 { 0.9 / p99 } else { 1.0 };
    let mut buf = Vec::with_capacity(rgba.len() * 3);
    for t in rgba {
        for c in &t[..3] {
            buf.push((kiln_scene::texture::linear_to_srgb(c * exposure) * 255.0).round() as u8);
        }
    }
    let img = image::RgbImage::from_raw(width, height, buf).ok_or_else(|| out_err(path, "bad image size"))?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| out_err(path, e))
}

/// A picture of an atlas's layout: each chart in its own colour, gutters dark.
pub fn atlas_picture_png(width: u32, height: u32, charts: &[u32]) -> Result<Vec<u8>, String> {
    let colour = |c: u32| -> [u8; 3] {
        if c == u32::MAX {
            return [24, 24, 28];
        }
        // Golden-angle hues, bright and saturated, so neighbours differ.
        let h = (c as f32 * 0.618_034).fract() * 6.0;
        let x = 1.0 - ((h % 2.0) - 1.0).abs();
        let (r, g, b) = match h as u32 {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        [
            (60.0 + 195.0 * r) as u8,
            (60.0 + 195.0 * g) as u8,
            (60.0 + 195.0 * b) as u8,
        ]
    };
    let data: Vec<u8> = charts.iter().flat_map(|&c| colour(c)).collect();
    let img = image::RgbImage::from_raw(width, height, data).ok_or("bad size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Scene file stem used for the output glTF.
fn stem(scene: &Scene) -> String {
    scene
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}

/// The input glTF with every buffer merged into `<stem>.bin`, external images
/// embedded, and light-map references on nodes. Returns (json, bin).
/// Per node: its `kiln_lightmap` extras; and the root's `kiln_lightmaps`.
fn lightmap_refs(
    scene: &Scene,
    placements: &[Placement],
    sizes: &[(u32, u32)],
) -> (std::collections::HashMap<usize, Value>, Value) {
    let nodes = placements
        .iter()
        .map(|p| {
            let lm = json!({"atlas": p.atlas, "scale_offset": p.scale_offset, "uri": atlas_file(p.atlas as usize)});
            (scene.instances[p.instance as usize].node, lm)
        })
        .collect();
    let atlases: Vec<Value> = sizes
        .iter()
        .enumerate()
        .map(|(i, (w, h))| json!({"uri": atlas_file(i), "width": w, "height": h}))
        .collect();
    let root = json!({
        "format": FORMAT_VERSION,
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
    while bin.len() % 4 != 0 {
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

/// Copies of the elements `xref` picks from accessor `ai` (raw bytes, any type).
fn gather(root: &Value, bin: &[u8], ai: usize, xref: &[u32]) -> Result<(Value, Vec<Vec<u8>>, usize), String> {
    let a = &root["accessors"][ai];
    if a.get("sparse").is_some() {
        return Err(format!(
            "accessor {ai} is sparse; sparse attributes on meshes that need generated light-map UVs are not supported"
        ));
    }
    let (size, comps) = element_layout(a).ok_or_else(|| format!("accessor {ai} has an unknown type"))?;
    let elem = size * comps;
    let (base, stride) = match a["bufferView"].as_u64() {
        Some(v) => {
            let view = &root["bufferViews"][v as usize];
            let base =
                view["byteOffset"].as_u64().unwrap_or(0) as usize + a["byteOffset"].as_u64().unwrap_or(0) as usize;
            (Some(base), view["byteStride"].as_u64().map_or(elem, |s| s as usize))
        }
        None => (None, elem),
    };
    let mut out = Vec::with_capacity(xref.len());
    for &x in xref {
        out.push(match base {
            None => vec![0u8; elem],
            Some(b) => {
                let o = b + x as usize * stride;
                bin.get(o..o + elem)
                    .ok_or_else(|| format!("accessor {ai} lies outside its buffer"))?
                    .to_vec()
            }
        });
    }
    let mut template = json!({"componentType": a["componentType"], "type": a["type"]});
    if a["normalized"].as_bool() == Some(true) {
        template["normalized"] = json!(true);
    }
    Ok((template, out, elem))
}

/// Rewrite each generated primitive: every attribute (and morph target) re-indexed
/// through `xref`, the generated TEXCOORD_1, and a triangle-list index buffer.
fn rewrite_generated(
    scene: &Scene,
    root: &mut Value,
    bin: &mut Vec<u8>,
    g: &crate::unwrap::Generated,
) -> Result<(), BakeError> {
    for key in ["bufferViews", "accessors"] {
        if root.get(key).is_none() {
            root[key] = json!([]);
        }
    }
    for ((m, pi), gp) in &g.primitives {
        let bad = |msg: String| out_err(&scene.path, format!("mesh {m}, primitive {pi}: {msg}"));
        let prim = root["meshes"][*m]["primitives"][*pi].clone();
        let remap_set = |set: &Value, root: &mut Value, bin: &mut Vec<u8>| -> Result<Value, BakeError> {
            let mut out = serde_json::Map::new();
            for (name, acc) in set.as_object().into_iter().flatten() {
                let ai = acc
                    .as_u64()
                    .ok_or_else(|| bad(format!("attribute {name} is not an accessor index")))?
                    as usize;
                let (mut template, elements, elem) =
                    gather(root, bin, ai, &gp.xref).map_err(|e| bad(format!("{name}: {e}")))?;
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
        };
        let mut new_prim = prim.clone();
        let mut attributes = remap_set(&prim["attributes"], root, bin)?;
        let uv: Vec<Vec<u8>> = gp
            .uv1
            .iter()
            .map(|u| [u.x.to_le_bytes(), u.y.to_le_bytes()].concat())
            .collect();
        let refs: Vec<&[u8]> = uv.iter().map(Vec::as_slice).collect();
        let uv1 = push_accessor(
            root,
            bin,
            json!({"componentType": 5126, "type": "VEC2"}),
            &refs,
            8,
            34962,
        );
        attributes["TEXCOORD_1"] = json!(uv1);
        if attributes.get("TEXCOORD_0").is_none() {
            // Texture-coordinate sets must be continuous from 0 (glTF §3.7.2.1).
            attributes["TEXCOORD_0"] = json!(uv1);
        }
        new_prim["attributes"] = attributes;
        if let Some(targets) = prim["targets"].as_array() {
            let mut nt = Vec::new();
            for t in targets {
                nt.push(remap_set(t, root, bin)?);
            }
            new_prim["targets"] = json!(nt);
        }
        let idx: Vec<[u8; 4]> = gp.triangles.iter().flatten().map(|i| i.to_le_bytes()).collect();
        let refs: Vec<&[u8]> = idx.iter().map(|b| b.as_slice()).collect();
        new_prim["indices"] = json!(push_accessor(
            root,
            bin,
            json!({"componentType": 5125, "type": "SCALAR"}),
            &refs,
            4,
            34963
        ));
        new_prim["mode"] = json!(4);
        root["meshes"][*m]["primitives"][*pi] = new_prim;
    }
    Ok(())
}

/// The output glTF as (JSON bytes, buffer).
fn lightmapped_gltf(
    scene: &Scene,
    bin_stem: &str,
    placements: &[Placement],
    sizes: &[(u32, u32)],
    generated: Option<&crate::unwrap::Generated>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<u8>, Vec<u8>), BakeError> {
    let (node_refs, root_refs) = lightmap_refs(scene, placements, sizes);
    if scene.format == SourceFormat::Obj {
        // Not glTF to begin with: write the (generated) scene afresh.
        let s = generated.map_or(scene, |g| &g.scene);
        if !s.textures.is_empty() {
            warnings.push(
                "OBJ textures (map_Kd) are not carried into the output glTF; its materials keep their factors".into(),
            );
        }
        let extras = crate::gltf_write::Extras {
            node_extras: node_refs
                .into_iter()
                .map(|(n, lm)| (n, json!({"kiln_lightmap": lm})))
                .collect(),
            root_extras: Some(json!({"kiln_lightmaps": root_refs})),
            ..Default::default()
        };
        return crate::gltf_write::scene_gltf(s, &extras, &format!("{bin_stem}.bin"));
    }

    let (mut root, buffers) = kiln_scene::read_gltf_raw(&scene.path)?;
    let base_dir = scene.path.parent().unwrap_or(Path::new("."));
    let mut bin: Vec<u8> = Vec::new();
    let pad = |bin: &mut Vec<u8>| {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
    };
    let mut base = Vec::new();
    for b in &buffers {
        base.push(bin.len());
        bin.extend_from_slice(b);
        pad(&mut bin);
    }
    if let Some(views) = root.get_mut("bufferViews").and_then(Value::as_array_mut) {
        for v in views {
            let old = v.get("buffer").and_then(Value::as_u64).unwrap_or(0) as usize;
            let off = v.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
            v["buffer"] = json!(0);
            v["byteOffset"] = json!(base.get(old).copied().unwrap_or(0) + off);
        }
    }
    // Embed external images so the output directory is self-contained. Their new
    // bufferViews go after the existing ones.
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
                    pad(&mut bin);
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
        .ok_or_else(|| out_err(&scene.path, "bufferViews is not an array"))?
        .extend(new_views);
    if let Some(g) = generated {
        rewrite_generated(scene, &mut root, &mut bin, g)?;
    }
    root["buffers"] = json!([{"byteLength": bin.len(), "uri": format!("{bin_stem}.bin")}]);

    // Light-map references: per node, and the atlas list at the root.
    let nodes = root
        .get_mut("nodes")
        .and_then(Value::as_array_mut)
        .ok_or_else(|| out_err(&scene.path, "no nodes"))?;
    // Tidy what the validator rejects and Kiln would pass through: empty `children` arrays.
    for n in nodes.iter_mut().filter_map(Value::as_object_mut) {
        if n.get("children").and_then(Value::as_array).is_some_and(Vec::is_empty) {
            n.remove("children");
        }
    }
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
    let obj = root.as_object_mut().expect("glTF root is an object");
    let extras = obj.entry("extras").or_insert_with(|| json!({}));
    if extras.is_object() {
        extras["kiln_lightmaps"] = root_refs;
    }
    let text = serde_json::to_vec_pretty(&root).map_err(|e| out_err(&scene.path, e))?;
    Ok((text, bin))
}

/// BLAKE3 of a file's bytes, hex (None when it cannot be read).
pub fn hash_file(p: &Path) -> Option<String> {
    let bytes = std::fs::read(p).ok()?;
    Some(blake3::hash(&bytes).to_hex().to_string())
}

fn bake_json(scene: &Scene, bake: &LightmapBake, write_s: f64, warnings: &[String]) -> Value {
    let mut inputs: Vec<Value> = scene
        .files
        .iter()
        .map(|p| json!({"path": p.to_string_lossy(), "blake3": hash_file(p)}))
        .collect();
    if let Some(p) = &bake.settings.sky_map {
        inputs.push(json!({"path": p.to_string_lossy(), "blake3": hash_file(p)}));
    }
    let atlases: Vec<Value> = bake
        .atlases
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let mut v = serde_json::to_value(&a.stats).expect("stats serialise");
            v["file"] = json!(atlas_file(i));
            v["width"] = json!(a.width);
            v["height"] = json!(a.height);
            v
        })
        .collect();
    let instances: Vec<Value> = bake
        .placements
        .iter()
        .map(|p| {
            let inst = &scene.instances[p.instance as usize];
            json!({"node": inst.node, "name": inst.name, "atlas": p.atlas, "scale_offset": p.scale_offset})
        })
        .collect();
    let mut timings = serde_json::to_value(&bake.timings).expect("timings serialise");
    timings["write"] = json!(write_s);
    json!({
        "kiln_version": env!("CARGO_PKG_VERSION"),
        "format": FORMAT_VERSION,
        "kind": "lightmap",
        "scene": scene.path.to_string_lossy(),
        "settings": bake.settings,
        "inputs": inputs,
        "atlases": atlases,
        "instances": instances,
        "stats": bake.stats,
        "layout": bake.layout,
        "skipped": bake.skipped,
        "error": {"estimated_rel_rmse": bake.estimated_rel_rmse},
        "timings_s": timings,
        "warnings": warnings,
    })
}

/// What [`write`] produced.
#[derive(Debug, Clone)]
pub struct Written {
    pub dir: PathBuf,
    pub files: Vec<String>,
    pub warnings: Vec<String>,
}

/// Write all outputs of `bake` into `dir` atomically (see module docs).
pub fn write(scene: &Scene, bake: &LightmapBake, dir: &Path) -> Result<Written, BakeError> {
    let start = std::time::Instant::now();
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if dir.exists() && !dir.is_dir() {
        return Err(out_err(dir, "exists and is not a directory"));
    }
    std::fs::create_dir_all(&parent).map_err(|e| out_err(&parent, e))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = parent.join(format!(".{name}.kiln-tmp-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| out_err(&tmp, e))?;
    }
    std::fs::create_dir(&tmp).map_err(|e| out_err(&tmp, e))?;
    let result = write_into(scene, bake, &tmp, start).and_then(|w| commit(&tmp, dir, w));
    if tmp.exists() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

fn write_into(scene: &Scene, bake: &LightmapBake, tmp: &Path, start: std::time::Instant) -> Result<Written, BakeError> {
    let mut files = Vec::new();
    let mut warnings = bake.warnings.clone();
    for (i, a) in bake.atlases.iter().enumerate() {
        if a.rgba.iter().any(|t| t.iter().any(|v| !v.is_finite())) {
            return Err(out_err(&tmp.join(atlas_file(i)), "internal error: non-finite texel"));
        }
        write_exr(&tmp.join(atlas_file(i)), a.width, a.height, &a.rgba)?;
        files.push(atlas_file(i));
        let png = format!("lightmap-{i}.png");
        write_preview_png(&tmp.join(&png), a.width, a.height, &a.rgba)?;
        files.push(png);
        if bake.settings.atlas_picture {
            let pic = format!("atlas-{i}.png");
            let bytes = atlas_picture_png(a.width, a.height, &a.charts).map_err(|e| out_err(&tmp.join(&pic), e))?;
            std::fs::write(tmp.join(&pic), bytes).map_err(|e| out_err(&tmp.join(&pic), e))?;
            files.push(pic);
        }
    }
    let sizes: Vec<(u32, u32)> = bake.atlases.iter().map(|a| (a.width, a.height)).collect();
    let (text, bin) = lightmapped_gltf(
        scene,
        &stem(scene),
        &bake.placements,
        &sizes,
        bake.generated.as_ref(),
        &mut warnings,
    )?;
    let stem = stem(scene);
    let (gname, bname) = (format!("{stem}.gltf"), format!("{stem}.bin"));
    std::fs::write(tmp.join(&gname), text).map_err(|e| out_err(&tmp.join(&gname), e))?;
    std::fs::write(tmp.join(&bname), bin).map_err(|e| out_err(&tmp.join(&bname), e))?;
    files.push(gname);
    files.push(bname);
    let mut manifest = bake_json(scene, bake, start.elapsed().as_secs_f64(), &warnings);
    let mut listed = files.clone();
    listed.push("bake.json".into());
    manifest["files"] = json!(listed);
    // Hashes of every output but bake.json itself, for `kiln check`.
    let mut hashes = serde_json::Map::new();
    for f in &files {
        hashes.insert(f.clone(), json!(hash_file(&tmp.join(f))));
    }
    manifest["file_hashes"] = Value::Object(hashes);
    let text = serde_json::to_vec_pretty(&manifest).map_err(|e| out_err(&tmp.join("bake.json"), e))?;
    std::fs::write(tmp.join("bake.json"), text).map_err(|e| out_err(&tmp.join("bake.json"), e))?;
    files.push("bake.json".into());
    Ok(Written {
        dir: tmp.to_path_buf(),
        files,
        warnings,
    })
}

/// Files a previous Kiln bake in `dir` wrote, from its bake.json.
fn previous_outputs(dir: &Path) -> Option<Vec<String>> {
    let text = std::fs::read(dir.join("bake.json")).ok()?;
    let v: Value = serde_json::from_slice(&text).ok()?;
    Some(
        v["files"]
            .as_array()?
            .iter()
            .filter_map(|f| f.as_str().map(str::to_string))
            .collect(),
    )
}

fn commit(tmp: &Path, dir: &Path, mut w: Written) -> Result<Written, BakeError> {
    if !dir.exists() {
        std::fs::rename(tmp, dir).map_err(|e| out_err(dir, e))?;
        w.dir = dir.to_path_buf();
        return Ok(w);
    }
    let previous = previous_outputs(dir).unwrap_or_default();
    // Refuse before touching anything if a user file would be overwritten.
    for f in &w.files {
        if dir.join(f).exists() && !previous.contains(f) {
            return Err(out_err(
                &dir.join(f),
                "exists and is not an output of an earlier Kiln bake; refusing to overwrite",
            ));
        }
    }
    // The old manifest goes first so that a half-replaced directory never claims to be complete.
    if dir.join("bake.json").exists() {
        std::fs::remove_file(dir.join("bake.json")).map_err(|e| out_err(&dir.join("bake.json"), e))?;
    }
    for f in w.files.iter().filter(|f| *f != "bake.json") {
        std::fs::rename(tmp.join(f), dir.join(f)).map_err(|e| out_err(&dir.join(f), e))?;
    }
    for old in previous.iter().filter(|f| !w.files.contains(f)) {
        let _ = std::fs::remove_file(dir.join(old));
    }
    std::fs::rename(tmp.join("bake.json"), dir.join("bake.json")).map_err(|e| out_err(&dir.join("bake.json"), e))?;
    w.dir = dir.to_path_buf();
    Ok(w)
}

/// `kiln unwrap`: write `scene` with its generated TEXCOORD_1 and light-map
/// references (no bake) to `gltf` (+ `.bin`), and a picture of each atlas's
/// charts as `<stem>.atlas-<i>.png` beside it, all or nothing.
pub fn write_unwrapped(scene: &Scene, plan: &crate::Plan, gltf: &Path) -> Result<Vec<PathBuf>, BakeError> {
    let sizes: Vec<(u32, u32)> = plan.rasters.iter().map(|r| (r.width, r.height)).collect();
    let mut warnings = Vec::new();
    let stem = gltf
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let (text, bin) = lightmapped_gltf(
        scene,
        &stem,
        &plan.placements,
        &sizes,
        plan.generated.as_ref(),
        &mut warnings,
    )?;
    let mut files = vec![
        (gltf.to_path_buf(), text),
        (gltf.with_file_name(format!("{stem}.bin")), bin),
    ];
    for (i, r) in plan.rasters.iter().enumerate() {
        let charts: Vec<u32> = r.texels.iter().map(|t| t.map_or(u32::MAX, |t| t.chart)).collect();
        let p = gltf.with_file_name(format!("{stem}.atlas-{i}.png"));
        let bytes = atlas_picture_png(r.width, r.height, &charts).map_err(|e| out_err(&p, e))?;
        files.push((p, bytes));
    }
    crate::normal::encode::write_all_or_nothing(&files)?;
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

/// True when `dir` holds a complete Kiln bake of exactly this scene (every input
/// file's BLAKE3 unchanged), these settings and this Kiln version, with all its
/// files present: re-baking would reproduce it bit for bit, so it can be skipped.
pub fn up_to_date(scene: &Scene, settings: &crate::LightmapSettings, dir: &Path) -> bool {
    let Ok(text) = std::fs::read(dir.join("bake.json")) else {
        return false;
    };
    let Ok(m) = serde_json::from_slice::<Value>(&text) else {
        return false;
    };
    if m["format"] != json!(FORMAT_VERSION)
        || m["kiln_version"] != json!(env!("CARGO_PKG_VERSION"))
        || m["scene"] != json!(scene.path.to_string_lossy())
        || serde_json::to_value(settings).ok().as_ref() != Some(&m["settings"])
    {
        return false;
    }
    let mut expected: Vec<&Path> = scene.files.iter().map(PathBuf::as_path).collect();
    expected.extend(settings.sky_map.as_deref());
    let Some(inputs) = m["inputs"].as_array() else {
        return false;
    };
    if inputs.len() != expected.len() {
        return false;
    }
    let inputs_match = expected.iter().zip(inputs).all(|(p, i)| {
        i["path"] == json!(p.to_string_lossy())
            && i["blake3"].as_str().is_some_and(|h| hash_file(p).as_deref() == Some(h))
    });
    let files_present = m["files"]
        .as_array()
        .is_some_and(|f| f.iter().all(|f| f.as_str().is_some_and(|f| dir.join(f).is_file())));
    inputs_match && files_present
}

/// The record of a file-output bake (normal maps): kind, Kiln version, settings,
/// BLAKE3 of every input, and of every output written (`files`, with their bytes).
pub fn manifest_json(kind: &str, settings: &Value, inputs: &[PathBuf], files: &[(PathBuf, Vec<u8>)]) -> Value {
    json!({
        "kiln_version": env!("CARGO_PKG_VERSION"),
        "format": FORMAT_VERSION,
        "kind": kind,
        "settings": settings,
        "inputs": inputs
            .iter()
            .map(|p| json!({"path": p.to_string_lossy(), "blake3": hash_file(p)}))
            .collect::<Vec<_>>(),
        "outputs": files
            .iter()
            .map(|(p, bytes)| json!({"path": p.to_string_lossy(), "blake3": blake3::hash(bytes).to_hex().to_string()}))
            .collect::<Vec<_>>(),
    })
}

/// True when `manifest` (written by [`manifest_json`]) records this kind, Kiln
/// version, settings and these inputs with unchanged hashes, and every output it
/// lists is still there, byte for byte.
pub fn manifest_current(manifest: &Path, kind: &str, settings: &Value, inputs: &[PathBuf]) -> bool {
    let Some(m) = std::fs::read(manifest)
        .ok()
        .and_then(|t| serde_json::from_slice::<Value>(&t).ok())
    else {
        return false;
    };
    let same = |list: &Value, expected: &mut dyn Iterator<Item = (String, Option<String>)>| {
        let Some(list) = list.as_array() else {
            return false;
        };
        let got: Vec<(String, Option<String>)> = expected.collect();
        list.len() == got.len()
            && list
                .iter()
                .zip(&got)
                .all(|(r, (p, h))| r["path"] == json!(p) && h.is_some() && r["blake3"].as_str() == h.as_deref())
    };
    m["kind"] == json!(kind)
        && m["format"] == json!(FORMAT_VERSION)
        && m["kiln_version"] == json!(env!("CARGO_PKG_VERSION"))
        && m["settings"] == *settings
        && same(
            &m["inputs"],
            &mut inputs.iter().map(|p| (p.to_string_lossy().into_owned(), hash_file(p))),
        )
        && same(
            &m["outputs"],
            &mut m["outputs"].as_array().into_iter().flatten().map(|o| {
                let p = o["path"].as_str().unwrap_or_default().to_string();
                let h = hash_file(Path::new(&p));
                (p, h)
            }),
        )
}
