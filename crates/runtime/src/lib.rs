//! Kiln runtime: what a game links to use baked light maps.
//!
//! This part reads Kiln's bake output contract (docs/CONVENTIONS.md, "Bake
//! output") without depending on the baker: the atlases (`lightmap-<i>.exr`,
//! RGBA f32, RGB = E/π, A = validity) and, per glTF node, the atlas index and
//! `scale_offset` that map TEXCOORD_1 into it. Shading is
//! `base_color × lightmap + emission`, with the light map sampled bilinearly at
//! `TEXCOORD_1 × (sx, sy) + (ox, oy)`; [`shade`] and [`Lightmap::sample_bilinear`]
//! are the CPU definitions the GPU pass must match.
//!
//! The GPU side, one module per step: [`scene`] (plain data, and the loader for
//! Kiln's bake output), [`camera`], [`mips`] (MIP chains), [`gpu`] (pipelines,
//! upload, draws into the caller's render pass, WGSL in `src/shaders/`),
//! [`shadow`] (shadow-map cascades and spot maps for the realtime lights),
//! [`offscreen`] (headless rendering for `kiln preview` and tests) and
//! [`reference`](mod@reference) (the CPU definition of the same image, for tests).

#![deny(rustdoc::broken_intra_doc_links)]

pub mod camera;
pub mod gpu;
pub mod mips;
pub mod offscreen;
pub mod reference;
mod reflection;
pub mod scene;
pub mod shadow;

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RuntimeError {
    #[error("{path}: cannot read: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A scene handed to the GPU pass is inconsistent (see `SceneData::validate`).
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// No usable graphics adapter, or the GPU failed.
    #[error("GPU: {0}")]
    Gpu(String),
}

/// One light-map atlas in linear float RGBA, top row first.
#[derive(Debug, Clone)]
pub struct Lightmap {
    pub width: usize,
    pub height: usize,
    pub texels: Vec<[f32; 4]>,
    /// Its directional L1 image, when the bake wrote one (`--directional`).
    pub directional: Option<DirectionalMap>,
    /// Its shadow mask (`--mixed shadowmask`) in the atlas's layout, top row
    /// first: channel k the unoccluded fraction (0..=1, 8-bit steps) of mixed
    /// light k.
    pub shadowmask: Option<Vec<[f32; 4]>>,
}

/// How a directional light map stores L1 (docs/CONVENTIONS.md, "Directional
/// light maps").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DirectionalMode {
    /// One layer: RGB = the luminance's L1 vector (world space).
    MonoSh,
    /// Three layers stacked vertically: layer k holds component k (x, y, z) of
    /// the red, green and blue L1 vectors.
    Sh,
}

impl DirectionalMode {
    pub fn parse(s: &str) -> Option<DirectionalMode> {
        match s {
            "mono-sh" => Some(DirectionalMode::MonoSh),
            "sh" => Some(DirectionalMode::Sh),
            _ => None,
        }
    }

    pub fn layers(self) -> usize {
        match self {
            DirectionalMode::MonoSh => 1,
            DirectionalMode::Sh => 3,
        }
    }
}

/// A directional light map's L1 image: `layers` images of the atlas's size
/// stacked vertically, top row first.
#[derive(Debug, Clone)]
pub struct DirectionalMap {
    pub mode: DirectionalMode,
    pub texels: Vec<[f32; 4]>,
}

/// Rec. 709 luminance weights, as the baker's `mono-sh` uses.
pub const LUMINANCE: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// Above this ratio of the light along the mapped normal to the light along the
/// surface normal, the directional lobe is clipped (a light 83° off the normal).
pub const MAX_DIRECTIONAL_GAIN: f32 = 8.0;

