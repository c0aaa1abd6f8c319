//! glTF 2.0 import (`.gltf` with external or data-URI buffers, and `.glb`).

use crate::{
    AlphaMode, BakeFlags, Camera, Instance, Light, LightKind, LightMode, Location, Material, Mesh, Primitive, Scene,
    SceneError, SourceFormat, Texture, TextureRef, Wrap, check_finite,
};
use base64::Engine as _;
use glam::{DMat4, DQuat, DVec3, Vec2, Vec3, Vec4};
use gltf::mesh::Mode;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub(crate) fn load(path: &Path) -> Result<Scene, SceneError> {
    let bytes = std::fs::read(path).map_err(|error| SceneError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let malformed = |e: gltf::Error| SceneError::Gltf {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    precheck(path, &bytes)?;
    // gltf's own validation and readers still have panicking corners beyond what
    // `precheck` and the accessor checks below rule out: those become errors
    // naming the file instead of a backtrace.
    let gltf = crate::isolate(|| gltf::Gltf::from_slice(&bytes))
        .map_err(|why| SceneError::Gltf {
            path: path.to_path_buf(),
            message: format!("malformed input: the glTF library failed reading it ({why})"),
        })?
        .map_err(malformed)?;
    let format = if bytes.starts_with(b"glTF") {
        SourceFormat::Glb
    } else {
        SourceFormat::Gltf
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let doc = gltf.document;

    let mut files = vec![crate::SourceFile::of(path, &bytes)];
    let buffers = read_buffers(path, &doc, base, gltf.blob, &mut files)?;

    let mut importer = Importer {
        path,
        base,
        buffers: &buffers,
        textures: Vec::new(),
        cache: HashMap::new(),
        files,
        warnings: Vec::new(),
    };
    let materials = doc
        .materials()
        .map(|m| importer.material(&m))
        .collect::<Result<Vec<_>, _>>()?;
    let mut meshes = Vec::new();
    for mesh in doc.meshes() {
        meshes.push(importer.mesh(&mesh)?);
    }

    let placed = walk(&doc, path, &mut importer.warnings)?;
    let Importer {
        textures,
        files,
        warnings,
        ..
    } = importer;
    Ok(Scene {
        path: path.to_path_buf(),
        format,
        meshes,
        instances: placed.instances,
        materials,
        textures,
        lights: placed.lights,
        cameras: placed.cameras,
        reflection_probes: placed.probes,
        light_probes: placed.light_probes,
        files,
        warnings,
    })
}

/// What the node hierarchy places in the world.
struct Placed {
    instances: Vec<Instance>,
    lights: Vec<Light>,
    cameras: Vec<Camera>,
    probes: Vec<crate::ReflectionProbeNode>,
    light_probes: Vec<crate::LightProbeNode>,
}

/// The root nodes: the default scene's (or the first scene's), else every node
/// that is nobody's child. glTF 2.0 §3.5.3 requires the hierarchy to be disjoint
/// strict trees and a scene to list root nodes: a node with two parents (or
/// listed twice by one), or a scene naming a child or a node twice, is an error,
/// so every node is placed at most once and instances never outnumber nodes
/// (a chain of nodes each listing the next twice would otherwise place 2^depth).
fn roots<'a>(doc: &'a gltf::Document, path: &Path) -> Result<Vec<gltf::Node<'a>>, SceneError> {
    let bad = |message: String| SceneError::Gltf {
        path: path.to_path_buf(),
        message,
    };
    let label = |n: &gltf::Node| format!("node {} '{}'", n.index(), n.name().unwrap_or(""));
    let mut parent: Vec<Option<usize>> = vec![None; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            if let Some(p) = parent[c.index()] {
                let twice = if p == n.index() {
                    format!("is listed twice as a child of node {p}")
                } else {
                    format!("is a child of node {p} and of node {}", n.index())
                };
                return Err(bad(format!(
                    "{} {twice}: glTF 2.0 §3.5.3 requires each node to have at most one parent",
                    label(&c)
                )));
            }
            parent[c.index()] = Some(n.index());
        }
    }
    let Some(scene) = doc.default_scene().or_else(|| doc.scenes().next()) else {
        return Ok(doc.nodes().filter(|n| parent[n.index()].is_none()).collect());
    };
    let mut listed = vec![false; parent.len()];
    let mut roots = Vec::new();
    for n in scene.nodes() {
        if let Some(p) = parent[n.index()] {
            return Err(bad(format!(
                "scene {} lists {}, a child of node {p}: a scene's nodes must be root nodes (glTF 2.0 §3.5.2)",
                scene.index(),
                label(&n)
            )));
        }
        if std::mem::replace(&mut listed[n.index()], true) {
            return Err(bad(format!("scene {} lists {} twice", scene.index(), label(&n))));
        }
        roots.push(n);
    }
    Ok(roots)
}

