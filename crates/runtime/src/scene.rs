//! What the GPU pass draws, as plain data: the lower-level API for engines that
//! load assets themselves, and [`SceneData::load_baked`], the loader for Kiln's own
//! bake output (the lightmapped glTF beside its `lightmap-<i>.exr` atlases).

use crate::{Lightmap, RuntimeError};
use glam::{Mat4, Vec2, Vec3, Vec4};
use std::path::Path;

/// A material's RGBA image, top row first. Base-colour and emissive images are
/// uploaded as sRGB (`Rgba8UnormSrgb`), normal and metallic-roughness maps as
/// `Rgba8Unorm`, each with its MIP chain ([`crate::mips`]).
#[derive(Debug, Clone)]
pub struct ImageData {
    pub width: u32,
    pub height: u32,
    pub texels: ImageTexels,
}

/// How an [`ImageData`] holds its `width` × `height` texels (row-major, top
/// row first).
#[derive(Debug, Clone)]
pub enum ImageTexels {
    /// Linear RGBA: an HDR or 16-bit image, or one built in code.
    Linear(Vec<[f32; 4]>),
    /// 8-bit RGBA as an image file stores it: RGB sRGB-encoded where `srgb`
    /// (colour), else linear (normals, data); alpha linear. A quarter of the
    /// memory of [`Self::Linear`], and a texture of the same encoding uploads
    /// these bytes as they are.
    Rgba8 { texels: Vec<[u8; 4]>, srgb: bool },
}

impl ImageData {
    /// An image of linear RGBA `texels`.
    pub fn linear(width: u32, height: u32, texels: Vec<[f32; 4]>) -> ImageData {
        ImageData {
            width,
            height,
            texels: ImageTexels::Linear(texels),
        }
    }

    /// An imported texture's image: an 8-bit one keeps its bytes (uploaded
    /// as they are), any other its linear values.
    pub fn of_texture(t: &kiln_scene::Texture) -> ImageData {
        ImageData {
            width: t.width,
            height: t.height,
            texels: match t.rgba8() {
                Some((texels, srgb)) => ImageTexels::Rgba8 {
                    texels: texels.to_vec(),
                    srgb,
                },
                None => ImageTexels::Linear(t.texels().map(|v| v.to_array()).collect()),
            },
        }
    }

    /// How many texels it holds (`width` × `height` in a valid image).
    pub fn len(&self) -> usize {
        match &self.texels {
            ImageTexels::Linear(t) => t.len(),
            ImageTexels::Rgba8 { texels, .. } => texels.len(),
        }
    }

    /// Whether it holds no texels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Texel `i` (row-major), linear RGBA: 8-bit values read v / 255,
    /// sRGB-decoded in RGB where the image is sRGB.
    pub fn texel(&self, i: usize) -> [f32; 4] {
        match &self.texels {
            ImageTexels::Linear(t) => t[i],
            ImageTexels::Rgba8 { texels, srgb } => {
                let p = texels[i];
                let rgb = |v: u8| {
                    if *srgb {
                        kiln_scene::texture::srgb8_to_linear(v)
                    } else {
                        v as f32 / 255.0
                    }
                };
                [rgb(p[0]), rgb(p[1]), rgb(p[2]), p[3] as f32 / 255.0]
            }
        }
    }
}

/// One triangle list with one material. Every attribute has one entry per vertex.
#[derive(Debug, Clone, Default)]
pub struct MeshData {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    /// MikkTSpace tangents (xyz, handedness w), as glTF TANGENT.
    pub tangents: Vec<Vec4>,
    pub uv0: Vec<Vec2>,
    /// Light-map UVs (TEXCOORD_1), before the instance's `scale_offset`.
    pub uv1: Vec<Vec2>,
    pub indices: Vec<u32>,
    pub material: Option<usize>,
}

impl MeshData {
    /// An axis-aligned box of half-extents `half` about the origin: 24 vertices
    /// (flat normals, tangents along each face's u), uv0 and uv1 over [0, 1] per
    /// face, counter-clockwise outside. For a game's own moving objects, and tests.
    pub fn cuboid(half: Vec3) -> MeshData {
        let mut m = MeshData::default();
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut n = Vec3::ZERO;
                n[axis] = sign;
                // u and v span the face so that u × v = n.
                let mut u = Vec3::ZERO;
                u[(axis + 1) % 3] = 1.0;
                let v = n.cross(u);
                let base = m.positions.len() as u32;
                for (a, b) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    m.positions.push((n + u * a + v * b) * half);
                    m.normals.push(n);
                    m.tangents.push(u.extend(1.0));
                    let uv = Vec2::new((a + 1.0) * 0.5, (1.0 - b) * 0.5);
                    m.uv0.push(uv);
                    m.uv1.push(uv);
                }
                m.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
            }
        }
        m
    }
}

