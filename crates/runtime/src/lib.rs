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
//! [`offscreen`] (headless rendering for `kiln preview` and tests) and
//! [`reference`](mod@reference) (the CPU definition of the same image, for tests).

#![deny(rustdoc::broken_intra_doc_links)]

pub mod camera;
pub mod gpu;
pub mod mips;
pub mod offscreen;
pub mod reference;
pub mod scene;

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
        Ok(Lightmap { width, height, texels })
    }

    pub fn texel(&self, x: usize, y: usize) -> [f32; 4] {
        self.texels[y * self.width + x]
    }

    /// Bilinear lookup at atlas uv (origin top-left, clamp to edge), as the GPU
    /// sampler does it: texel centres at ((x + 0.5)/W, (y + 0.5)/H).
    pub fn sample_bilinear(&self, u: f32, v: f32) -> [f32; 4] {
        let x = (u * self.width as f32 - 0.5).clamp(0.0, (self.width - 1) as f32);
        let y = (v * self.height as f32 - 0.5).clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let lerp = |a: [f32; 4], b: [f32; 4], t: f32| std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t);
        lerp(
            lerp(self.texel(x0, y0), self.texel(x1, y0), fx),
            lerp(self.texel(x0, y1), self.texel(x1, y1), fx),
            fy,
        )
    }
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
        let atlases = manifest["atlases"]
            .as_array()
            .ok_or_else(|| bad("no atlases"))?
            .iter()
            .map(|a| {
                let file = a["file"].as_str().ok_or_else(|| bad("atlas without file"))?;
                Lightmap::load(&dir.join(file))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let stem = Path::new(manifest["scene"].as_str().ok_or_else(|| bad("no scene"))?)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let gltf = dir.join(format!("{stem}.gltf"));
        let refs = node_lightmaps(&gltf)?;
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
    let mut out = NodeLightmaps::default();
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

    #[test]
    fn bilinear_matches_texel_centres_and_midpoints() {
        let lm = Lightmap {
            width: 2,
            height: 1,
            texels: vec![[0.0; 4], [1.0, 2.0, 3.0, 1.0]],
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