/// Walk the hierarchy from the roots, accumulating transforms in f64 so that
/// scenes far from the origin keep their precision.
fn walk(doc: &gltf::Document, path: &Path, warnings: &mut Vec<String>) -> Result<Placed, SceneError> {
    let mut placed = Placed {
        instances: Vec::new(),
        lights: Vec::new(),
        cameras: Vec::new(),
        probes: Vec::new(),
        light_probes: Vec::new(),
    };
    let mut stack: Vec<(gltf::Node, DMat4, usize)> = roots(doc, path)?
        .into_iter()
        .rev()
        .map(|n| (n, DMat4::IDENTITY, 0))
        .collect();
    while let Some((node, parent, depth)) = stack.pop() {
        if depth > 256 {
            return Err(SceneError::Gltf {
                path: path.to_path_buf(),
                message: "node hierarchy deeper than 256 (a cycle?)".into(),
            });
        }
        let local = node_matrix(&node);
        if !local.is_finite() {
            return Err(SceneError::Gltf {
                path: path.to_path_buf(),
                message: format!(
                    "node {} '{}': transform has NaN or Inf",
                    node.index(),
                    node.name().unwrap_or("")
                ),
            });
        }
        let world = parent * local;
        place(&node, world, path, warnings, &mut placed)?;
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, world, depth + 1));
        }
    }
    Ok(placed)
}

/// The mesh instance, light and camera a node with transform `world` places.
fn place(
    node: &gltf::Node,
    world: DMat4,
    path: &Path,
    warnings: &mut Vec<String>,
    out: &mut Placed,
) -> Result<(), SceneError> {
    let name = node
        .name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("node{}", node.index()));
    if let Some(mesh) = node.mesh() {
        out.instances.push(Instance {
            node: node.index(),
            name: name.clone(),
            mesh: mesh.index(),
            world,
            flags: bake_flags(path, node, warnings)?,
        });
    }
    if let Some(light) = node.light() {
        let mut l = light_from(&light, &name, world, path)?;
        l.mode = light_mode(path, node)?;
        l.node = Some(node.index());
        out.lights.push(l);
    }
    match probe_node(path, node, &name, world)? {
        Some(ProbeNode::Reflection(p)) => out.probes.push(p),
        Some(ProbeNode::Light(p)) => out.light_probes.push(p),
        None => {}
    }
    if let Some(cam) = node.camera()
        && let gltf::camera::Projection::Perspective(p) = cam.projection()
    {
        out.cameras.push(Camera {
            name,
            yfov: p.yfov(),
            znear: p.znear(),
            zfar: p.zfar(),
            world,
        });
    }
    Ok(())
}

/// Every buffer's bytes, as `gltf::import_buffers` resolves them (the GLB's BIN
/// chunk, a base64 data URI, or a file relative to the glTF), each at least its
/// declared `byteLength` and zero-padded to a multiple of 4; files read are
/// recorded with the hash of the bytes read, so the bake's record is of what it
/// baked even if a file changes meanwhile.
fn read_buffers(
    path: &Path,
    doc: &gltf::Document,
    base: &Path,
    mut blob: Option<Vec<u8>>,
    files: &mut Vec<crate::SourceFile>,
) -> Result<Vec<gltf::buffer::Data>, SceneError> {
    let bad = |i: usize, message: String| SceneError::Gltf {
        path: path.to_path_buf(),
        message: format!("buffer {i}: {message}"),
    };
    let mut out = Vec::new();
    for buffer in doc.buffers() {
        let i = buffer.index();
        let mut data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| bad(i, "no GLB binary chunk to read".into()))?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let b64 = rest
                        .split_once(";base64,")
                        .map(|(_, d)| d)
                        .ok_or_else(|| bad(i, "data URI is not base64".into()))?;
                    base64::engine::general_purpose::STANDARD
                        .decode(b64)
                        .map_err(|e| bad(i, format!("bad data URI: {e}")))?
                } else {
                    let rel = uri.strip_prefix("file://").unwrap_or(uri);
                    if rel.contains("://") {
                        return Err(bad(i, format!("unsupported URI scheme in {uri:?}")));
                    }
                    let p = base.join(uri_to_path(rel));
                    let (bytes, source) =
                        crate::SourceFile::read(&p).map_err(|e| bad(i, format!("cannot read {}: {e}", p.display())))?;
                    files.push(source);
                    bytes
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(bad(
                i,
                format!("holds {} bytes, its byteLength says {}", data.len(), buffer.length()),
            ));
        }
        while data.len() % 4 != 0 {
            data.push(0);
        }
        out.push(gltf::buffer::Data(data));
    }
    Ok(out)
}