/// The part of a glTF material the pass shades with.
#[derive(Debug, Clone)]
pub struct MaterialData {
    /// Linear RGBA factor.
    pub base_color: Vec4,
    pub base_color_texture: Option<usize>,
    pub normal_texture: Option<usize>,
    /// glTF `normalTexture.scale`: scales the map's X and Y.
    pub normal_scale: f32,
    /// Linear emitted radiance (factor × KHR_materials_emissive_strength).
    pub emissive: Vec3,
    /// Multiplies `emissive` (sRGB-encoded like base colour).
    pub emissive_texture: Option<usize>,
    pub double_sided: bool,
    /// glTF `alphaMode` MASK's `alphaCutoff`: fragments whose alpha (the
    /// base colour's, factor × texture) is below it are discarded. None for
    /// OPAQUE and BLEND.
    pub alpha_cutoff: Option<f32>,
    /// glTF `alphaMode` BLEND: drawn after the opaque surfaces, back to front,
    /// each fragment composited over what lies behind it by its alpha
    /// (`colour·α + behind·(1 − α)`), writing no depth.
    pub blend: bool,
    /// glTF `metallicFactor` and perceptual `roughnessFactor`, times the
    /// `metallicRoughnessTexture` (B and G, linear); read where the scene has
    /// reflection probes.
    pub metallic: f32,
    pub roughness: f32,
    pub metallic_roughness_texture: Option<usize>,
}

impl Default for MaterialData {
    fn default() -> Self {
        MaterialData {
            base_color: Vec4::ONE,
            base_color_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            emissive: Vec3::ZERO,
            emissive_texture: None,
            double_sided: false,
            alpha_cutoff: None,
            blend: false,
            // glTF's default material.
            metallic: 1.0,
            roughness: 1.0,
            metallic_roughness_texture: None,
        }
    }
}

/// A light map bound to an instance: atlas index and `scale_offset`
/// (atlas uv = TEXCOORD_1 × (sx, sy) + (ox, oy)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LightmapRef {
    pub atlas: usize,
    pub scale_offset: [f32; 4],
}

/// Meshes placed in the world.
#[derive(Debug, Clone)]
pub struct InstanceData {
    pub name: String,
    pub meshes: Vec<usize>,
    pub world: Mat4,
    pub lightmap: Option<LightmapRef>,
}

/// A perspective camera from the glTF.
#[derive(Debug, Clone, Copy)]
pub struct CameraData {
    pub world: Mat4,
    pub yfov: f32,
    pub znear: f32,
    pub zfar: Option<f32>,
}

/// A KHR_lights_punctual light and how the bake treated it.
#[derive(Debug, Clone, PartialEq)]
pub struct LightData {
    pub name: String,
    /// The glTF node that places it.
    pub node: Option<usize>,
    /// The mode the bake used: a runtime draws `Mixed` and `Realtime` lights.
    pub mode: kiln_scene::LightMode,
    pub kind: kiln_scene::LightKind,
    /// Linear RGB × intensity (lux for directional lights, candela otherwise).
    pub color: Vec3,
    pub position: Vec3,
    /// Unit direction the light travels.
    pub direction: Vec3,
    /// Distance beyond which a point or spot light has no effect.
    pub range: Option<f32>,
    /// Its channel in the bake's shadow masks.
    pub shadowmask: Option<u8>,
}

/// A bake's light probes (`--probes`): the grid, each probe's SH and validity,
/// and per probe its 16×16 octahedral hit-distance moments.
#[derive(Debug, Clone)]
pub struct ProbeData {
    pub file: kiln_scene::probes::ProbeFile,
    /// Probe-major, row-major texels: (mean, mean square) of hit distances.
    pub visibility: Vec<[f32; 2]>,
}

