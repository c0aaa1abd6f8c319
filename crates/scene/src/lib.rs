//! Kiln scene import.
//!
//! Reads glTF 2.0 (`.gltf` with external or data-URI buffers, `.glb`) and OBJ/MTL
//! into one validated [`Scene`]: meshes in object space, instances with world
//! transforms, Lambertian materials, punctual lights. Every float that reaches the
//! baker is finite and every index in range; anything else is a [`SceneError`]
//! naming the file, mesh, primitive and accessor.
//!
//! Conventions (see `docs/CONVENTIONS.md`): right-handed, +Y up, metres; UV origin
//! at the image's top-left (glTF); colours linear Rec.709 primaries.
//!
//! ```no_run
//! let scene = kiln_scene::load(std::path::Path::new("fixtures/demo/demo.gltf")).unwrap();
//! println!("{} instances, {} lights", scene.instances.len(), scene.lights.len());
//! ```

#![deny(rustdoc::broken_intra_doc_links)]

pub mod cube;
mod error;
mod gltf_import;
pub mod io;
pub mod ktx;
mod obj_import;
pub mod probes;
pub mod reflection;
pub mod tangent;
pub mod texture;

pub use error::{Location, SceneError};
pub use texture::{AlphaMap, Texture, Wrap};

use glam::{DMat4, DVec3, Vec2, Vec3, Vec4};
use std::path::{Path, PathBuf};

/// Which format a scene came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceFormat {
    Gltf,
    Glb,
    Obj,
}

/// A bake-ready scene.
#[derive(Debug, Clone)]
pub struct Scene {
    pub path: PathBuf,
    pub format: SourceFormat,
    pub meshes: Vec<Mesh>,
    pub instances: Vec<Instance>,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
    pub lights: Vec<Light>,
    /// Perspective cameras, in node order.
    pub cameras: Vec<Camera>,
    /// Reflection probes the scene's nodes place (`extras.kiln.probe`).
    pub reflection_probes: Vec<ReflectionProbeNode>,
    /// Light probes the scene's nodes place (`extras.kiln.probe = "light"`).
    pub light_probes: Vec<LightProbeNode>,
    /// Every file the scene was read from (the scene itself, buffers, images,
    /// MTL), each with the BLAKE3 of the bytes this import read.
    pub files: Vec<SourceFile>,
    /// Problems that did not stop the import (a missing texture, unsupported primitive modes…).
    pub warnings: Vec<String>,
}

/// A file an import read, and the BLAKE3 (hex) of exactly the bytes it read:
/// a file that changes while a bake runs is recorded as the bake saw it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceFile {
    pub path: PathBuf,
    pub blake3: String,
}

impl SourceFile {
    /// The record of `bytes`, read from `path`.
    pub fn of(path: &Path, bytes: &[u8]) -> SourceFile {
        SourceFile {
            path: path.to_path_buf(),
            blake3: blake3::hash(bytes).to_hex().to_string(),
        }
    }

    /// Read `path` whole and record what was read.
    pub fn read(path: &Path) -> std::io::Result<(Vec<u8>, SourceFile)> {
        let bytes = std::fs::read(path)?;
        let record = SourceFile::of(path, &bytes);
        Ok((bytes, record))
    }
}

/// A mesh: one or more primitives, each with its own material.
#[derive(Debug, Clone)]
pub struct Mesh {
    pub name: String,
    pub primitives: Vec<Primitive>,
}

/// A triangle list in object space.
#[derive(Debug, Clone)]
pub struct Primitive {
    pub positions: Vec<Vec3>,
    /// Per-vertex normals; `None` means flat shading (the glTF rule when NORMAL is absent).
    pub normals: Option<Vec<Vec3>>,
    /// Material texture coordinates (glTF TEXCOORD_0 / OBJ `vt`, v flipped to glTF's origin).
    pub uv0: Option<Vec<Vec2>>,
    /// Light-map coordinates (glTF TEXCOORD_1).
    pub uv1: Option<Vec<Vec2>>,
    /// glTF TANGENT: xyz and handedness w (MikkTSpace).
    pub tangents: Option<Vec<Vec4>>,
    pub triangles: Vec<[u32; 3]>,
    pub material: Option<usize>,
}