fn uri_to_path(uri: &str) -> PathBuf {
    // Relative URIs may be percent-encoded (spaces as %20).
    let mut out = Vec::with_capacity(uri.len());
    let b = uri.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Some(v) = std::str::from_utf8(&b[i + 1..i + 3])
                .ok()
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    PathBuf::from(String::from_utf8_lossy(&out).into_owned())
}

fn node_matrix(node: &gltf::Node) -> DMat4 {
    match node.transform() {
        gltf::scene::Transform::Matrix { matrix } => DMat4::from_cols_array_2d(&matrix.map(|c| c.map(f64::from))),
        gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => {
            let q = DQuat::from_array(rotation.map(f64::from));
            let q = if q.length_squared() > 0.0 {
                q.normalize()
            } else {
                DQuat::IDENTITY
            };
            DMat4::from_scale_rotation_translation(
                DVec3::from_array(scale.map(f64::from)),
                q,
                DVec3::from_array(translation.map(f64::from)),
            )
        }
    }
}

/// A KHR_lights_punctual light placed at `world`. A colour, intensity, range
/// or cone angle that does not fit an f32 is an error naming the light (an
/// infinite intensity would otherwise be dropped as if it were 0).
fn light_from(
    light: &gltf::khr_lights_punctual::Light,
    name: &str,
    world: DMat4,
    path: &Path,
) -> Result<Light, SceneError> {
    use gltf::khr_lights_punctual::Kind;
    let cones = match light.kind() {
        Kind::Spot {
            inner_cone_angle,
            outer_cone_angle,
        } => vec![inner_cone_angle, outer_cone_angle],
        _ => Vec::new(),
    };
    let fields: [(&str, &[f32]); 4] = [
        ("color", &light.color()),
        ("intensity", &[light.intensity()]),
        ("range", &[light.range().unwrap_or(0.0)]),
        ("spot cone angles", &cones),
    ];
    if let Some((field, _)) = fields.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
        return Err(SceneError::Gltf {
            path: path.to_path_buf(),
            message: format!(
                "light {} '{}': {field} is not a finite 32-bit float",
                light.index(),
                light.name().unwrap_or(name)
            ),
        });
    }
    let kind = match light.kind() {
        Kind::Point => LightKind::Point,
        Kind::Directional => LightKind::Directional,
        Kind::Spot {
            inner_cone_angle,
            outer_cone_angle,
        } => LightKind::Spot {
            inner_cone: inner_cone_angle,
            outer_cone: outer_cone_angle,
        },
    };
    let direction = world
        .transform_vector3(DVec3::NEG_Z)
        .try_normalize()
        .unwrap_or(DVec3::NEG_Z);
    Ok(Light {
        name: light.name().map(str::to_string).unwrap_or_else(|| name.to_string()),
        kind,
        color: Vec3::from_array(light.color()),
        intensity: light.intensity(),
        position: world.transform_point3(DVec3::ZERO),
        direction,
        range: light.range(),
        node: None,
        mode: LightMode::Baked,
    })
}

struct Importer<'a> {
    path: &'a Path,
    base: &'a Path,
    buffers: &'a [gltf::buffer::Data],
    textures: Vec<Texture>,
    cache: HashMap<(usize, bool), Option<usize>>,
    files: Vec<crate::SourceFile>,
    warnings: Vec<String>,
}

