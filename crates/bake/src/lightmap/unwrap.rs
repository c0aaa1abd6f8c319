//! Generated light-map UVs for meshes that have no TEXCOORD_1.
//!
//! This is the one module that knows about `uvunwrap` (pure Rust, xatlas-like:
//! segmentation, LSCM + ARAP parameterisation, shape packing; deterministic on any
//! thread count). Each mesh is unwrapped once, all its primitives together (charts
//! never cross primitives: they are its face materials). Every instance gets its
//! own rectangle, sized by the node's scale so all instances share one texel
//! density; the rectangle becomes the node's `scale_offset`. Vertices on chart seams
//! are split, so each generated primitive carries `xref`: the input vertex each
//! new vertex copies its attributes from.

use crate::BakeError;
use crate::io::gltf_rewrite;
use crate::texel::placement::Placement;
use glam::{DMat3, Vec2};
use kiln_scene::{Primitive, Scene};

/// How generated layouts are sized.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Density {
    /// Everything into one `resolution`² atlas at the highest density that fits.
    Fit { resolution: u32 },
    /// Texels per world unit, on atlases of at most `max_resolution`²; `help`
    /// names the flags that set them, for the error when a mesh cannot fit.
    Fixed {
        texels_per_unit: f32,
        max_resolution: u32,
        help: &'static str,
    },
}

/// How generated layouts are packed: the free texels around each chart and
/// the packer (the settings' `padding` and `packing`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pack {
    pub padding: u32,
    pub packing: Packing,
}

impl Pack {
    pub fn of(settings: &super::settings::LightmapSettings) -> Pack {
        Pack {
            padding: settings.padding,
            packing: settings.packing,
        }
    }
}

pub use super::settings::Packing;
pub use crate::io::gltf_rewrite::GeneratedPrimitive;

impl Generated {
    /// What the glTF writer needs to rewrite the generated primitives.
    pub fn rewrite(&self) -> gltf_rewrite::Rewrite<'_> {
        gltf_rewrite::Rewrite {
            scene: &self.scene,
            primitives: &self.primitives,
            clones: &[],
        }
    }
}

/// The generated layouts of a scene.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The scene with generated primitives in place (split vertices, TEXCOORD_1 set).
    pub scene: Scene,
    /// `(mesh, primitive)` → what was generated for it.
    pub primitives: Vec<((usize, usize), GeneratedPrimitive)>,
    /// Placements of the instances of generated meshes; atlas indices start at `first_atlas`.
    pub placements: Vec<Placement>,
    pub atlases: u32,
    /// Width and height of every generated atlas.
    pub atlas_size: u32,
    pub charts: u32,
    pub texels_per_unit: f32,
}

/// Meshes drawn by some receiving instance (`receive[i]`) that lack TEXCOORD_1 on
/// a primitive with triangles.
pub fn meshes_needing_uvs(scene: &Scene, receive: &[bool]) -> Vec<usize> {
    let mut v = all_meshes(scene, receive);
    v.retain(|&m| {
        scene.meshes[m]
            .primitives
            .iter()
            .any(|p| p.uv1.is_none() && !p.triangles.is_empty())
    });
    v
}

/// Meshes drawn by some receiving instance whose authored TEXCOORD_1 has no area
/// on some primitive: every triangle's uv area under 10⁻¹² (a thousandth of one
/// texel of a 16384² atlas), as when an exporter collapsed a layout onto a line.
/// Such a layout covers no texel, so those meshes get generated UVs.
pub fn meshes_with_flat_uv1(scene: &Scene, receive: &[bool]) -> Vec<usize> {
    let mut v = all_meshes(scene, receive);
    v.retain(|&m| {
        scene.meshes[m].primitives.iter().any(|p| {
            p.uv1.as_ref().is_some_and(|uv| {
                !p.triangles.is_empty()
                    && p.triangles.iter().all(|t| {
                        let [a, b, c] = t.map(|i| uv[i as usize]);
                        (0.5 * (b - a).perp_dot(c - a)).abs() < 1e-12
                    })
            })
        })
    });
    v
}

/// Whether `generate` keeps authored islands of mesh `m`: some primitive with
/// triangles has a usable TEXCOORD_1 (within [`MAX_UV1_OFFSET`]) that is not
/// flat (see [`meshes_with_flat_uv1`]).
pub fn has_authored_islands(scene: &Scene, m: usize) -> bool {
    scene.meshes[m].primitives.iter().any(|p| {
        usable_uv1(p).is_some_and(|uv| {
            p.triangles.iter().any(|t| {
                let [a, b, c] = t.map(|i| uv[i as usize]);
                (0.5 * (b - a).perp_dot(c - a)).abs() >= 1e-12
            })
        })
    })
}