/// One placement of a mesh in the world (a glTF node with a mesh, or the OBJ as a whole).
#[derive(Debug, Clone)]
pub struct Instance {
    /// Index of the glTF node (OBJ: 0).
    pub node: usize,
    pub name: String,
    pub mesh: usize,
    /// Object → world, accumulated through the node hierarchy, in f64.
    pub world: DMat4,
    /// What the bake does with this instance (node `extras.kiln`).
    pub flags: BakeFlags,
}

/// Per-node bake switches, from the node's `extras.kiln` object in glTF
/// (`{"lightmap": false, "cast_shadows": false}`); both default to true.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BakeFlags {
    /// The instance receives light-map texels. When false it still occludes and
    /// bounces light but gets no light map.
    pub lightmap: bool,
    /// The instance blocks rays. When false every ray (shadow and bounce) passes
    /// through it: it casts no shadow and bounces no light onto anything; its own
    /// texels still receive light.
    pub cast_shadows: bool,
}

impl Default for BakeFlags {
    fn default() -> Self {
        BakeFlags {
            lightmap: true,
            cast_shadows: true,
        }
    }
}

/// A light probe a glTF node places: `extras.kiln = {"probe": "light"}`, baked
/// with the grid (`--probes`) at the node's world origin.
#[derive(Debug, Clone, PartialEq)]
pub struct LightProbeNode {
    pub name: String,
    pub node: usize,
    pub position: DVec3,
}

/// A reflection probe a glTF node places: `extras.kiln = {"probe":
/// "reflection", "size": 256, "box": {"min": [x, y, z], "max": [x, y, z]}}`
/// (size and box optional; docs/CONVENTIONS.md, "Reflection probes").
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectionProbeNode {
    pub name: String,
    pub node: usize,
    /// The node's world origin: where the cube map is seen from.
    pub position: DVec3,
    /// Face size in texels, when the node gives one.
    pub size: Option<u32>,
    /// The box its reflections are parallax-corrected against: the node's
    /// local min and max corners through its world transform, bounded on the
    /// world axes.
    pub parallax_box: Option<(DVec3, DVec3)>,
}

/// Reference from a material slot to a texture and the UV set it reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TextureRef {
    pub texture: usize,
    /// 0 = TEXCOORD_0. Kiln samples material textures at TEXCOORD_0 only; others warn on import.
    pub tex_coord: u32,
}

/// The part of a glTF metallic-roughness material a diffuse light-map bake needs.
#[derive(Debug, Clone)]
pub struct Material {
    pub name: String,
    /// Linear RGBA base colour factor.
    pub base_color: Vec4,
    pub base_color_texture: Option<TextureRef>,
    /// Linear emitted radiance factor: `emissiveFactor × KHR_materials_emissive_strength`.
    pub emissive: Vec3,
    pub emissive_texture: Option<TextureRef>,
    /// Tangent-space normal map (glTF normalTexture, decoded without sRGB).
    pub normal_texture: Option<TextureRef>,
    /// glTF `normalTexture.scale`.
    pub normal_scale: f32,
    pub double_sided: bool,
    /// How much of the surface is there (glTF `alphaMode`, with the alpha of
    /// `base_color` × `base_color_texture`).
    pub alpha_mode: AlphaMode,
    /// glTF `metallicFactor` and `roughnessFactor` (perceptual), and the
    /// `metallicRoughnessTexture` they multiply (B metallic, G roughness, linear).
    /// The light-map bake treats every surface as Lambertian with the base
    /// colour; the runtime's specular light reads these.
    pub metallic: f32,
    pub roughness: f32,
    pub metallic_roughness_texture: Option<TextureRef>,
}

impl Default for Material {
    fn default() -> Self {
        // glTF's default material: white, not emissive, single-sided, metallic 1, roughness 1.
        Material {
            name: "default".into(),
            base_color: Vec4::ONE,
            base_color_texture: None,
            emissive: Vec3::ZERO,
            emissive_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            double_sided: false,
            alpha_mode: AlphaMode::Opaque,
            metallic: 1.0,
            roughness: 1.0,
            metallic_roughness_texture: None,
        }
    }
}