/// E(n′)/π of one channel from its L0 and L1 (docs/CONVENTIONS.md, "Directional
/// light maps"): `n` is the surface's normal (the interpolated vertex normal),
/// `np` the normal-mapped one, both unit.
///
/// The texel's cosine-weighted moments are explained as a uniform sky over the
/// surface's hemisphere (L0 share L0 − w, first moment ⅔(L0 − w)·n) plus one
/// distant light from direction d (share w, moment w·d), which fits any
/// (L0, L1) with |L1| ≤ L0 exactly: with a = L1·n, b = |L1 − a·n| and
/// A = a − ⅔L0, w = 0.3·(4A + √(36A² + 20b²)). Then
/// E(n′)/π = (L0 − w)·(1 + n·n′)/2 + w·max(0, n′·d)/(n·d).
/// It is exact for a uniform sky and for a single light, never negative, and
/// returns L0 itself at n′ = n (up to rounding).
pub fn directional_irradiance(l0: f32, l1: glam::Vec3, n: glam::Vec3, np: glam::Vec3) -> f32 {
    if l0 <= 0.0 {
        return l0.max(0.0);
    }
    let a = l1.dot(n);
    let b = (l1 - n * a).length();
    let big_a = a - (2.0 / 3.0) * l0;
    let w = (0.3 * (4.0 * big_a + (36.0 * big_a * big_a + 20.0 * b * b).sqrt())).clamp(0.0, l0);
    let sky = (l0 - w) * 0.5 * (1.0 + n.dot(np));
    // w·d = L1 − ⅔(L0 − w)·n.
    let d = l1 - n * ((2.0 / 3.0) * (l0 - w));
    let along_n = d.dot(n);
    let gain = if along_n > 0.0 {
        (d.dot(np).max(0.0) / along_n).min(MAX_DIRECTIONAL_GAIN)
    } else {
        0.0
    };
    sky.max(0.0) + w * gain
}

/// E(n′)/π, RGB, of a light-map sample: `l0` the light map's RGB, `l1[c]` the
/// L1 vector of channel c (for `mono-sh`, pass [`mono_l1`]'s).
pub fn shade_directional(l0: [f32; 3], l1: [glam::Vec3; 3], n: glam::Vec3, np: glam::Vec3) -> [f32; 3] {
    std::array::from_fn(|c| directional_irradiance(l0[c], l1[c], n, np))
}

/// Per channel L1 of a `mono-sh` sample: each channel's L0 times the luminance's
/// L1 over the luminance's L0.
pub fn mono_l1(l0: [f32; 3], l1_y: glam::Vec3) -> [glam::Vec3; 3] {
    let y = l0[0] * LUMINANCE[0] + l0[1] * LUMINANCE[1] + l0[2] * LUMINANCE[2];
    let k = if y > 0.0 { l1_y / y } else { glam::Vec3::ZERO };
    l0.map(|c| k * c)
}