/// How far outside the unit square an authored TEXCOORD_1 coordinate may lie
/// (docs/CONVENTIONS.md, "Input limits"): layouts offset or tiled by exporters
/// stay within a few units; a coordinate beyond this is a stray value.
pub const MAX_UV1_OFFSET: f32 = 16.0;

/// Meshes drawn by some receiving instance with an authored TEXCOORD_1
/// coordinate more than [`MAX_UV1_OFFSET`] outside the unit square, each with
/// its farthest coordinate. Kept, such a value (2.8·10¹⁰ in a mutated file)
/// makes one island 10¹⁰ times the size of the rest and the packer spends
/// seconds and gigabytes on it; those meshes get generated UVs instead.
pub fn meshes_with_stray_uv1(scene: &Scene, receive: &[bool]) -> Vec<(usize, f32)> {
    let mut v = all_meshes(scene, receive);
    v.retain(|&m| {
        scene.meshes[m]
            .primitives
            .iter()
            .any(|p| p.uv1.is_some() && usable_uv1(p).is_none())
    });
    let worst = |m: usize| {
        scene.meshes[m]
            .primitives
            .iter()
            .filter(|p| !p.triangles.is_empty())
            .filter_map(|p| p.uv1.as_ref())
            .flatten()
            .flat_map(|uv| [uv.x, uv.y])
            .fold(0.0f32, |w, c| if (c - 0.5).abs() > (w - 0.5).abs() { c } else { w })
    };
    v.into_iter().map(|m| (m, worst(m))).collect()
}

/// A primitive's TEXCOORD_1 when every coordinate lies within
/// [`MAX_UV1_OFFSET`] of the unit square.
fn usable_uv1(p: &Primitive) -> Option<&Vec<Vec2>> {
    let lo = -MAX_UV1_OFFSET;
    let hi = 1.0 + MAX_UV1_OFFSET;
    p.uv1
        .as_ref()
        .filter(|uv| uv.iter().all(|u| u.x >= lo && u.x <= hi && u.y >= lo && u.y <= hi))
}