/// glTF `alphaMode` (glTF 2.0 §3.9.4), as the bake's rays see a surface
/// (docs/CONVENTIONS.md, "Alpha"): the alpha is `base_color.w` times the base
/// colour texture's alpha at the point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum AlphaMode {
    /// Every point is there, whatever its alpha.
    #[default]
    Opaque,
    /// A point is there where its alpha is at least `cutoff` (glTF
    /// `alphaCutoff`, default 0.5), and absent elsewhere: leaves, fences.
    Mask { cutoff: f32 },
    /// A point is there with probability alpha: the surface passes 1 − alpha
    /// of the light through it, uncoloured (glass, a veil).
    Blend,
}

/// KHR_lights_punctual light types.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LightKind {
    /// Intensity in candela.
    Point,
    /// Intensity in candela; cone angles in radians from the spot axis.
    Spot { inner_cone: f32, outer_cone: f32 },
    /// Intensity in lux.
    Directional,
}

/// How a light is baked (docs/CONVENTIONS.md, "Mixed lighting"): from its
/// node's `extras.kiln.mode`, or `kiln bake lightmap --light-mode NAME=MODE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightMode {
    /// Direct and indirect light in the light map.
    #[default]
    Baked,
    /// Indirect light in the light map; its direct light is drawn in real time
    /// (with a shadow map), and with `--mixed shadowmask` its static shadows are
    /// baked into a shadow mask.
    Mixed,
    /// Not baked at all: drawn in real time only.
    Realtime,
}

impl LightMode {
    pub fn name(self) -> &'static str {
        match self {
            LightMode::Baked => "baked",
            LightMode::Mixed => "mixed",
            LightMode::Realtime => "realtime",
        }
    }

    /// `baked`, `mixed` or `realtime`.
    pub fn parse(s: &str) -> Option<LightMode> {
        match s {
            "baked" => Some(LightMode::Baked),
            "mixed" => Some(LightMode::Mixed),
            "realtime" => Some(LightMode::Realtime),
            _ => None,
        }
    }
}

/// A punctual light placed in the world.
#[derive(Debug, Clone)]
pub struct Light {
    pub name: String,
    /// The glTF node that places it (None for formats without nodes).
    pub node: Option<usize>,
    /// How it is baked.
    pub mode: LightMode,
    pub kind: LightKind,
    /// Linear RGB colour.
    pub color: Vec3,
    pub intensity: f32,
    pub position: DVec3,
    /// Unit direction the light points along (node's −Z in world space).
    pub direction: DVec3,
    /// Distance beyond which the light has no effect (None = infinite).
    pub range: Option<f32>,
}

/// A glTF perspective camera placed by its node (it looks down the node's −Z).
#[derive(Debug, Clone)]
pub struct Camera {
    pub name: String,
    /// Vertical field of view, radians.
    pub yfov: f32,
    pub znear: f32,
    /// None: infinite projection.
    pub zfar: Option<f32>,
    pub world: DMat4,
}

/// Calls inside [`isolate`] now, on any thread.
static ISOLATED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Run a call into a dependency that may panic on malformed input, turning the
/// panic into its message, for an error naming the file. While it runs,
/// [`in_isolated_call`] is true, so a front end's panic hook can stay quiet
/// about a panic that becomes an error (`kiln` does).
pub fn isolate<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    use std::sync::atomic::Ordering;
    struct Guard;
    impl Drop for Guard {
        fn drop(&mut self) {
            ISOLATED.fetch_sub(1, Ordering::SeqCst);
        }
    }
    ISOLATED.fetch_add(1, Ordering::SeqCst);
    let _guard = Guard;
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|e| {
        e.downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| e.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into())
    })
}

/// True while some thread runs inside [`isolate`] (its panics become errors).
pub fn in_isolated_call() -> bool {
    ISOLATED.load(std::sync::atomic::Ordering::SeqCst) > 0
}

/// Load a scene, choosing the importer by extension.
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let scene = match ext.as_deref() {
        Some("gltf") | Some("glb") => gltf_import::load(path)?,
        Some("obj") => obj_import::load(path)?,
        _ => return Err(SceneError::UnsupportedFormat(path.to_path_buf())),
    };
    check_extent(&scene, path)?;
    Ok(scene)
}