impl Importer<'_> {
    /// A material's factors as Kiln bakes them. A factor that does not fit an
    /// f32 (JSON allows 1e39) is an error naming the material, not a silent 0;
    /// negative colours are held at 0 and metallic and roughness to [0, 1].
    fn material(&mut self, m: &gltf::Material) -> Result<Material, SceneError> {
        let pbr = m.pbr_metallic_roughness();
        let name = m
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("material{}", m.index().unwrap_or(0)));
        // Each factor read once: checked here, then kept.
        let base = pbr.base_color_factor();
        let (factor, strength) = (m.emissive_factor(), m.emissive_strength().unwrap_or(1.0));
        let emissive = factor.map(|v| v * strength);
        let (metallic, roughness) = (pbr.metallic_factor(), pbr.roughness_factor());
        let normal = m.normal_texture();
        let normal_scale = normal.as_ref().map_or(1.0, |n| n.scale());
        let cutoff = m.alpha_cutoff().unwrap_or(0.5);
        let factors: [(&str, &[f32]); 7] = [
            ("pbrMetallicRoughness.baseColorFactor", &base),
            ("emissiveFactor", &factor),
            ("KHR_materials_emissive_strength.emissiveStrength", &[strength]),
            ("emissiveFactor × emissiveStrength", &emissive),
            (
                "pbrMetallicRoughness.metallicFactor and roughnessFactor",
                &[metallic, roughness],
            ),
            ("normalTexture.scale", &[normal_scale]),
            ("alphaCutoff", &[cutoff]),
        ];
        if let Some((field, _)) = factors.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
            return Err(SceneError::Gltf {
                path: self.path.to_path_buf(),
                message: format!(
                    "material {} '{name}': {field} is not a finite 32-bit float",
                    m.index().unwrap_or(0)
                ),
            });
        }
        // glTF gives baseColorFactor [0, 1] (§5.22); the bake holds albedo there.
        if base[..3].iter().any(|v| !(0.0..=1.0).contains(v)) {
            self.warnings.push(format!(
                "material '{name}': baseColorFactor {:?} lies outside glTF's [0, 1]; the bake holds its albedo to [0, 1]",
                &base[..3]
            ));
        }
        let base_color_texture = pbr.base_color_texture().and_then(|t| self.texture_ref(&name, &t, true));
        let emissive_texture = m.emissive_texture().and_then(|t| self.texture_ref(&name, &t, true));
        let normal_texture = normal.and_then(|n| self.texture_ref_of(&name, n.texture(), n.tex_coord(), false));
        let metallic_roughness_texture = pbr
            .metallic_roughness_texture()
            .and_then(|t| self.texture_ref(&name, &t, false));
        Ok(Material {
            name,
            base_color: Vec4::from_array(base.map(|v| v.max(0.0))),
            base_color_texture,
            emissive: Vec3::from_array(emissive.map(|v| v.max(0.0))),
            emissive_texture,
            normal_texture,
            normal_scale,
            double_sided: m.double_sided(),
            alpha_mode: match m.alpha_mode() {
                gltf::material::AlphaMode::Opaque => AlphaMode::Opaque,
                gltf::material::AlphaMode::Mask => AlphaMode::Mask { cutoff },
                gltf::material::AlphaMode::Blend => AlphaMode::Blend,
            },
            metallic: metallic.clamp(0.0, 1.0),
            roughness: roughness.clamp(0.0, 1.0),
            metallic_roughness_texture,
        })
    }

    fn texture_ref(&mut self, material: &str, info: &gltf::texture::Info, srgb: bool) -> Option<TextureRef> {
        self.texture_ref_of(material, info.texture(), info.tex_coord(), srgb)
    }

    fn texture_ref_of(&mut self, material: &str, tex: gltf::Texture, tex_coord: u32, srgb: bool) -> Option<TextureRef> {
        if tex_coord != 0 {
            self.warnings.push(format!(
                "material '{material}': texture reads TEXCOORD_{tex_coord}; Kiln samples material textures at TEXCOORD_0"
            ));
        }
        let image = tex.source();
        let key = (image.index(), srgb);
        if let Some(cached) = self.cache.get(&key) {
            return cached.map(|texture| TextureRef { texture, tex_coord });
        }
        let loaded = self.decode_image(&image, srgb);
        let index = match loaded {
            Ok(mut t) => {
                let sampler = tex.sampler();
                t.wrap_s = wrap(sampler.wrap_s());
                t.wrap_t = wrap(sampler.wrap_t());
                self.textures.push(t);
                Some(self.textures.len() - 1)
            }
            Err(msg) => {
                self.warnings.push(format!(
                    "material '{material}': image {}: {msg}; using the factor alone",
                    image.index()
                ));
                None
            }
        };
        self.cache.insert(key, index);
        index.map(|texture| TextureRef { texture, tex_coord })
    }

    fn decode_image(&mut self, image: &gltf::Image, srgb: bool) -> Result<Texture, String> {
        let name = image
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("image{}", image.index()));
        let bytes: Vec<u8> = match image.source() {
            gltf::image::Source::View { view, .. } => {
                let data = &self.buffers[view.buffer().index()];
                data.get(view.offset()..view.offset() + view.length())
                    .ok_or_else(|| "bufferView out of range of its buffer".to_string())?
                    .to_vec()
            }
            gltf::image::Source::Uri { uri, .. } => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let b64 = rest
                        .split_once(";base64,")
                        .map(|(_, d)| d)
                        .ok_or("data URI is not base64")?;
                    base64::engine::general_purpose::STANDARD
                        .decode(b64)
                        .map_err(|e| format!("bad data URI: {e}"))?
                } else {
                    let p = self.base.join(uri_to_path(uri));
                    let (bytes, source) =
                        crate::SourceFile::read(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
                    if !self.files.contains(&source) {
                        self.files.push(source);
                    }
                    bytes
                }
            }
        };
        Texture::decode(&name, &bytes, srgb)
    }

    fn mesh(&mut self, mesh: &gltf::Mesh) -> Result<Mesh, SceneError> {
        let name = mesh.name().map(str::to_string).unwrap_or_default();
        let mut primitives = Vec::new();
        for prim in mesh.primitives() {
            let at = Location {
                file: self.path.to_path_buf(),
                mesh: Some((mesh.index(), name.clone())),
                primitive: Some(prim.index()),
                accessor: None,
            };
            match prim.mode() {
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan => {}
                other => {
                    self.warnings
                        .push(format!("{at}: mode {other:?} has no surface to bake; skipped"));
                    // Keep an empty primitive (no triangles) so primitive indices stay the glTF's.
                    primitives.push(Primitive {
                        positions: Vec::new(),
                        normals: None,
                        uv0: None,
                        uv1: None,
                        tangents: None,
                        triangles: Vec::new(),
                        material: prim.material().index(),
                    });
                    continue;
                }
            }
            primitives.push(self.primitive(&prim, &at)?);
        }
        Ok(Mesh { name, primitives })
    }

    fn primitive(&mut self, prim: &gltf::Primitive, at: &Location) -> Result<Primitive, SceneError> {
        let buffers = self.buffers;
        let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let pos_acc = prim
            .get(&gltf::Semantic::Positions)
            .ok_or_else(|| SceneError::BadData {
                at: Box::new(at.clone()),
                problem: "primitive has no POSITION attribute".into(),
            })?;
        let pos_at = located(at, &pos_acc, "POSITION");
        check_layout(&pos_at, &pos_acc, "POSITION")?;
        let read = reader.read_positions().map(|i| i.collect());
        let positions: Vec<Vec3> = checked(&pos_at, read, Len::Count(pos_acc.count()))?
            .into_iter()
            .map(Vec3::from_array)
            .collect();
        let n = Len::Vertices(positions.len());
        let attr = |semantic: gltf::Semantic, name: &str| -> Result<Option<Location>, SceneError> {
            let Some(acc) = prim.get(&semantic) else {
                return Ok(None);
            };
            let l = located(at, &acc, name);
            check_layout(&l, &acc, name)?;
            Ok(Some(l))
        };
        let normals = match attr(gltf::Semantic::Normals, "NORMAL")? {
            None => None,
            Some(l) => Some(
                checked(&l, reader.read_normals().map(|i| i.collect()), n)?
                    .into_iter()
                    .map(Vec3::from_array)
                    .collect(),
            ),
        };
        let uv = |set: u32| -> Result<Option<Vec<Vec2>>, SceneError> {
            let Some(l) = attr(gltf::Semantic::TexCoords(set), &format!("TEXCOORD_{set}"))? else {
                return Ok(None);
            };
            let read = reader.read_tex_coords(set).map(|i| i.into_f32().collect());
            Ok(Some(checked(&l, read, n)?.into_iter().map(Vec2::from_array).collect()))
        };
        let (uv0, uv1) = (uv(0)?, uv(1)?);
        let tangents = match attr(gltf::Semantic::Tangents, "TANGENT")? {
            None => None,
            Some(l) => Some(
                checked(&l, reader.read_tangents().map(|i| i.collect()), n)?
                    .into_iter()
                    .map(Vec4::from_array)
                    .collect(),
            ),
        };
        let raw = indices(prim, &reader, at, positions.len())?;
        Ok(Primitive {
            positions,
            normals,
            uv0,
            uv1,
            tangents,
            triangles: assemble(prim.mode(), &raw),
            material: prim.material().index(),
        })
    }
}