/// Share of a probe's weight that stays however far its direction turns
/// from the normal (DDGI's smooth back-face term, +0.2).
const BACKFACE_FLOOR: f32 = 0.2;
/// The fragment moves this many grid spacings along its normal before the
/// visibility test (it lies on the very surfaces the probes' rays hit).
pub const PROBE_NORMAL_BIAS: f32 = 0.05;

impl ProbeData {
    /// E/π at world point `p` with unit normal `n` from the 8 probes of its grid
    /// cell (clamped at the grid's edges): trilinear weights × validity ×
    /// DDGI's smooth back-face term ((1 + cos)/2)² + 0.2 × the Chebyshev
    /// visibility (σ² / (σ² + (d − μ)²))³ of the probe's hit distances towards
    /// the point (1 when d ≤ μ), normalised. The GPU pass's `probe_light` is
    /// the same arithmetic.
    pub fn irradiance(&self, p: Vec3, n: Vec3) -> Vec3 {
        use kiln_scene::probes::{VISIBILITY_SIDE, sh_irradiance, visibility_texel};
        let g = &self.file.grid;
        let counts = glam::IVec3::from_array(g.counts.map(|c| c as i32));
        let origin = Vec3::from_array(g.origin);
        let q = p + n * (PROBE_NORMAL_BIAS * g.spacing);
        let cell = (q - origin) / g.spacing;
        let base = cell
            .floor()
            .as_ivec3()
            .clamp(glam::IVec3::ZERO, (counts - 2).max(glam::IVec3::ZERO));
        let f = (cell - base.as_vec3()).clamp(Vec3::ZERO, Vec3::ONE);
        let (mut sum, mut wsum) = (Vec3::ZERO, 0.0f32);
        for corner in 0..8 {
            let o = glam::IVec3::new(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
            let idx = (base + o).min(counts - 1);
            let i = (idx.x + counts.x * (idx.y + counts.y * idx.z)) as usize;
            let probe = &self.file.probes[i];
            if !probe.valid {
                continue;
            }
            let tri = Vec3::select(o.cmpeq(glam::IVec3::ONE), f, Vec3::ONE - f);
            let mut w = tri.x * tri.y * tri.z;
            let to_probe = origin + idx.as_vec3() * g.spacing - q;
            let dist = to_probe.length();
            if dist > 1e-6 * g.spacing {
                let dir = to_probe / dist;
                let c = 0.5 * (1.0 + dir.dot(n));
                w *= c * c + BACKFACE_FLOOR;
                let [mean, mean2] = self.visibility[i * VISIBILITY_SIDE * VISIBILITY_SIDE + visibility_texel(-dir)];
                if dist > mean {
                    let var = (mean2 - mean * mean).abs().max(1e-4 * g.spacing * g.spacing);
                    let cheb = var / (var + (dist - mean) * (dist - mean));
                    w *= cheb * cheb * cheb;
                }
            }
            let w = w.max(1e-6 * tri.x * tri.y * tri.z);
            sum += sh_irradiance(&probe.sh, n) * w;
            wsum += w;
        }
        if wsum > 0.0 {
            (sum / wsum).max(Vec3::ZERO) * std::f32::consts::FRAC_1_PI
        } else {
            Vec3::ZERO
        }
    }

    /// Read `probes.json` and its visibility file at `path`
    /// ([`kiln_scene::probes::read`]: sizes checked before reading).
    pub fn load(path: &Path) -> Result<ProbeData, RuntimeError> {
        let (file, visibility) =
            kiln_scene::probes::read(path).map_err(|(path, message)| RuntimeError::Format { path, message })?;
        Ok(ProbeData { file, visibility })
    }
}

/// A bake's reflection probes: their file and each one's cube map with its
/// GGX MIP chain (docs/CONVENTIONS.md, "Reflection probes").
#[derive(Debug, Clone)]
pub struct ReflectionData {
    pub file: kiln_scene::reflection::ReflectionFile,
    /// Per probe: six faces of every level, [`kiln_scene::cube`]'s order.
    pub cubes: Vec<kiln_scene::ktx::Image>,
}

impl ReflectionData {
    /// Read `reflections.json` and its cube maps at `path`
    /// ([`kiln_scene::reflection::read`]: sizes checked before reading).
    pub fn load(path: &Path) -> Result<ReflectionData, RuntimeError> {
        let (file, cubes) =
            kiln_scene::reflection::read(path).map_err(|(path, message)| RuntimeError::Format { path, message })?;
        Ok(ReflectionData { file, cubes })
    }