/// Every mesh drawn by some receiving instance (for `--repack`), sorted.
pub fn all_meshes(scene: &Scene, receive: &[bool]) -> Vec<usize> {
    let mut v: Vec<usize> = scene
        .instances
        .iter()
        .zip(receive)
        .filter(|(_, r)| **r)
        .map(|(i, _)| i.mesh)
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Per mesh: concatenated positions and triangles of all its primitives, as
/// uvunwrap takes them.
struct Input {
    positions: Vec<[f32; 3]>,
    indices: Vec<u32>,
    materials: Vec<u32>,
    scales: Vec<f32>,
    existing: Option<Vec<[f32; 2]>>,
    /// (vertex base, first triangle, triangle count) per primitive.
    ranges: Vec<(u32, usize, usize)>,
}

impl Input {
    fn of_mesh(scene: &Scene, receive: &[bool], m: usize) -> Input {
        let prims = &scene.meshes[m].primitives;
        // A mesh whose primitives partly have TEXCOORD_1 keeps those islands (repacked
        // with the new charts: a node's light map lives in one atlas); the zero UVs of
        // the other primitives are degenerate islands, which uvunwrap unwraps afresh.
        // A primitive whose TEXCOORD_1 strays (see `meshes_with_stray_uv1`) counts
        // as having none.
        let existing = prims
            .iter()
            .any(|p| usable_uv1(p).is_some() && !p.triangles.is_empty())
            .then(|| {
                prims
                    .iter()
                    .flat_map(|p| match usable_uv1(p) {
                        Some(uv) => uv.iter().map(|u| u.to_array()).collect::<Vec<_>>(),
                        None => vec![[0.0, 0.0]; p.positions.len()],
                    })
                    .collect()
            });
        let mut inp = Input {
            positions: vec![],
            indices: vec![],
            materials: vec![],
            scales: vec![],
            existing,
            ranges: vec![],
        };
        for (pi, p) in prims.iter().enumerate() {
            let base = inp.positions.len() as u32;
            inp.ranges.push((base, inp.materials.len(), p.triangles.len()));
            inp.positions.extend(p.positions.iter().map(|v| v.to_array()));
            for t in &p.triangles {
                inp.indices.extend(t.iter().map(|i| i + base));
                inp.materials.push(pi as u32);
            }
        }
        // Linear scale of each instance: the cube root of its volume scaling.
        for (inst, _) in scene.instances.iter().zip(receive).filter(|(i, r)| i.mesh == m && **r) {
            let s = DMat3::from_mat4(inst.world).determinant().abs().cbrt() as f32;
            inp.scales.push(if s > 0.0 && s.is_finite() { s } else { 1.0 });
        }
        inp
    }
}

/// Unwrap `meshes` of `scene`. Primitives that have TEXCOORD_1 keep their islands
/// (repacked at uniform density, rotated, flipped if mirrored); the others are
/// unwrapped from scratch. Only instances with `receive[i]` get a rectangle. Atlas
/// indices of the result start at `first_atlas`.
pub fn generate(
    scene: &Scene,
    receive: &[bool],
    meshes: &[usize],
    density: Density,
    pack: Pack,
    first_atlas: u32,
) -> Result<Generated, BakeError> {
    let inputs: Vec<Input> = meshes.iter().map(|&m| Input::of_mesh(scene, receive, m)).collect();
    let (atlas, size) = unwrap_inputs(&inputs, density, pack).map_err(|e| match e {
        Unwrap::TooLarge(why) => BakeError::Layout(match culprit(scene, meshes, &inputs, density, pack) {
            Some(mesh) => format!("{mesh}: its {why}"),
            None => format!("the meshes' {why}"),
        }),
        Unwrap::Failed(e) => e,
    })?;
    // Kiln's atlases are square: a page cropped to fewer rows keeps its texel grid
    // and gains empty rows, so page v is rescaled by height / size.
    let (sx, sy) = (atlas.width as f32 / size as f32, atlas.height as f32 / size as f32);
    let mut out_scene = scene.clone();
    let mut primitives = Vec::new();
    let mut placements = Vec::new();
    for (k, &m) in meshes.iter().enumerate() {
        let om = &atlas.meshes[k];
        for (pi, &range) in inputs[k].ranges.iter().enumerate() {
            let (prim, generated) = rewrite_primitive(&scene.meshes[m].primitives[pi], om, range);
            out_scene.meshes[m].primitives[pi] = prim;
            primitives.push(((m, pi), generated));
        }
        let instances = scene
            .instances
            .iter()
            .enumerate()
            .filter(|(j, i)| i.mesh == m && receive[*j])
            .map(|(j, _)| j);
        for (j, rect) in instances.zip(&om.instances) {
            placements.push(Placement {
                instance: j as u32,
                atlas: first_atlas + rect.page,
                scale_offset: [
                    (rect.max[0] - rect.min[0]) * sx,
                    (rect.max[1] - rect.min[1]) * sy,
                    rect.min[0] * sx,
                    rect.min[1] * sy,
                ],
            });
        }
    }
    Ok(Generated {
        scene: out_scene,
        primitives,
        placements,
        atlases: atlas.page_count,
        atlas_size: size,
        charts: atlas.chart_count,
        texels_per_unit: atlas.texels_per_unit,
    })
}

/// Why [`unwrap_inputs`] failed.
enum Unwrap {
    /// A mesh's charts do not fit one atlas: the problem and what to change,
    /// with no subject (the mesh, which [`culprit`] finds, or "the meshes'").
    TooLarge(String),
    Failed(BakeError),
}

/// The first of `meshes` whose layout fails to fit one atlas on its own, as
/// "mesh i 'name'": uvunwrap's error does not say which mesh it was packing,
/// so on that error each is unwrapped alone. None when each fits alone (an
/// atlas of automatic density that all of them together outgrow).
fn culprit(scene: &Scene, meshes: &[usize], inputs: &[Input], density: Density, pack: Pack) -> Option<String> {
    let k = (0..inputs.len()).find(|&k| {
        matches!(
            unwrap_inputs(std::slice::from_ref(&inputs[k]), density, pack),
            Err(Unwrap::TooLarge(_))
        )
    })?;
    let (m, name) = (meshes[k], &scene.meshes[meshes[k]].name);
    Some(if name.is_empty() {
        format!("mesh {m}")
    } else {
        format!("mesh {m} '{name}'")
    })
}

/// Run uvunwrap on the meshes; the atlas and Kiln's (square) atlas side.
fn unwrap_inputs(inputs: &[Input], density: Density, pack: Pack) -> Result<(uvunwrap::Atlas, u32), Unwrap> {
    let mesh_inputs: Vec<uvunwrap::MeshInput> = inputs
        .iter()
        .map(|i| uvunwrap::MeshInput {
            face_materials: Some(&i.materials),
            instance_scales: &i.scales,
            existing_uvs: i.existing.as_deref(),
            ..uvunwrap::MeshInput::new(&i.positions, &i.indices)
        })
        .collect();
    let (udensity, square) = match density {
        Density::Fit { resolution } => (uvunwrap::Density::Auto { page_size: resolution }, Some(resolution)),
        Density::Fixed {
            texels_per_unit,
            max_resolution,
            ..
        } => (
            uvunwrap::Density::Fixed {
                texels_per_unit,
                page_size: Some(max_resolution),
            },
            Some(max_resolution),
        ),
    };
    let options = uvunwrap::Options {
        density: udensity,
        padding: pack.padding,
        packing: match pack.packing {
            Packing::Shape => uvunwrap::Packing::Shape,
            Packing::Fast => uvunwrap::Packing::Fast,
        },
        ..Default::default()
    };
    // uvunwrap 0.3's packer can index an empty page list (seen on a scene with one
    // vertex at 4e9 among unit-sized geometry): a panic there is an error here.
    let generated = kiln_scene::isolate(|| uvunwrap::generate(&mesh_inputs, &options)).map_err(|why| {
        Unwrap::Failed(BakeError::Layout(format!(
            "generating light-map UVs: the unwrapper failed ({why}); a scene whose sizes span many orders of \
             magnitude is the known cause: check for stray vertices"
        )))
    })?;
    let atlas = generated.map_err(|e| match (e, density) {
        (
            uvunwrap::Error::ChartTooLarge { .. },
            Density::Fixed {
                texels_per_unit,
                max_resolution,
                help,
            },
        ) => Unwrap::TooLarge(format!(
            "light-map layout does not fit one {max_resolution}² atlas at {texels_per_unit} texels per unit \
                 (each node's light map lives in one atlas): {help}"
        )),
        // Automatic density shrinks charts but not the padding around each:
        // a mesh of many charts has a least size at any density.
        (uvunwrap::Error::ChartTooLarge { width, height, .. }, Density::Fit { resolution }) => {
            Unwrap::TooLarge(format!(
                "light-map charts need at least {width}×{height} texels with their padding, more than one \
                 {resolution}² atlas holds at any texel density (each node's light map lives in one atlas): raise \
                 --resolution or lower --padding"
            ))
        }
        (e, _) => Unwrap::Failed(BakeError::Layout(format!("generating light-map UVs: {e}"))),
    })?;
    let mut size = square.unwrap_or(atlas.width).max(atlas.width);
    if let Density::Fixed { .. } = density {
        // A fixed density fills pages of at most `max_resolution`: halve them while
        // their charts (plus padding) still fit, so a small layout does not bake and
        // store an atlas of empty gutter. Halving keeps uv × (page / size) × size
        // exact in floating point, so every chart keeps its texels exactly.
        let used = atlas.meshes.iter().flat_map(|m| &m.instances).fold(0.0f32, |e, r| {
            e.max(r.max[0] * atlas.width as f32).max(r.max[1] * atlas.height as f32)
        });
        let need = used.ceil() as u32 + pack.padding;
        while size % 2 == 0 && size / 2 >= need.max(4) {
            size /= 2;
        }
    }
    Ok((atlas, size))
}

/// One primitive re-indexed onto the unwrapped vertices its triangles use
/// (compacted in first-use order), with the generated TEXCOORD_1.
fn rewrite_primitive(
    src: &Primitive,
    om: &uvunwrap::OutputMesh,
    (base, first, count): (u32, usize, usize),
) -> (Primitive, GeneratedPrimitive) {
    let mut remap = std::collections::HashMap::new();
    let mut xref = Vec::new();
    let mut uv1 = Vec::new();
    let mut triangles = Vec::with_capacity(count);
    for t in first..first + count {
        let tri: [u32; 3] = std::array::from_fn(|c| {
            let ov = om.indices[t * 3 + c];
            *remap.entry(ov).or_insert_with(|| {
                let v = &om.vertices[ov as usize];
                xref.push(v.xref - base);
                uv1.push(Vec2::new(v.uv[0], v.uv[1]));
                (xref.len() - 1) as u32
            })
        });
        triangles.push(tri);
    }
    let pick3 = |v: &Vec<glam::Vec3>| xref.iter().map(|&i| v[i as usize]).collect::<Vec<_>>();
    let pick2 = |v: &Vec<Vec2>| xref.iter().map(|&i| v[i as usize]).collect::<Vec<_>>();
    let prim = Primitive {
        positions: pick3(&src.positions),
        normals: src.normals.as_ref().map(pick3),
        uv0: src.uv0.as_ref().map(pick2),
        uv1: Some(uv1.clone()),
        tangents: src
            .tangents
            .as_ref()
            .map(|v| xref.iter().map(|&i| v[i as usize]).collect()),
        triangles: triangles.clone(),
        material: src.material,
    };
    (
        prim,
        GeneratedPrimitive {
            xref,
            triangles,
            texcoord: 1,
            uv: uv1,
            tangents: gltf_rewrite::Tangents::Keep,
        },
    )
}