/// What `gltf` assumes of the JSON before it checks it: every accessor a mesh
/// primitive names exists (gltf-json 1.4's validation indexes `accessors` with
/// the POSITION index unchecked). Unparsable JSON is left for gltf to report.
fn precheck(path: &Path, bytes: &[u8]) -> Result<(), SceneError> {
    let json = if bytes.starts_with(b"glTF") {
        match crate::io::glb_json(bytes) {
            Ok(j) => j,
            Err(_) => return Ok(()),
        }
    } else {
        std::borrow::Cow::Borrowed(bytes)
    };
    let Ok(root) = serde_json::from_slice::<serde_json::Value>(&json) else {
        return Ok(());
    };
    let accessors = root["accessors"].as_array().map_or(0, Vec::len);
    for (m, mesh) in root["meshes"].as_array().into_iter().flatten().enumerate() {
        for (p, prim) in mesh["primitives"].as_array().into_iter().flatten().enumerate() {
            let at = Location {
                file: path.to_path_buf(),
                mesh: Some((m, mesh["name"].as_str().unwrap_or_default().to_string())),
                primitive: Some(p),
                accessor: None,
            };
            let mut refs: Vec<(String, &serde_json::Value)> = Vec::new();
            for (name, v) in prim["attributes"].as_object().into_iter().flatten() {
                refs.push((name.clone(), v));
            }
            if let Some(v) = prim.get("indices") {
                refs.push(("indices".into(), v));
            }
            for (t, target) in prim["targets"].as_array().into_iter().flatten().enumerate() {
                for (name, v) in target.as_object().into_iter().flatten() {
                    refs.push((format!("morph target {t} {name}"), v));
                }
            }
            for (name, v) in refs {
                if v.as_u64().is_none_or(|i| i as usize >= accessors) {
                    return Err(SceneError::BadData {
                        at: Box::new(at),
                        problem: format!("{name} names accessor {v}, but the file has {accessors} accessors"),
                    });
                }
            }
        }
    }
    Ok(())
}