impl Lightmap {
    /// Read a Kiln light-map EXR.
    pub fn load(path: &Path) -> Result<Lightmap, RuntimeError> {
        if !path.exists() {
            return Err(RuntimeError::Io {
                path: path.to_path_buf(),
                error: std::io::ErrorKind::NotFound.into(),
            });
        }
        let (width, height, texels) = kiln_scene::io::read_exr_rgba(path).map_err(|message| RuntimeError::Format {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(Lightmap {
            width,
            height,
            texels,
            directional: None,
            shadowmask: None,
        })
    }

    /// Attach the shadow mask at `path` (a PNG as large as the atlas; its size
    /// is read and checked before it is decoded).
    pub fn load_shadowmask(&mut self, path: &Path) -> Result<(), RuntimeError> {
        let bad = |message: String| RuntimeError::Format {
            path: path.to_path_buf(),
            message,
        };
        let open = || {
            image::ImageReader::open(path)
                .map_err(|error| RuntimeError::Io {
                    path: path.to_path_buf(),
                    error,
                })?
                .with_guessed_format()
                .map_err(|error| RuntimeError::Io {
                    path: path.to_path_buf(),
                    error,
                })
        };
        let (w, h) = open()?.into_dimensions().map_err(|e| bad(e.to_string()))?;
        if (w as usize, h as usize) != (self.width, self.height) {
            return Err(bad(format!(
                "shadow mask is {w}×{h}, its atlas {}×{}",
                self.width, self.height
            )));
        }
        let img = open()?.decode().map_err(|e| bad(e.to_string()))?.into_rgba8();
        self.shadowmask = Some(img.pixels().map(|p| p.0.map(|v| v as f32 / 255.0)).collect());
        Ok(())
    }

    /// The shadow mask's value (0..=1) of `channel` at atlas uv, bilinear as the
    /// GPU filters it; 1 without a mask.
    pub fn sample_shadowmask(&self, u: f32, v: f32, channel: usize) -> f32 {
        self.shadowmask
            .as_ref()
            .map_or(1.0, |m| bilinear(self.width, self.height, m, u, v)[channel.min(3)])
    }

    /// Read a light map and, with `dir`, its directional L1 image (which must
    /// be as wide as the atlas and `mode.layers()` times as tall).
    pub fn load_with(path: &Path, dir: Option<(&Path, DirectionalMode)>) -> Result<Lightmap, RuntimeError> {
        let mut lm = Lightmap::load(path)?;
        if let Some((p, mode)) = dir {
            let l1 = Lightmap::load(p)?;
            if l1.width != lm.width || l1.height != lm.height * mode.layers() {
                return Err(RuntimeError::Format {
                    path: p.to_path_buf(),
                    message: format!(
                        "is {}×{}, not {} layers of its atlas's {}×{}",
                        l1.width,
                        l1.height,
                        mode.layers(),
                        lm.width,
                        lm.height
                    ),
                });
            }
            lm.directional = Some(DirectionalMap {
                mode,
                texels: l1.texels,
            });
        }
        Ok(lm)
    }

    pub fn texel(&self, x: usize, y: usize) -> [f32; 4] {
        self.texels[y * self.width + x]
    }

    /// Bilinear lookup at atlas uv (origin top-left, clamp to edge), as the GPU
    /// sampler does it: texel centres at ((x + 0.5)/W, (y + 0.5)/H).
    pub fn sample_bilinear(&self, u: f32, v: f32) -> [f32; 4] {
        bilinear(self.width, self.height, &self.texels, u, v)
    }

    /// The L1 vector of each channel at atlas uv, bilinear within each layer
    /// (v clamped to its layer's texel centres, so no layer reads the next),
    /// given the light map's RGB there; None without a directional image.
    pub fn sample_l1(&self, u: f32, v: f32, l0: [f32; 3]) -> Option<[glam::Vec3; 3]> {
        let d = self.directional.as_ref()?;
        let layers = d.mode.layers();
        let h = self.height as f32;
        let v = v.clamp(0.5 / h, 1.0 - 0.5 / h);
        let layer = |k: usize| {
            let t = bilinear(
                self.width,
                self.height * layers,
                &d.texels,
                u,
                (v + k as f32) / layers as f32,
            );
            glam::Vec3::new(t[0], t[1], t[2])
        };
        Some(match d.mode {
            DirectionalMode::MonoSh => mono_l1(l0, layer(0)),
            DirectionalMode::Sh => {
                let (x, y, z) = (layer(0), layer(1), layer(2));
                std::array::from_fn(|c| glam::Vec3::new(x[c], y[c], z[c]))
            }
        })
    }
}

/// Bilinear lookup in a `w`×`h` image at uv, clamp to edge.
fn bilinear(w: usize, h: usize, texels: &[[f32; 4]], u: f32, v: f32) -> [f32; 4] {
    let x = (u * w as f32 - 0.5).clamp(0.0, (w - 1) as f32);
    let y = (v * h as f32 - 0.5).clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |x: usize, y: usize| texels[y * w + x];
    let lerp = |a: [f32; 4], b: [f32; 4], t: f32| std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t);
    lerp(lerp(at(x0, y0), at(x1, y0), fx), lerp(at(x0, y1), at(x1, y1), fx), fy)
}

/// How one glTF node reads its light map.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeLightmap {
    pub node: usize,
    pub name: String,
    pub atlas: usize,
    /// (sx, sy, ox, oy): atlas uv = TEXCOORD_1 × (sx, sy) + (ox, oy).
    pub scale_offset: [f32; 4],
}

impl NodeLightmap {
    pub fn atlas_uv(&self, uv1: [f32; 2]) -> [f32; 2] {
        let s = self.scale_offset;
        [uv1[0] * s[0] + s[2], uv1[1] * s[1] + s[3]]
    }
}