    /// The file valid and each cube map of its probe's size and levels.
    pub fn validate(&self) -> Result<(), String> {
        self.file.validate()?;
        if self.cubes.len() != self.file.probes.len() {
            return Err(format!(
                "{} cube maps for {} probes",
                self.cubes.len(),
                self.file.probes.len()
            ));
        }
        for (p, c) in self.file.probes.iter().zip(&self.cubes) {
            p.check_cube(c)?;
        }
        Ok(())
    }

    /// The probe nearest world point `p` (the first of equals): the one a
    /// draw centred there reads.
    pub fn nearest(&self, p: Vec3) -> Option<usize> {
        crate::reflection::nearest(&self.file.probes, p)
    }

    /// The direction probe `i`'s cube map is read along for a ray from `p`
    /// along unit `r`: with a box, towards where the ray leaves the box, as seen
    /// from the probe (Lagarde and Zanuttini, "Local Image-based Lighting With
    /// Parallax-corrected Cubemap", 2012); without one, `r` itself.
    pub fn lookup_direction(&self, i: usize, p: Vec3, r: Vec3) -> Vec3 {
        let probe = &self.file.probes[i];
        let Some([lo, hi]) = probe.parallax_box else {
            return r;
        };
        let (lo, hi) = (Vec3::from_array(lo), Vec3::from_array(hi));
        let inv = r.recip();
        let far = ((hi - p) * inv).max((lo - p) * inv);
        let t = far.min_element();
        if !(t.is_finite() && t > 0.0) {
            return r;
        }
        (p + r * t - Vec3::from_array(probe.position)).normalize_or(r)
    }