/// The farthest a world-space vertex coordinate may lie from the origin
/// (docs/CONVENTIONS.md, "Input limits"): squared distances between points
/// within it (at most 1.2·10³⁷) stay inside 32-bit floats (3.4·10³⁸). Beyond
/// it a bake's numbers overflow; a fuzzed vertex at 3.4·10³⁸ collapsed the
/// rest of a scene into one point of the bake frame and left a NaN search
/// distance in a normal bake.
pub const MAX_WORLD_COORDINATE: f64 = 1e18;

/// Every instanced vertex lies within [`MAX_WORLD_COORDINATE`] of the origin,
/// else an error naming the node, mesh, primitive and vertex.
fn check_extent(scene: &Scene, path: &Path) -> Result<(), SceneError> {
    for inst in &scene.instances {
        let mesh = &scene.meshes[inst.mesh];
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            let far = prim.positions.iter().enumerate().find_map(|(v, p)| {
                let w = inst.world.transform_point3(p.as_dvec3());
                (w.abs().max_element() > MAX_WORLD_COORDINATE || !w.is_finite()).then_some((v, w))
            });
            if let Some((v, w)) = far {
                return Err(SceneError::BadData {
                    at: Box::new(error::Location {
                        file: path.to_path_buf(),
                        mesh: Some((inst.mesh, mesh.name.clone())),
                        primitive: Some(pi),
                        accessor: None,
                    }),
                    problem: format!(
                        "node {} '{}' places vertex {v} at ({:.3e}, {:.3e}, {:.3e}), beyond the ±{MAX_WORLD_COORDINATE:e} units a bake holds (squared distances there leave 32-bit floats): a stray vertex, or a node's scale or translation",
                        inst.node, inst.name, w.x, w.y, w.z
                    ),
                });
            }
        }
    }
    Ok(())
}

impl Scene {
    /// Axis-aligned world-space bounds of all instanced geometry (f64).
    pub fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for inst in &self.instances {
            for prim in &self.meshes[inst.mesh].primitives {
                for p in &prim.positions {
                    let w = inst.world.transform_point3(p.as_dvec3());
                    lo = lo.min(w);
                    hi = hi.max(w);
                }
            }
        }
        (lo.x <= hi.x).then_some((lo, hi))
    }

    /// The material of a primitive, glTF's default material when it has none.
    pub fn material(&self, prim: &Primitive) -> &Material {
        static DEFAULT: std::sync::OnceLock<Material> = std::sync::OnceLock::new();
        prim.material
            .and_then(|m| self.materials.get(m))
            .unwrap_or_else(|| DEFAULT.get_or_init(Material::default))
    }
}

/// Check that every value of an attribute is finite, naming the first bad one.
pub(crate) fn check_finite<const N: usize>(
    values: impl Iterator<Item = [f32; N]>,
    at: &Location,
) -> Result<(), SceneError> {
    for (i, v) in values.enumerate() {
        if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
            let what = if bad.is_nan() { "NaN" } else { "Inf" };
            return Err(SceneError::BadData {
                at: Box::new(at.clone()),
                problem: format!("{what} in element {i}"),
            });
        }
    }
    Ok(())
}

/// A float RGBA image read from disk (sky maps): row-major, top row first.
#[derive(Debug, Clone)]
pub struct FloatImage {
    pub width: usize,
    pub height: usize,
    pub texels: Vec<[f32; 4]>,
}

/// Read an HDR image: OpenEXR (`.exr`, first RGB(A) layer) or Radiance (`.hdr`).
/// Non-finite values are an error naming the file.
pub fn load_float_image(path: &Path) -> Result<FloatImage, SceneError> {
    read_float_image(path).map(|(img, _)| img)
}