/// Most elements read from an accessor that has no bufferView (docs/CONVENTIONS.md,
/// "Input limits"): 2^24, 192 MiB of positions.
pub const MAX_UNBACKED_ELEMENTS: usize = 1 << 24;

/// The component types and element types glTF allows for `attr` (spec §3.7.2.1,
/// "Meshes"); gltf's readers assume them (and reach `unreachable!` otherwise).
fn check_layout(l: &Location, acc: &gltf::Accessor, attr: &str) -> Result<(), SceneError> {
    use gltf::accessor::{DataType as D, Dimensions as N};
    let (types, dims): (&[D], N) = match attr {
        "POSITION" | "NORMAL" => (&[D::F32], N::Vec3),
        "TANGENT" => (&[D::F32], N::Vec4),
        "indices" => (&[D::U8, D::U16, D::U32], N::Scalar),
        _ => (&[D::F32, D::U8, D::U16], N::Vec2), // TEXCOORD_n
    };
    // An accessor with a bufferView reads at most its view's bytes; one without
    // (all zeros, or sparse over zeros) has only its `count` to go by, so that
    // count is bounded before anything is allocated for it.
    if acc.view().is_none() && acc.count() > MAX_UNBACKED_ELEMENTS {
        return Err(SceneError::BadData {
            at: Box::new(l.clone()),
            problem: format!(
                "{} elements without a bufferView (zeros, or sparse over zeros); at most {MAX_UNBACKED_ELEMENTS} are read",
                acc.count()
            ),
        });
    }
    if !types.contains(&acc.data_type()) || acc.dimensions() != dims {
        return Err(SceneError::BadData {
            at: Box::new(l.clone()),
            problem: format!(
                "{:?} {:?} elements, but {attr} must be {dims:?} of {types:?} (glTF 2.0 §3.7.2.1)",
                acc.dimensions(),
                acc.data_type()
            ),
        });
    }
    Ok(())
}

/// `at`, narrowed to accessor `acc` feeding attribute `attr`.
fn located(at: &Location, acc: &gltf::Accessor, attr: &str) -> Location {
    let mut l = at.clone();
    l.accessor = Some((acc.index(), attr.to_string()));
    l
}

/// How many elements an attribute must have.
#[derive(Clone, Copy)]
enum Len {
    /// As many as its accessor declares (POSITION).
    Count(usize),
    /// As many as POSITION has (every other attribute).
    Vertices(usize),
}