    /// Radiance of probe `i` along world direction `d` (read at the cube
    /// direction [`kiln_scene::cube::world_to_cube`] of it) at perceptual
    /// `roughness`, as the GPU's trilinear sampler reads it: bilinear on the two levels around
    /// roughness × (levels − 1), blended linearly; seamless across faces (a
    /// texel beyond a face's edge is the neighbouring face's texel in that
    /// direction, as Vulkan's cube-map edge rule takes it).
    pub fn sample(&self, i: usize, d: Vec3, roughness: f32) -> Vec3 {
        let cube = &self.cubes[i];
        let d = kiln_scene::cube::world_to_cube(d);
        let last = cube.levels.len() - 1;
        let lod = (roughness.clamp(0.0, 1.0) * last as f32).min(last as f32);
        let (l0, f) = (lod.floor() as usize, lod.fract());
        let at = |level: usize| {
            let side = (cube.width as usize >> level).max(1);
            let (face, st) = kiln_scene::cube::face_st(d);
            let (x, y) = (st.x * side as f32 - 0.5, st.y * side as f32 - 0.5);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let texel = |tx: f32, ty: f32| {
                let inside = |v: f32| v >= 0.0 && v < side as f32;
                let (f2, tx, ty) = if inside(tx) && inside(ty) {
                    (face, tx as usize, ty as usize)
                } else {
                    let st = glam::Vec2::new(tx + 0.5, ty + 0.5) / side as f32;
                    kiln_scene::cube::texel_of(kiln_scene::cube::direction(face, st), side)
                };
                let t = cube.levels[level][f2 * side * side + ty * side + tx];
                Vec3::new(t[0], t[1], t[2])
            };
            let top = texel(x0, y0).lerp(texel(x0 + 1.0, y0), fx);
            let bottom = texel(x0, y0 + 1.0).lerp(texel(x0 + 1.0, y0 + 1.0), fx);
            top.lerp(bottom, fy)
        };
        if f > 0.0 && l0 < last {
            at(l0).lerp(at(l0 + 1), f)
        } else {
            at(l0)
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct SceneData {
    pub meshes: Vec<MeshData>,
    pub materials: Vec<MaterialData>,
    pub images: Vec<ImageData>,
    pub lightmaps: Vec<Lightmap>,
    pub instances: Vec<InstanceData>,
    pub cameras: Vec<CameraData>,
    pub lights: Vec<LightData>,
    /// Light probes: what lights instances without a light map.
    pub probes: Option<ProbeData>,
    /// Reflection probes: the specular light of every surface.
    pub reflections: Option<ReflectionData>,
}

impl SceneData {
    /// Check every cross-reference and attribute length, and that light maps and
    /// images hold only finite values, so a scene built by hand fails here with a
    /// message instead of on the GPU.
    pub fn validate(&self) -> Result<(), String> {
        for (i, m) in self.meshes.iter().enumerate() {
            let n = m.positions.len();
            for (name, len) in [
                ("normals", m.normals.len()),
                ("tangents", m.tangents.len()),
                ("uv0", m.uv0.len()),
                ("uv1", m.uv1.len()),
            ] {
                if len != n {
                    return Err(format!("mesh {i}: {len} {name} for {n} positions"));
                }
            }
            if m.indices.len() % 3 != 0 {
                return Err(format!("mesh {i}: {} indices is not a triangle list", m.indices.len()));
            }
            if let Some(&bad) = m.indices.iter().find(|&&v| v as usize >= n) {
                return Err(format!("mesh {i}: index {bad} out of range ({n} vertices)"));
            }
            if m.material.is_some_and(|k| k >= self.materials.len()) {
                return Err(format!("mesh {i}: material {:?} does not exist", m.material));
            }
            let finite = m.positions.iter().chain(&m.normals).all(|v| v.is_finite())
                && m.tangents.iter().all(|v| v.is_finite())
                && m.uv0.iter().chain(&m.uv1).all(|v| v.is_finite());
            if !finite {
                return Err(format!("mesh {i}: a vertex attribute is NaN or Inf"));
            }
        }
        for (i, m) in self.materials.iter().enumerate() {
            for t in [
                m.base_color_texture,
                m.normal_texture,
                m.emissive_texture,
                m.metallic_roughness_texture,
            ]
            .into_iter()
            .flatten()
            {
                if t >= self.images.len() {
                    return Err(format!("material {i}: image {t} does not exist"));
                }
            }
        }
        for (i, img) in self.images.iter().enumerate() {
            if img.width == 0 || img.height == 0 || img.len() != img.width as usize * img.height as usize {
                return Err(format!(
                    "image {i}: {} texels for {}×{}",
                    img.len(),
                    img.width,
                    img.height
                ));
            }
            if let ImageTexels::Linear(t) = &img.texels
                && t.iter().flatten().any(|v| !v.is_finite())
            {
                return Err(format!("image {i}: a texel is NaN or Inf"));
            }
        }
        self.validate_lightmaps()?;
        if let Some(p) = &self.probes {
            p.file.validate().map_err(|m| format!("light probes: {m}"))?;
            let want = p.file.probes.len() * kiln_scene::probes::VISIBILITY_SIDE * kiln_scene::probes::VISIBILITY_SIDE;
            if p.visibility.len() != want {
                return Err(format!(
                    "light probes: {} visibility texels, {want} expected",
                    p.visibility.len()
                ));
            }
        }
        if let Some(r) = &self.reflections {
            r.validate().map_err(|m| format!("reflection probes: {m}"))?;
        }
        for inst in &self.instances {
            if let Some(&m) = inst.meshes.iter().find(|&&m| m >= self.meshes.len()) {
                return Err(format!("instance '{}': mesh {m} does not exist", inst.name));
            }
            if inst.lightmap.is_some_and(|l| l.atlas >= self.lightmaps.len()) {
                return Err(format!("instance '{}': its light-map atlas does not exist", inst.name));
            }
            if !inst.world.is_finite() {
                return Err(format!("instance '{}': transform is NaN or Inf", inst.name));
            }
        }
        Ok(())
    }

    /// Every light map's size, finite texels and shadow mask.
    fn validate_lightmaps(&self) -> Result<(), String> {
        for (i, lm) in self.lightmaps.iter().enumerate() {
            if lm.width == 0 || lm.height == 0 || lm.texels.len() != lm.width * lm.height {
                return Err(format!(
                    "light map {i}: {} texels for {}×{}",
                    lm.texels.len(),
                    lm.width,
                    lm.height
                ));
            }
            if let Some(k) = lm.texels.iter().position(|t| t.iter().any(|v| !v.is_finite())) {
                return Err(format!("light map {i}: texel {k} is NaN or Inf"));
            }
            if let Some(m) = &lm.shadowmask {
                if m.len() != lm.width * lm.height {
                    return Err(format!(
                        "light map {i}: shadow mask of {} texels for {}×{}",
                        m.len(),
                        lm.width,
                        lm.height
                    ));
                }
                if m.iter().flatten().any(|v| !(0.0..=1.0).contains(v)) {
                    return Err(format!("light map {i}: a shadow-mask value is outside 0..=1"));
                }
            }
        }
        Ok(())
    }

    /// The world centre of instance `i`'s bounds (its origin when it has no
    /// vertices): where the reflection probe it reads is chosen.
    pub fn instance_centre(&self, i: usize) -> Vec3 {
        let inst = &self.instances[i];
        inst.meshes
            .iter()
            .filter_map(|&m| self.meshes.get(m))
            .flat_map(|m| &m.positions)
            .fold(None, |b: Option<(Vec3, Vec3)>, &p| {
                Some(b.map_or((p, p), |(lo, hi)| (lo.min(p), hi.max(p))))
            })
            .map_or(inst.world.w_axis.truncate(), |(lo, hi)| {
                inst.world.transform_point3((lo + hi) * 0.5)
            })
    }

    /// The directional light a runtime draws in real time with shadows: the first
    /// `mixed` or `realtime` directional light, with its shadow-mask channel.
    pub fn sun(&self) -> Option<crate::gpu::DirectionalLight> {
        self.sun_light().map(|l| crate::gpu::DirectionalLight {
            shadowmask: l.shadowmask,
            ..crate::gpu::DirectionalLight::new(l.direction, l.color)
        })
    }

    /// The point and spot lights a runtime draws in real time: every `mixed` or
    /// `realtime` one, spots with shadow maps, with their shadow-mask channels.
    pub fn punctual_lights(&self) -> Vec<crate::gpu::PunctualLight> {
        self.lights
            .iter()
            .filter(|l| l.mode != kiln_scene::LightMode::Baked)
            .filter_map(|l| {
                let cone = match l.kind {
                    kiln_scene::LightKind::Directional => return None,
                    kiln_scene::LightKind::Point => None,
                    kiln_scene::LightKind::Spot { inner_cone, outer_cone } => Some((inner_cone, outer_cone)),
                };
                Some(crate::gpu::PunctualLight {
                    position: l.position,
                    direction: l.direction,
                    intensity: l.color,
                    range: l.range,
                    cone,
                    shadows: cone.is_some(),
                    shadowmask: l.shadowmask,
                })
            })
            .collect()
    }

    /// The name of the light [`sun`](Self::sun) draws.
    pub fn sun_name(&self) -> Option<&str> {
        self.sun_light().map(|l| l.name.as_str())
    }

    fn sun_light(&self) -> Option<&LightData> {
        self.lights
            .iter()
            .find(|l| l.mode != kiln_scene::LightMode::Baked && l.kind == kiln_scene::LightKind::Directional)
    }

    /// A scene of one white box of half-extents `half` at the origin, no light
    /// map: an object to drop into a baked scene with [`add_dynamic`](Self::add_dynamic).
    pub fn box_object(half: Vec3) -> SceneData {
        SceneData {
            meshes: vec![MeshData {
                material: Some(0),
                ..MeshData::cuboid(half)
            }],
            materials: vec![MaterialData::default()],
            instances: vec![InstanceData {
                name: "box".into(),
                meshes: vec![0],
                world: Mat4::IDENTITY,
                lightmap: None,
            }],
            ..Default::default()
        }
    }

    /// Add the instances of `other` as dynamic objects (no light maps) placed by
    /// `world` × their own transforms; their meshes, materials and images are
    /// appended. Returns the indices of the new instances.
    pub fn add_dynamic(&mut self, other: SceneData, world: Mat4) -> std::ops::Range<usize> {
        let (m0, mat0, img0) = (self.meshes.len(), self.materials.len(), self.images.len());
        let shift = |t: Option<usize>| t.map(|i| i + img0);
        self.images.extend(other.images);
        self.materials.extend(other.materials.into_iter().map(|m| MaterialData {
            base_color_texture: shift(m.base_color_texture),
            normal_texture: shift(m.normal_texture),
            emissive_texture: shift(m.emissive_texture),
            metallic_roughness_texture: shift(m.metallic_roughness_texture),
            ..m
        }));
        self.meshes.extend(other.meshes.into_iter().map(|m| MeshData {
            material: m.material.map(|k| k + mat0),
            ..m
        }));
        let first = self.instances.len();
        self.instances.extend(other.instances.into_iter().map(|i| InstanceData {
            meshes: i.meshes.iter().map(|k| k + m0).collect(),
            world: world * i.world,
            lightmap: None,
            ..i
        }));
        first..self.instances.len()
    }

    /// World-space bounds of every instance's vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut b: Option<(Vec3, Vec3)> = None;
        for inst in &self.instances {
            for &m in &inst.meshes {
                for p in &self.meshes[m].positions {
                    let q = inst.world.transform_point3(*p);
                    b = Some(b.map_or((q, q), |(lo, hi)| (lo.min(q), hi.max(q))));
                }
            }
        }
        b
    }

    /// Load a lightmapped glTF written by `kiln bake lightmap` (or any glTF whose
    /// nodes carry `extras.kiln_lightmap`), with the atlases it references.
    /// Missing normals are computed (area-weighted); missing tangents of
    /// normal-mapped primitives are generated with MikkTSpace, as the baker does.
    pub fn load_baked(gltf: &Path) -> Result<SceneData, RuntimeError> {
        let scene = kiln_scene::load(gltf).map_err(|e| RuntimeError::Format {
            path: gltf.to_path_buf(),
            message: e.to_string(),
        })?;
        let refs = crate::node_lightmaps(gltf)?;
        let dir = gltf.parent().unwrap_or(Path::new("."));
        let mut lightmaps = Vec::new();
        for (i, uri) in refs.atlases.iter().enumerate() {
            let path = dir.join(uri);
            let l1 = refs
                .directional
                .get(i)
                .cloned()
                .flatten()
                .map(|(u, m)| (dir.join(u), m));
            let lm = Lightmap::load_with(&path, l1.as_ref().map(|(p, m)| (p.as_path(), *m)))?;
            if lm.texels.iter().any(|t| t.iter().any(|v| !v.is_finite())) {
                return Err(RuntimeError::Format {
                    path,
                    message: "light map holds NaN or Inf texels".into(),
                });
            }
            if let (Some((p, _)), Some(d)) = (&l1, &lm.directional)
                && d.texels.iter().any(|t| t.iter().any(|v| !v.is_finite()))
            {
                return Err(RuntimeError::Format {
                    path: p.clone(),
                    message: "directional light map holds NaN or Inf texels".into(),
                });
            }
            let mut lm = lm;
            if let Some((uri, _)) = refs.shadowmasks.get(i).cloned().flatten() {
                lm.load_shadowmask(&dir.join(uri))?;
            }
            lightmaps.push(lm);
        }
        let mut data = Self::from_scene(&scene, &refs.nodes, lightmaps);
        // A Kiln bake's output says how it baked each light: the root list where
        // any light is not `baked`, else every light was baked.
        if refs.baked_by_kiln {
            for l in &mut data.lights {
                l.mode = l
                    .node
                    .and_then(|n| refs.light_modes.iter().find(|(k, _)| *k == n))
                    .map_or(kiln_scene::LightMode::Baked, |(_, m)| *m);
            }
        }
        if let Some(uri) = &refs.probes {
            data.probes = Some(ProbeData::load(&dir.join(uri))?);
        }
        if let Some(uri) = &refs.reflections {
            data.reflections = Some(ReflectionData::load(&dir.join(uri))?);
        }
        let channels = refs.shadowmasks.iter().flatten().next().map(|(_, c)| c.clone());
        for l in &mut data.lights {
            l.shadowmask = channels
                .as_ref()
                .and_then(|c| c.iter().position(|n| *n == l.name))
                .map(|k| k as u8);
        }
        data.validate().map_err(|message| RuntimeError::Format {
            path: gltf.to_path_buf(),
            message,
        })?;
        Ok(data)
    }

    /// Convert an imported scene; `nodes` binds light maps to glTF nodes.
    pub fn from_scene(scene: &kiln_scene::Scene, nodes: &[crate::NodeLightmap], lightmaps: Vec<Lightmap>) -> SceneData {
        let images = scene.textures.iter().map(ImageData::of_texture).collect();
        let materials = scene
            .materials
            .iter()
            .map(|m| MaterialData {
                base_color: m.base_color,
                base_color_texture: m.base_color_texture.map(|t| t.texture),
                normal_texture: m.normal_texture.map(|t| t.texture),
                normal_scale: m.normal_scale,
                emissive: m.emissive,
                emissive_texture: m.emissive_texture.map(|t| t.texture),
                double_sided: m.double_sided,
                alpha_cutoff: match m.alpha_mode {
                    kiln_scene::AlphaMode::Mask { cutoff } => Some(cutoff),
                    _ => None,
                },
                blend: m.alpha_mode == kiln_scene::AlphaMode::Blend,
                metallic: m.metallic,
                roughness: m.roughness,
                metallic_roughness_texture: m.metallic_roughness_texture.map(|t| t.texture),
            })
            .collect();
        let mut meshes = Vec::new();
        let mut mesh_prims = Vec::new();
        for mesh in &scene.meshes {
            let mut ids = Vec::new();
            for p in &mesh.primitives {
                if p.triangles.is_empty() {
                    continue;
                }
                let normal_mapped = p
                    .material
                    .and_then(|m| scene.materials.get(m))
                    .is_some_and(|m| m.normal_texture.is_some());
                ids.push(meshes.len());
                meshes.push(mesh_data(p, normal_mapped));
            }
            mesh_prims.push(ids);
        }
        let instances = scene
            .instances
            .iter()
            .map(|i| InstanceData {
                name: i.name.clone(),
                meshes: mesh_prims[i.mesh].clone(),
                world: i.world.as_mat4(),
                lightmap: nodes.iter().find(|n| n.node == i.node).map(|n| LightmapRef {
                    atlas: n.atlas,
                    scale_offset: n.scale_offset,
                }),
            })
            .collect();
        let cameras = scene
            .cameras
            .iter()
            .map(|c| CameraData {
                world: c.world.as_mat4(),
                yfov: c.yfov,
                znear: c.znear,
                zfar: c.zfar,
            })
            .collect();
        let lights = scene
            .lights
            .iter()
            .map(|l| LightData {
                name: l.name.clone(),
                node: l.node,
                mode: l.mode,
                kind: l.kind,
                color: l.color * l.intensity,
                position: l.position.as_vec3(),
                direction: l.direction.as_vec3().normalize_or(Vec3::NEG_Y),
                range: l.range,
                shadowmask: None,
            })
            .collect();
        SceneData {
            meshes,
            materials,
            images,
            lightmaps,
            instances,
            cameras,
            lights,
            probes: None,
            reflections: None,
        }
    }
}

/// A primitive as GPU vertex data. A normal-mapped primitive without TANGENT gets
/// MikkTSpace tangents per face corner, so it is unwelded.
fn mesh_data(p: &kiln_scene::Primitive, normal_mapped: bool) -> MeshData {
    let normals = p.normals.clone().unwrap_or_else(|| smooth_normals(p));
    let n = p.positions.len();
    let uv0 = p.uv0.clone().unwrap_or_else(|| vec![Vec2::ZERO; n]);
    let uv1 = p.uv1.clone().unwrap_or_else(|| vec![Vec2::ZERO; n]);
    let generated = (normal_mapped && p.tangents.is_none())
        .then(|| {
            let with_normals = kiln_scene::Primitive {
                normals: Some(normals.clone()),
                ..p.clone()
            };
            kiln_scene::tangent::mikktspace(&with_normals)
        })
        .flatten();
    if let Some(corner) = generated {
        let mut m = MeshData {
            material: p.material,
            ..Default::default()
        };
        for (f, t) in p.triangles.iter().enumerate() {
            for (k, &v) in t.iter().enumerate() {
                let v = v as usize;
                m.positions.push(p.positions[v]);
                m.normals.push(normals[v]);
                m.tangents.push(Vec4::from_array(corner[f * 3 + k]));
                m.uv0.push(uv0[v]);
                m.uv1.push(uv1[v]);
                m.indices.push(m.indices.len() as u32);
            }
        }
        return m;
    }
    MeshData {
        positions: p.positions.clone(),
        normals,
        tangents: p
            .tangents
            .clone()
            .unwrap_or_else(|| vec![Vec4::new(1.0, 0.0, 0.0, 1.0); n]),
        uv0,
        uv1,
        indices: p.triangles.iter().flatten().copied().collect(),
        material: p.material,
    }
}

/// Area-weighted vertex normals (the cross products' lengths are twice the areas).
fn smooth_normals(p: &kiln_scene::Primitive) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; p.positions.len()];
    for t in &p.triangles {
        let [a, b, c] = t.map(|i| p.positions[i as usize]);
        let f = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += f;
        }
    }
    n.into_iter().map(|v| v.normalize_or(Vec3::Y)).collect()
}