/// A bake directory: its light maps and the lightmapped glTF's node table.
#[derive(Debug, Clone)]
pub struct Bake {
    pub dir: PathBuf,
    pub gltf: PathBuf,
    pub atlases: Vec<Lightmap>,
    pub nodes: Vec<NodeLightmap>,
    /// The parsed bake.json.
    pub manifest: serde_json::Value,
}

fn read_json(path: &Path) -> Result<serde_json::Value, RuntimeError> {
    let bytes = std::fs::read(path).map_err(|error| RuntimeError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| RuntimeError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

impl Bake {
    /// Load the bake in `dir` (written by `kiln bake lightmap --out dir`).
    pub fn load(dir: &Path) -> Result<Bake, RuntimeError> {
        let manifest_path = dir.join("bake.json");
        let manifest = read_json(&manifest_path)?;
        let bad = |message: &str| RuntimeError::Format {
            path: manifest_path.clone(),
            message: message.into(),
        };
        let stem = Path::new(manifest["scene"].as_str().ok_or_else(|| bad("no scene"))?)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let gltf = dir.join(format!("{stem}.gltf"));
        let refs = node_lightmaps(&gltf)?;
        let atlases = manifest["atlases"]
            .as_array()
            .ok_or_else(|| bad("no atlases"))?
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let file = a["file"].as_str().ok_or_else(|| bad("atlas without file"))?;
                // The mode from the glTF's extras, the file from bake.json.
                let mode = refs.directional.get(i).cloned().flatten().map(|(_, m)| m);
                let l1 = match (a["directional"].as_str(), mode) {
                    (Some(f), Some(m)) => Some((dir.join(f), m)),
                    (None, None) => None,
                    _ => return Err(bad("bake.json and the glTF disagree on a directional atlas")),
                };
                Lightmap::load_with(&dir.join(file), l1.as_ref().map(|(p, m)| (p.as_path(), *m)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(n) = refs.nodes.iter().find(|n| n.atlas >= atlases.len()) {
            return Err(RuntimeError::Format {
                path: gltf.clone(),
                message: format!("node {}: atlas {} does not exist", n.node, n.atlas),
            });
        }
        let nodes = refs.nodes;
        Ok(Bake {
            dir: dir.to_path_buf(),
            gltf,
            atlases,
            nodes,
            manifest,
        })
    }

    pub fn node(&self, name: &str) -> Option<&NodeLightmap> {
        self.nodes.iter().find(|n| n.name == name)
    }
}

/// The light-map references of a lightmapped glTF.
#[derive(Debug, Clone, Default)]
pub struct NodeLightmaps {
    pub nodes: Vec<NodeLightmap>,
    /// URI of each atlas, relative to the glTF (root `extras.kiln_lightmaps.atlases`).
    pub atlases: Vec<String>,
    /// Per atlas, its directional L1 image's URI and mode (`atlases[i].directional`).
    pub directional: Vec<Option<(String, DirectionalMode)>>,
    /// Per atlas, its shadow mask's URI and channels, light names
    /// (`atlases[i].shadowmask`).
    pub shadowmasks: Vec<Option<(String, Vec<String>)>>,
    /// The bake mode of each light, by glTF node (root `kiln_lightmaps.lights`;
    /// written when any light is not `baked`).
    pub light_modes: Vec<(usize, kiln_scene::LightMode)>,
    /// Whether the glTF has a root `extras.kiln_lightmaps` (a Kiln bake's output).
    pub baked_by_kiln: bool,
    /// URI of the bake's light probes (root `kiln_lightmaps.probes.uri`).
    pub probes: Option<String>,
    /// URI of the bake's reflection probes (root `kiln_lightmaps.reflections.uri`).
    pub reflections: Option<String>,
}

/// Root `kiln_lightmaps.lights`: each light's bake mode by glTF node.
fn light_modes(lights: &serde_json::Value) -> Result<Vec<(usize, kiln_scene::LightMode)>, String> {
    let mut out = Vec::new();
    for l in lights.as_array().into_iter().flatten() {
        let node = l["node"].as_u64().map(|n| n as usize);
        let mode = l["mode"].as_str().and_then(kiln_scene::LightMode::parse);
        match (node, mode) {
            (Some(n), Some(m)) => out.push((n, m)),
            (None, _) => {}
            (_, None) => {
                return Err(format!(
                    "extras.kiln_lightmaps.lights: light {:?} has no mode baked, mixed or realtime",
                    l["name"]
                ));
            }
        }
    }
    Ok(out)
}

/// An atlas's `shadowmask` object: (uri, channel light names), None when absent.
fn shadowmask_ref(m: &serde_json::Value) -> Result<Option<(String, Vec<String>)>, String> {
    if m.is_null() {
        return Ok(None);
    }
    let uri = m["uri"].as_str();
    let channels: Option<Vec<String>> = m["channels"]
        .as_array()
        .and_then(|c| c.iter().map(|v| v.as_str().map(String::from)).collect());
    match (uri, channels) {
        (Some(u), Some(c)) if c.len() <= 4 => Ok(Some((u.to_string(), c))),
        _ => Err("extras.kiln_lightmaps.atlases: shadowmask needs a uri and at most 4 channel names".into()),
    }
}

/// Read `extras.kiln_lightmap` of every node and the atlas list of a lightmapped glTF.
pub fn node_lightmaps(gltf: &Path) -> Result<NodeLightmaps, RuntimeError> {
    let doc = if gltf.extension().is_some_and(|e| e.eq_ignore_ascii_case("glb")) {
        let bytes = std::fs::read(gltf).map_err(|error| RuntimeError::Io {
            path: gltf.to_path_buf(),
            error,
        })?;
        let glb = kiln_scene::io::glb_json(&bytes).map_err(|e| RuntimeError::Format {
            path: gltf.to_path_buf(),
            message: format!("not a GLB file: {e}"),
        })?;
        serde_json::from_slice(&glb).map_err(|e| RuntimeError::Format {
            path: gltf.to_path_buf(),
            message: e.to_string(),
        })?
    } else {
        read_json(gltf)?
    };
    let bad = |message: String| RuntimeError::Format {
        path: gltf.to_path_buf(),
        message,
    };
    let mut out = NodeLightmaps {
        baked_by_kiln: doc["extras"]["kiln_lightmaps"].is_object(),
        probes: doc["extras"]["kiln_lightmaps"]["probes"]["uri"]
            .as_str()
            .map(String::from),
        reflections: doc["extras"]["kiln_lightmaps"]["reflections"]["uri"]
            .as_str()
            .map(String::from),
        ..Default::default()
    };
    out.light_modes = light_modes(&doc["extras"]["kiln_lightmaps"]["lights"]).map_err(bad)?;
    for a in doc["extras"]["kiln_lightmaps"]["atlases"]
        .as_array()
        .into_iter()
        .flatten()
    {
        out.atlases.push(
            a["uri"]
                .as_str()
                .ok_or_else(|| bad("extras.kiln_lightmaps.atlases: an atlas without uri".into()))?
                .to_string(),
        );
        let d = &a["directional"];
        out.directional.push(if d.is_null() {
            None
        } else {
            let uri = d["uri"].as_str();
            let mode = d["mode"].as_str().and_then(DirectionalMode::parse);
            match (uri, mode) {
                (Some(u), Some(m)) => Some((u.to_string(), m)),
                _ => {
                    return Err(bad(
                        "extras.kiln_lightmaps.atlases: directional needs a uri and a mode (mono-sh or sh)".into(),
                    ));
                }
            }
        });
        out.shadowmasks.push(shadowmask_ref(&a["shadowmask"]).map_err(bad)?);
    }
    for (i, n) in doc["nodes"].as_array().into_iter().flatten().enumerate() {
        let lm = &n["extras"]["kiln_lightmap"];
        if lm.is_null() {
            continue;
        }
        let so = lm["scale_offset"]
            .as_array()
            .filter(|a| a.len() == 4)
            .ok_or_else(|| bad(format!("node {i}: kiln_lightmap.scale_offset is not 4 numbers")))?;
        let atlas = lm["atlas"].as_u64().unwrap_or(u64::MAX) as usize;
        if !out.atlases.is_empty() && atlas >= out.atlases.len() {
            return Err(bad(format!("node {i}: atlas {atlas} does not exist")));
        }
        out.nodes.push(NodeLightmap {
            node: i,
            name: n["name"].as_str().unwrap_or_default().to_string(),
            atlas,
            scale_offset: std::array::from_fn(|k| so[k].as_f64().unwrap_or(0.0) as f32),
        });
    }
    Ok(out)
}

/// The light-mapped shading the runtime pass computes: base_color × lightmap + emission.
pub fn shade(base_color: [f32; 3], lightmap: [f32; 3], emission: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| base_color[i] * lightmap[i] + emission[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    use glam::Vec3;

    /// Geomerics' non-negative L1 reading (Probulator's
    /// `IrradianceSHNonNegative`, as Bakery and Godot use), applied to the
    /// cosine-weighted moments and scaled to return L0 at the surface normal.
    fn geomerics(l0: f32, l1: Vec3, n: Vec3, np: Vec3) -> f32 {
        let e = |m: Vec3| {
            let r = (l1.length() / l0).min(1.0);
            let q = 0.5 * (1.0 + l1.normalize_or_zero().dot(m));
            let p = 1.0 + 2.0 * r;
            let a = (1.0 - r) / (1.0 + r);
            a + (1.0 - a) * (p + 1.0) * q.max(0.0).powf(p)
        };
        l0 * e(np) / e(n)
    }

    /// The linear L1 reading, clamped: exact for a uniform sky.
    fn linear(l0: f32, l1: Vec3, n: Vec3, np: Vec3) -> f32 {
        (l0 + 0.75 * l1.dot(np - n)).max(0.0)
    }

    /// Cosine-weighted moments (L0, L1) of a uniform sky L over the hemisphere
    /// of n plus suns (direction, E⊥/π), and the exact E(n′)/π.
    fn lighting(sky: f32, suns: &[(Vec3, f32)], n: Vec3) -> (f32, Vec3, impl Fn(Vec3) -> f32 + use<>) {
        let mut l0 = sky;
        let mut l1 = n * (2.0 / 3.0 * sky);
        for &(d, e) in suns {
            l0 += e * d.dot(n);
            l1 += d * (e * d.dot(n));
        }
        let suns = suns.to_vec();
        let exact = move |np: Vec3| {
            sky * 0.5 * (1.0 + n.dot(np)) + suns.iter().map(|&(d, e)| e * d.dot(np).max(0.0)).sum::<f32>()
        };
        (l0, l1, exact)
    }

    #[test]
    fn the_reconstruction_is_exact_for_a_sky_and_a_sun_and_beats_the_others() {
        // Tilts of ±15°, ±30°, ±60° in the plane of the sun. Per case, the worst
        // error of each reading relative to L0: the fit (sky + one light) must be
        // exact (≤ 1e-4, f32 rounding) where the light is a sky plus one sun, and
        // so beat the linear and the Geomerics readings there. On two suns no
        // reading is exact.
        let n = Vec3::Y;
        let tilt = |deg: f32| Vec3::new(deg.to_radians().sin(), deg.to_radians().cos(), 0.0);
        let at45 = tilt(45.0);
        // (name, sky L, suns as (direction, E⊥/π)), as `lighting` takes them.
        type Case = (&'static str, f32, Vec<(Vec3, f32)>);
        let cases: [Case; 4] = [
            ("sky", 1.0, vec![]),
            ("sun at 45°", 0.0, vec![(at45, 1.0)]),
            ("sky + sun", 0.4, vec![(at45, 1.0)]),
            ("two suns", 0.2, vec![(at45, 1.0), (tilt(-60.0), 0.5)]),
        ];
        for (name, sky, suns) in cases {
            let (l0, l1, exact) = lighting(sky, &suns, n);
            let worst = |f: &dyn Fn(f32, Vec3, Vec3, Vec3) -> f32| {
                [-60.0f32, -30.0, -15.0, 0.0, 15.0, 30.0, 60.0]
                    .iter()
                    .map(|&d| {
                        let np = tilt(d);
                        (f(l0, l1, n, np) - exact(np)).abs() / l0
                    })
                    .fold(0.0f32, f32::max)
            };
            let (fit, lin, geo) = (worst(&directional_irradiance), worst(&linear), worst(&geomerics));
            eprintln!("{name}: fit {fit:.4}, linear {lin:.4}, Geomerics {geo:.4}");
            if suns.len() < 2 {
                assert!(fit < 1e-4, "{name}: the fit is exact ({fit})");
                assert!(
                    fit <= lin.min(geo) + 1e-6,
                    "{name}: fit {fit}, linear {lin}, Geomerics {geo}"
                );
            } else {
                // Outside the model (suns 105° apart): 0.110 against linear's
                // 0.083 and Geomerics' 0.221; bounded here so a change shows.
                assert!(
                    fit < 0.12 && fit < geo,
                    "{name}: fit {fit}, linear {lin}, Geomerics {geo}"
                );
            }
            // At the surface normal every reading returns L0.
            assert!((directional_irradiance(l0, l1, n, n) - l0).abs() <= 1e-6 * l0);
        }
    }

    #[test]
    fn mono_sh_shares_one_direction_and_sh_keeps_one_per_channel() {
        // A red sun 45° to one side, a blue one 45° to the other (a red wall's
        // bounce against a blue window): per channel one light, so `sh` is
        // exact; `mono-sh` lights both channels from the luminance's mean
        // direction. At a 30° tilt towards the red sun: its error per channel,
        // relative to L0, measured 0.20 (red) and 0.51 (blue).
        let n = Vec3::Y;
        let tilt = |deg: f32| Vec3::new(deg.to_radians().sin(), deg.to_radians().cos(), 0.0);
        let (red, blue) = (tilt(45.0), tilt(-45.0));
        let np = tilt(30.0);
        let (l0r, l1r, er) = lighting(0.0, &[(red, 1.0)], n);
        let (l0b, l1b, eb) = lighting(0.0, &[(blue, 1.0)], n);
        let l0 = [l0r, 0.0, l0b];
        let sh = shade_directional(l0, [l1r, Vec3::ZERO, l1b], n, np);
        let l1_y = l1r * LUMINANCE[0] + l1b * LUMINANCE[2];
        let mono = shade_directional(l0, mono_l1(l0, l1_y), n, np);
        let (want_r, want_b) = (er(np), eb(np));
        assert!((sh[0] - want_r).abs() < 1e-5 && (sh[2] - want_b).abs() < 1e-5, "{sh:?}");
        let (mr, mb) = ((mono[0] - want_r).abs() / l0r, (mono[2] - want_b).abs() / l0b);
        eprintln!("mono-sh errors: red {mr:.3}, blue {mb:.3} (sh exact)");
        assert!(mr > 0.1 && mb > 0.1, "mono-sh cannot be exact here: {mr} {mb}");
    }

    #[test]
    fn a_dark_texel_and_a_grazing_light_stay_finite() {
        let n = Vec3::Y;
        assert_eq!(directional_irradiance(0.0, Vec3::ZERO, n, Vec3::X), 0.0);
        assert_eq!(mono_l1([0.0; 3], Vec3::ZERO), [Vec3::ZERO; 3]);
        // A light 89.9° off the normal, tilted towards it: clipped at the gain cap.
        let d = Vec3::new(89.9f32.to_radians().sin(), 89.9f32.to_radians().cos(), 0.0);
        let v = directional_irradiance(1e-3, d * 1e-3, n, Vec3::X);
        assert!(v.is_finite() && v <= 1e-3 * MAX_DIRECTIONAL_GAIN * 1.0001, "{v}");
    }

    #[test]
    fn bilinear_matches_texel_centres_and_midpoints() {
        let lm = Lightmap {
            width: 2,
            height: 1,
            texels: vec![[0.0; 4], [1.0, 2.0, 3.0, 1.0]],
            directional: None,
            shadowmask: None,
        };
        assert_eq!(lm.sample_bilinear(0.25, 0.5), [0.0; 4]);
        assert_eq!(lm.sample_bilinear(0.75, 0.5), [1.0, 2.0, 3.0, 1.0]);
        assert_eq!(lm.sample_bilinear(0.5, 0.5), [0.5, 1.0, 1.5, 0.5]);
        assert_eq!(
            shade([0.5, 1.0, 0.0], [2.0, 2.0, 2.0], [0.1, 0.0, 0.0]),
            [1.1, 2.0, 0.0]
        );
    }
}