/// An attribute as read (None: its data lies outside its buffer), checked for its
/// length and for NaN and Inf.
fn checked<const N: usize>(l: &Location, data: Option<Vec<[f32; N]>>, len: Len) -> Result<Vec<[f32; N]>, SceneError> {
    let bad = |problem: String| SceneError::BadData {
        at: Box::new(l.clone()),
        problem,
    };
    let v = data.ok_or_else(|| bad("accessor data lies outside its buffer".into()))?;
    match len {
        Len::Count(c) if v.len() != c => return Err(bad("accessor data lies outside its buffer".into())),
        Len::Vertices(n) if v.len() != n => return Err(bad(format!("{} elements, but POSITION has {n}", v.len()))),
        _ => {}
    }
    check_finite(v.iter().copied(), l)?;
    Ok(v)
}

/// The primitive's indices (0..n without an index accessor), each checked against
/// the vertex count `n`.
fn indices<'a, 's, F>(
    prim: &gltf::Primitive,
    reader: &gltf::mesh::Reader<'a, 's, F>,
    at: &Location,
    n: usize,
) -> Result<Vec<u32>, SceneError>
where
    F: Clone + Fn(gltf::Buffer<'a>) -> Option<&'s [u8]>,
{
    let Some(acc) = prim.indices() else {
        return Ok((0..n as u32).collect());
    };
    let l = located(at, &acc, "indices");
    check_layout(&l, &acc, "indices")?;
    let bad = |problem: String| SceneError::BadData {
        at: Box::new(l.clone()),
        problem,
    };
    let idx: Vec<u32> = reader
        .read_indices()
        .ok_or_else(|| bad("accessor data lies outside its buffer".into()))?
        .into_u32()
        .collect();
    if let Some((i, v)) = idx.iter().enumerate().find(|(_, v)| **v as usize >= n) {
        return Err(bad(format!(
            "index {v} at element {i} is out of range (vertex count {n})"
        )));
    }
    Ok(idx)
}

/// Triangle lists from glTF's three triangle modes (spec §3.7.2.1: strip winding alternates).
fn assemble(mode: Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (0..idx.len().saturating_sub(2))
            .map(|i| {
                if i % 2 == 0 {
                    [idx[i], idx[i + 1], idx[i + 2]]
                } else {
                    [idx[i + 1], idx[i], idx[i + 2]]
                }
            })
            .collect(),
        Mode::TriangleFan => (1..idx.len().saturating_sub(1))
            .map(|i| [idx[0], idx[i], idx[i + 1]])
            .collect(),
        _ => idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    }
}

fn wrap(w: gltf::texture::WrappingMode) -> Wrap {
    match w {
        gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
    }
}

/// An error in `what` (`extras.kiln`, `extras.kiln.mode`) of `node`, naming it.
fn extras_err(path: &Path, node: &gltf::Node, what: &str, message: String) -> SceneError {
    SceneError::Gltf {
        path: path.to_path_buf(),
        message: format!(
            "node {} '{}': {what}: {message}",
            node.index(),
            node.name().unwrap_or("")
        ),
    }
}

/// The bake mode of the light on `node`: its `extras.kiln.mode`, `baked` when
/// there is none.
fn light_mode(path: &Path, node: &gltf::Node) -> Result<LightMode, SceneError> {
    let err = |message: String| extras_err(path, node, "extras.kiln.mode", message);
    let Some(raw) = node.extras() else {
        return Ok(LightMode::Baked);
    };
    let extras: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| err(e.to_string()))?;
    match extras.get("kiln").and_then(|k| k.get("mode")) {
        None => Ok(LightMode::Baked),
        Some(v) => v
            .as_str()
            .and_then(LightMode::parse)
            .ok_or_else(|| err(format!("must be \"baked\", \"mixed\" or \"realtime\", got {v}"))),
    }
}

/// A probe a node places.
enum ProbeNode {
    Reflection(crate::ReflectionProbeNode),
    Light(crate::LightProbeNode),
}