/// [`load_float_image`], with the record of the bytes it decoded.
pub fn read_float_image(path: &Path) -> Result<(FloatImage, SourceFile), SceneError> {
    let img_err = |message: String| SceneError::Image {
        path: path.to_path_buf(),
        message,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    if !matches!(ext.as_deref(), Some("exr") | Some("hdr")) {
        return Err(img_err("expected an .exr or .hdr file".into()));
    }
    let (bytes, source) = SourceFile::read(path).map_err(|error| SceneError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let img = if ext.as_deref() == Some("exr") {
        let (width, height, texels) = io::decode_exr_rgba(&bytes).map_err(img_err)?;
        FloatImage { width, height, texels }
    } else {
        let dynimg = texture::decode_image(&bytes, Some(image::ImageFormat::Hdr)).map_err(img_err)?;
        let rgb = dynimg.to_rgb32f();
        let (w, h) = rgb.dimensions();
        FloatImage {
            width: w as usize,
            height: h as usize,
            texels: rgb.pixels().map(|p| [p[0], p[1], p[2], 1.0]).collect(),
        }
    };
    if img.width == 0 || img.height == 0 {
        return Err(img_err("image has zero size".into()));
    }
    if let Some(i) = img.texels.iter().position(|t| t.iter().any(|v| !v.is_finite())) {
        let what = if img.texels[i].iter().any(|v| v.is_nan()) {
            "NaN"
        } else {
            "Inf"
        };
        return Err(img_err(format!(
            "{what} at pixel ({}, {})",
            i % img.width,
            i / img.width
        )));
    }
    Ok((img, source))
}

/// The raw glTF JSON and buffer bytes of a `.gltf`/`.glb`, for tools that rewrite a
/// scene while keeping everything they do not understand.
pub fn read_gltf_raw(path: &Path) -> Result<(serde_json::Value, Vec<Vec<u8>>), SceneError> {
    let bytes = std::fs::read(path).map_err(|error| SceneError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let malformed = |message: String| SceneError::Gltf {
        path: path.to_path_buf(),
        message,
    };
    let gltf = gltf::Gltf::from_slice(&bytes).map_err(|e| malformed(e.to_string()))?;
    let json_bytes: std::borrow::Cow<[u8]> = if bytes.starts_with(b"glTF") {
        io::glb_json(&bytes).map_err(malformed)?
    } else {
        std::borrow::Cow::Borrowed(&bytes[..])
    };
    let json: serde_json::Value = serde_json::from_slice(&json_bytes).map_err(|e| malformed(e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let buffers = gltf::import_buffers(&gltf.document, Some(base), gltf.blob).map_err(|e| malformed(e.to_string()))?;
    Ok((json, buffers.into_iter().map(|b| b.0).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(p: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures").join(p)
    }

    #[test]
    fn cornell_box_obj_imports_with_its_materials() {
        // McGuire's CornellBox-Original: 18 quads = 36 triangles in 8 groups; the
        // light's Ke is (17, 12, 4) and the left wall's Kd is (0.63, 0.065, 0.05).
        let s = load(&fixture("cornell-box/CornellBox-Original.obj")).unwrap();
        assert_eq!(s.format, SourceFormat::Obj);
        let tris: usize = s.meshes[0].primitives.iter().map(|p| p.triangles.len()).sum();
        assert_eq!(tris, 36);
        let mat = |n: &str| s.materials.iter().find(|m| m.name == n).unwrap();
        assert_eq!(mat("leftWall").base_color, Vec4::new(0.63, 0.065, 0.05, 1.0));
        assert_eq!(mat("light").emissive, Vec3::new(17.0, 12.0, 4.0));
        assert!(
            s.meshes[0].primitives.iter().all(|p| p.uv1.is_none()),
            "OBJ has no light-map UVs"
        );
        assert_eq!(s.files.len(), 2, "the OBJ and its MTL");
    }

    #[test]
    fn demo_gltf_imports_instances_lights_and_emission() {
        let s = load(&fixture("demo/demo.gltf")).unwrap();
        assert_eq!(s.format, SourceFormat::Gltf);
        // One mesh drawn by two nodes.
        let short: Vec<_> = s.instances.iter().filter(|i| i.name.starts_with("short_box")).collect();
        assert_eq!(short.len(), 2);
        assert_eq!(short[0].mesh, short[1].mesh);
        // The sun: a directional light pointing along the node's −Z.
        assert_eq!(s.lights.len(), 1);
        assert_eq!(s.lights[0].kind, LightKind::Directional);
        let d = s.lights[0].direction;
        assert!((d - DVec3::new(0.8, -0.55, 0.1).normalize()).length() < 1e-6, "{d}");
        // emissiveFactor × KHR_materials_emissive_strength.
        let lamp = s.materials.iter().find(|m| m.name == "ceiling_light").unwrap();
        assert!((lamp.emissive - Vec3::new(12.0, 10.0, 7.0)).abs().max_element() < 1e-5);
        assert!(s.meshes.iter().flat_map(|m| &m.primitives).all(|p| p.uv1.is_some()));
    }
}