/// The probe `node` places, if it has `extras.kiln.probe`: "reflection" (see
/// [`crate::ReflectionProbeNode`]) or "light" ([`crate::LightProbeNode`]).
fn probe_node(path: &Path, node: &gltf::Node, name: &str, world: DMat4) -> Result<Option<ProbeNode>, SceneError> {
    let err = |message: String| extras_err(path, node, "extras.kiln.probe", message);
    let Some(raw) = node.extras() else {
        return Ok(None);
    };
    let extras: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| err(e.to_string()))?;
    let Some(kiln) = extras.get("kiln") else {
        return Ok(None);
    };
    match kiln.get("probe").map(|p| p.as_str()) {
        None => return Ok(None),
        Some(Some("reflection")) => {}
        Some(Some("light")) => {
            return Ok(Some(ProbeNode::Light(crate::LightProbeNode {
                name: name.to_string(),
                node: node.index(),
                position: world.transform_point3(DVec3::ZERO),
            })));
        }
        Some(_) => {
            return Err(err(format!(
                "must be \"reflection\" or \"light\", got {}",
                kiln["probe"]
            )));
        }
    }
    let size = match kiln.get("size") {
        None => None,
        Some(v) => Some(
            v.as_u64()
                .filter(|&s| (1..=crate::reflection::MAX_REFLECTION_SIZE as u64).contains(&s))
                .ok_or_else(|| {
                    err(format!(
                        "size must be 1..={}, got {v}",
                        crate::reflection::MAX_REFLECTION_SIZE
                    ))
                })? as u32,
        ),
    };
    let corner = |k: &str| -> Result<DVec3, SceneError> {
        let v = kiln["box"].get(k).and_then(|c| c.as_array()).filter(|a| a.len() == 3);
        let a = v.ok_or_else(|| err(format!("box.{k} must be [x, y, z]")))?;
        let f: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).filter(|x| x.is_finite()).collect();
        (f.len() == 3)
            .then(|| DVec3::new(f[0], f[1], f[2]))
            .ok_or_else(|| err(format!("box.{k} must be three finite numbers")))
    };
    let parallax_box = match kiln.get("box") {
        None => None,
        Some(_) => {
            let (lo, hi) = (corner("min")?, corner("max")?);
            if !lo.cmplt(hi).all() {
                return Err(err(format!("box.min {lo} must lie below box.max {hi} on every axis")));
            }
            let corners = (0..8).map(|i| {
                let c = DVec3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                );
                world.transform_point3(c)
            });
            let (a, b) = corners.fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(a, b), c| (a.min(c), b.max(c)));
            Some((a, b))
        }
    };
    Ok(Some(ProbeNode::Reflection(crate::ReflectionProbeNode {
        name: name.to_string(),
        node: node.index(),
        position: world.transform_point3(DVec3::ZERO),
        size,
        parallax_box,
    })))
}

/// A node's `extras.kiln` bake switches (see [`BakeFlags`]).
fn bake_flags(path: &Path, node: &gltf::Node, warnings: &mut Vec<String>) -> Result<BakeFlags, SceneError> {
    let mut flags = BakeFlags::default();
    let Some(raw) = node.extras() else {
        return Ok(flags);
    };
    let err = |message: String| extras_err(path, node, "extras.kiln", message);
    let extras: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| err(e.to_string()))?;
    let Some(kiln) = extras.get("kiln") else {
        return Ok(flags);
    };
    let obj = kiln
        .as_object()
        .ok_or_else(|| err(format!("expected an object like {{\"lightmap\": false}}, got {kiln}")))?;
    for (key, value) in obj {
        let slot = match key.as_str() {
            "lightmap" => &mut flags.lightmap,
            "cast_shadows" => &mut flags.cast_shadows,
            // A light's bake mode, read by [`light_mode`].
            "mode" if node.light().is_some() => continue,
            // A probe's, read by [`probe_node`].
            "probe" | "size" | "box" if kiln.get("probe").is_some() => continue,
            _ => {
                warnings.push(format!(
                    "{}: node {} '{}': unknown extras.kiln key '{key}' ignored (known: lightmap, cast_shadows; mode on a light's node; probe, size, box)",
                    path.display(),
                    node.index(),
                    node.name().unwrap_or("")
                ));
                continue;
            }
        };
        *slot = value
            .as_bool()
            .ok_or_else(|| err(format!("'{key}' must be true or false, got {value}")))?;
    }
    Ok(flags)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_and_fans_become_lists() {
        assert_eq!(assemble(Mode::TriangleStrip, &[0, 1, 2, 3]), vec![[0, 1, 2], [2, 1, 3]]);
        assert_eq!(assemble(Mode::TriangleFan, &[0, 1, 2, 3]), vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(assemble(Mode::Triangles, &[0, 1, 2, 3]), vec![[0, 1, 2]]);
    }

    #[test]
    fn percent_encoded_uris() {
        assert_eq!(uri_to_path("my%20file.bin"), PathBuf::from("my file.bin"));
        assert_eq!(uri_to_path("a%2"), PathBuf::from("a%2"));
    }
}
