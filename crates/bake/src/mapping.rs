//! Projection mappings (`kiln unwrap --project`): texture coordinates from a
//! formula, for geometry that has no useful UVs (scans, CAD, blockouts). The
//! lecture's planar, cylindrical and spherical mappings, and box (planar per
//! triangle along its dominant normal axis). The formulas and frames are in
//! docs/CONVENTIONS.md, "Projection mappings"; this module is their one
//! implementation.
//!
//! Per node: world positions (the node's transform, in f64) → per-corner (u, v)
//! → seam fix (wrapping projections) → vertices split where corners disagree →
//! MikkTSpace TANGENTs for a new TEXCOORD_0 → [`crate::io::gltf_rewrite`].
//! A mesh drawn by several nodes gets one copy per node whose UVs differ.

use crate::BakeError;
use crate::io::gltf_rewrite::{self, GeneratedPrimitive, Tangents};
use glam::{DMat4, DVec3, Vec2};
use kiln_scene::{Primitive, Scene};
use std::collections::HashMap;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

/// Which formula (docs/CONVENTIONS.md, "Projection mappings").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Projection {
    /// Along one axis: the object carved out of a texture volume.
    Planar,
    /// Planar per triangle, along the dominant axis of its normal (six faces).
    Box,
    /// Around an axis: u the angle, v the height.
    Cylindrical,
    /// From a centre: u the longitude, v the colatitude (the sky maps' mapping).
    Spherical,
}

/// What `kiln unwrap --project` was asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionSettings {
    pub projection: Projection,
    /// The set written: 0 (material UVs) or 1 (light-map UVs).
    pub texcoord: u32,
    /// Projection axis in world space (normalised here); not used by box.
    pub axis: DVec3,
    /// World-space centre; `None`: each node's world bounds centre.
    pub center: Option<DVec3>,
    /// World units per unit of uv (planar, box; cylindrical's v); `None`: 1.
    /// Spherical takes none.
    pub scale: Option<f64>,
    /// Project only the nodes with these names (empty: every node with a mesh).
    pub only: Vec<String>,
}

impl Default for ProjectionSettings {
    fn default() -> Self {
        ProjectionSettings {
            projection: Projection::Planar,
            texcoord: 0,
            axis: DVec3::Y,
            center: None,
            scale: None,
            only: Vec::new(),
        }
    }
}

impl ProjectionSettings {
    fn validate(&self) -> Result<(), BakeError> {
        if self.texcoord > 1 {
            return Err(BakeError::setting(
                "texcoord",
                format!("must be 0 or 1, got {}", self.texcoord),
            ));
        }
        if !(self.axis.is_finite() && self.axis.length() > 1e-12) {
            return Err(BakeError::setting(
                "axis",
                format!("must be a finite non-zero vector, got {}", self.axis),
            ));
        }
        if self.center.is_some_and(|c| !c.is_finite()) {
            return Err(BakeError::setting("center", "must be finite"));
        }
        match (self.projection, self.scale) {
            (Projection::Spherical, Some(_)) => {
                return Err(BakeError::setting(
                    "scale",
                    "does not apply to the spherical projection (u and v are angles)",
                ));
            }
            (_, Some(s)) if !(s > 0.0 && s.is_finite()) => {
                return Err(BakeError::setting("scale", format!("must be positive, got {s}")));
            }
            _ => {}
        }
        Ok(())
    }
}

/// An orthonormal frame looking along `axis`: `right` and `up` span the image
/// plane, so that seen from +axis the image is upright and not mirrored.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    pub axis: DVec3,
    pub right: DVec3,
    pub up: DVec3,
}

impl Frame {
    /// World +Y is up, unless the axis is within 2.6° of ±Y; then the image's up
    /// is ∓Z (looking down on the XZ plane from above, −Z is up).
    pub fn new(axis: DVec3) -> Frame {
        let a = axis.normalize();
        let up0 = if a.y.abs() > 0.999 {
            DVec3::new(0.0, 0.0, -a.y.signum())
        } else {
            DVec3::Y
        };
        let right = up0.cross(a).normalize();
        Frame {
            axis: a,
            right,
            up: a.cross(right),
        }
    }

    /// Planar (u, v) of offset `d` at `scale` (v grows down the image, as glTF's).
    pub fn planar(&self, d: DVec3, scale: f64) -> [f64; 2] {
        [d.dot(self.right) / scale, -d.dot(self.up) / scale]
    }

    /// u of the azimuth of `d` about the axis, in [0, 1]: 0.5 + atan2(d·right, d·up)/2π
    /// (for axis +Y: 0.5 + atan2(x, −z)/2π, the sky maps' u). `None` on the axis.
    pub fn azimuth(&self, d: DVec3, eps: f64) -> Option<f64> {
        let (x, y) = (d.dot(self.right), d.dot(self.up));
        (x.hypot(y) > eps).then(|| 0.5 + x.atan2(y) / TAU)
    }
}

/// The six box faces: the frame of the face a triangle with normal `n` takes.
pub fn box_face(n: DVec3) -> (usize, DVec3) {
    let a = n.abs();
    let k = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let mut axis = DVec3::ZERO;
    axis[k] = if n[k] < 0.0 { -1.0 } else { 1.0 };
    (k * 2 + usize::from(n[k] < 0.0), axis)
}

/// What a projection did.
#[derive(Debug, Clone, Default)]
pub struct ProjectionStats {
    /// Nodes whose mesh got new coordinates.
    pub nodes: usize,
    /// Meshes copied so a node could have UVs of its own.
    pub clones: usize,
    pub primitives: usize,
    pub triangles: usize,
    /// Vertices before and after splitting.
    pub vertices_in: usize,
    pub vertices_out: usize,
    /// Triangles whose corners were moved across the u = 0/1 seam.
    pub seam_triangles: usize,
    /// Corners on the axis (cylindrical) or at a pole (spherical), given their triangle's u.
    pub pole_corners: usize,
    /// Primitives that got MikkTSpace TANGENTs for the new TEXCOORD_0.
    pub tangent_primitives: usize,
    pub warnings: Vec<String>,
}

/// The scene with projected coordinates, ready to write.
#[derive(Debug, Clone)]
pub struct Projected {
    /// The scene with the new primitives in place (and mesh copies appended).
    pub scene: Scene,
    pub primitives: Vec<((usize, usize), GeneratedPrimitive)>,
    /// `(node, mesh)` copies, in the order they were appended.
    pub clones: Vec<(usize, usize)>,
    /// Per (mesh, primitive) of `scene`: TANGENT per face corner (for OBJ output).
    pub corner_tangents: crate::normal::mesh::frames::Tangents,
    pub stats: ProjectionStats,
}

/// Project texture coordinates onto the selected nodes of `scene`.
pub fn project(scene: &Scene, s: &ProjectionSettings) -> Result<Projected, BakeError> {
    s.validate()?;
    let selected = select(scene, &s.only)?;
    let mut out = scene.clone();
    let mut stats = ProjectionStats::default();
    let mut primitives = Vec::new();
    let mut clones = Vec::new();
    let mut corner_tangents = HashMap::new();
    // Per mesh: the world matrix of the node its in-place coordinates were made for.
    let mut in_place: HashMap<usize, DMat4> = HashMap::new();
    // Nodes placed alike get alike coordinates: the same matrix, or with each
    // node's own centre, the same matrix up to a translation.
    let alike = |a: &DMat4, b: &DMat4| {
        if s.center.is_some() {
            a == b
        } else {
            (a.x_axis, a.y_axis, a.z_axis) == (b.x_axis, b.y_axis, b.z_axis)
        }
    };
    let mut no_normal = Vec::new();
    for (ii, inst) in scene.instances.iter().enumerate() {
        if !selected[ii] {
            continue;
        }
        let users = scene.instances.iter().filter(|o| o.mesh == inst.mesh).count();
        let all_selected = scene
            .instances
            .iter()
            .zip(&selected)
            .all(|(o, &sel)| o.mesh != inst.mesh || sel);
        let mesh = match in_place.get(&inst.mesh) {
            // The same placement as the node that owns the mesh (so the same
            // bounds centre too): the same coordinates.
            Some(w) if alike(w, &inst.world) => {
                stats.nodes += 1;
                continue;
            }
            None if users == 1 || all_selected => {
                in_place.insert(inst.mesh, inst.world);
                inst.mesh
            }
            _ => {
                clones.push((inst.node, inst.mesh));
                out.meshes.push(scene.meshes[inst.mesh].clone());
                out.instances[ii].mesh = out.meshes.len() - 1;
                out.meshes.len() - 1
            }
        };
        stats.nodes += 1;
        let center = s.center.unwrap_or_else(|| world_center(scene, inst.mesh, &inst.world));
        let src = &scene.meshes[inst.mesh];
        for (pi, prim) in src.primitives.iter().enumerate() {
            if prim.triangles.is_empty() {
                continue;
            }
            let at = format!("node {} (mesh {}, primitive {pi})", inst.name, inst.mesh);
            let (gp, new_prim, corners) = project_primitive(prim, &inst.world, center, s, &mut stats);
            if gp.uv.iter().any(|t| !t.is_finite()) {
                return Err(BakeError::setting(
                    "scale",
                    format!("gives {at} texture coordinates beyond the range of f32 (make it larger or move --center)"),
                ));
            }
            if s.texcoord == 0 && corners.is_none() {
                no_normal.push(at);
            }
            stats.primitives += 1;
            stats.triangles += prim.triangles.len();
            stats.vertices_in += prim.positions.len();
            stats.vertices_out += gp.xref.len();
            if let Some(c) = corners {
                corner_tangents.insert((mesh, pi), c);
            }
            out.meshes[mesh].primitives[pi] = new_prim;
            primitives.push(((mesh, pi), gp));
        }
    }
    stats.clones = clones.len();
    push_warnings(s, &no_normal, &mut stats);
    Ok(Projected {
        scene: out,
        primitives,
        clones,
        corner_tangents,
        stats,
    })
}

/// The projection's warnings: overlapping light-map UVs from a planar or box
/// TEXCOORD_1, and the primitives (`no_normal`) whose new TEXCOORD_0 gets no
/// TANGENT.
fn push_warnings(s: &ProjectionSettings, no_normal: &[String], stats: &mut ProjectionStats) {
    if s.texcoord == 1 && matches!(s.projection, Projection::Planar | Projection::Box) && stats.nodes > 0 {
        stats.warnings.push(
            "a planar or box projection gives surfaces facing opposite ways the same TEXCOORD_1, so their \
             light-map texels overlap: light maps need unique UVs (kiln unwrap without --project generates \
             them; kiln bake lightmap --repack packs these islands apart)"
                .into(),
        );
    }
    if !no_normal.is_empty() {
        let more = if no_normal.len() > 3 { ", …" } else { "" };
        stats.warnings.push(format!(
            "{} primitives without NORMAL get no TANGENT for the new TEXCOORD_0 (an engine derives flat-shaded ones; \
             an old TANGENT is removed): {}{more}",
            no_normal.len(),
            no_normal[..no_normal.len().min(3)].join(", ")
        ));
    }
}

/// Which instances `only` names (all when empty); an unknown name is an error.
fn select(scene: &Scene, only: &[String]) -> Result<Vec<bool>, BakeError> {
    crate::lightmap::plan::check_only(scene, only)?;
    Ok(scene
        .instances
        .iter()
        .map(|i| only.is_empty() || only.contains(&i.name))
        .collect())
}

/// Centre of the world-space bounds of `mesh` placed by `world`.
fn world_center(scene: &Scene, mesh: usize, world: &DMat4) -> DVec3 {
    let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
    for p in scene.meshes[mesh].primitives.iter().flat_map(|p| &p.positions) {
        let w = world.transform_point3(p.as_dvec3());
        (lo, hi) = (lo.min(w), hi.max(w));
    }
    if lo.x > hi.x { DVec3::ZERO } else { (lo + hi) * 0.5 }
}

/// One primitive's projected coordinates: the rewrite for the glTF writer, the
/// primitive as the scene holds it, and TANGENT per face corner when written.
fn project_primitive(
    prim: &Primitive,
    world: &DMat4,
    center: DVec3,
    s: &ProjectionSettings,
    stats: &mut ProjectionStats,
) -> (GeneratedPrimitive, Primitive, Option<Vec<[f32; 4]>>) {
    let pos: Vec<DVec3> = prim
        .positions
        .iter()
        .map(|p| world.transform_point3(p.as_dvec3()))
        .collect();
    let flip = world.determinant() < 0.0;
    let scale = s.scale.unwrap_or(1.0);
    let frame = Frame::new(s.axis);
    // Points closer than this to the axis have no azimuth: 1e-9 of the primitive's size.
    let extent = pos
        .iter()
        .fold((DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)), |(a, b), p| {
            (a.min(*p), b.max(*p))
        });
    let eps = 1e-9 * (extent.1 - extent.0).max_element().max(f64::MIN_POSITIVE);
    let mut corner_uv: Vec<[f64; 2]> = Vec::with_capacity(prim.triangles.len() * 3);
    for tri in &prim.triangles {
        let p = tri.map(|i| pos[i as usize]);
        let uv: [[f64; 2]; 3] = match s.projection {
            Projection::Planar => p.map(|p| frame.planar(p - center, scale)),
            Projection::Box => {
                let n = (p[1] - p[0]).cross(p[2] - p[0]) * if flip { -1.0 } else { 1.0 };
                let face = Frame::new(box_face(n).1);
                p.map(|p| face.planar(p - center, scale))
            }
            Projection::Cylindrical | Projection::Spherical => {
                wrapped(&frame, p, center, s.projection, scale, eps, stats)
            }
        };
        corner_uv.extend(uv);
    }
    // Split: one output vertex per (input vertex, uv).
    let mut remap: HashMap<(u32, [u64; 2]), u32> = HashMap::new();
    let mut xref = Vec::new();
    let mut uv = Vec::new();
    let triangles: Vec<[u32; 3]> = prim
        .triangles
        .iter()
        .enumerate()
        .map(|(t, tri)| {
            std::array::from_fn(|c| {
                let w = corner_uv[t * 3 + c];
                *remap.entry((tri[c], w.map(f64::to_bits))).or_insert_with(|| {
                    xref.push(tri[c]);
                    uv.push(Vec2::new(w[0] as f32, w[1] as f32));
                    (xref.len() - 1) as u32
                })
            })
        })
        .collect();
    let mut new_prim = gather(prim, &xref, &triangles);
    match s.texcoord {
        0 => new_prim.uv0 = Some(uv.clone()),
        _ => new_prim.uv1 = Some(uv.clone()),
    }
    let gp = GeneratedPrimitive {
        xref,
        triangles,
        texcoord: s.texcoord,
        uv,
        tangents: Tangents::Keep,
    };
    if s.texcoord != 0 {
        return (gp, new_prim, None);
    }
    with_tangents(prim, gp, new_prim, stats)
}

/// New material UVs: MikkTSpace tangents for them, vertices split again where
/// corners sharing a vertex got different tangents; TANGENT dropped when the
/// primitive has no NORMAL to build them from.
fn with_tangents(
    prim: &Primitive,
    mut gp: GeneratedPrimitive,
    mut new_prim: Primitive,
    stats: &mut ProjectionStats,
) -> (GeneratedPrimitive, Primitive, Option<Vec<[f32; 4]>>) {
    let Some(mut corners) = kiln_scene::tangent::mikktspace(&new_prim) else {
        gp.tangents = Tangents::Drop;
        new_prim.tangents = None;
        return (gp, new_prim, None);
    };
    // MikkTSpace leaves corners of triangles without uv area (degenerate in 3-D,
    // or seen edge-on) with a zero tangent; glTF wants unit ones, so those get
    // any unit vector perpendicular to their normal.
    if let Some(normals) = &new_prim.normals {
        for (t, tri) in gp.triangles.iter().enumerate() {
            for c in 0..3 {
                let tg = &mut corners[t * 3 + c];
                let v = glam::Vec3::new(tg[0], tg[1], tg[2]);
                // Short, or not a number.
                if v.length().partial_cmp(&0.5) != Some(std::cmp::Ordering::Greater) {
                    let n = normals[tri[c] as usize].normalize_or(glam::Vec3::Z);
                    let p = n.any_orthonormal_vector();
                    *tg = [p.x, p.y, p.z, 1.0];
                }
            }
        }
    }
    let mut remap: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
    let (mut xref, mut uv, mut tangents) = (Vec::new(), Vec::new(), Vec::new());
    let triangles: Vec<[u32; 3]> = gp
        .triangles
        .iter()
        .enumerate()
        .map(|(t, tri)| {
            std::array::from_fn(|c| {
                let tg = corners[t * 3 + c];
                *remap.entry((tri[c], tg.map(f32::to_bits))).or_insert_with(|| {
                    xref.push(gp.xref[tri[c] as usize]);
                    uv.push(gp.uv[tri[c] as usize]);
                    tangents.push(tg);
                    (xref.len() - 1) as u32
                })
            })
        })
        .collect();
    let mut new_prim = gather(prim, &xref, &triangles);
    new_prim.uv0 = Some(uv.clone());
    new_prim.tangents = Some(tangents.iter().map(|t| glam::Vec4::from_array(*t)).collect());
    stats.tangent_primitives += 1;
    let corner_tangents = triangles.iter().flatten().map(|&v| tangents[v as usize]).collect();
    (
        GeneratedPrimitive {
            xref,
            triangles,
            texcoord: 0,
            uv,
            tangents: Tangents::Write(tangents),
        },
        new_prim,
        Some(corner_tangents),
    )
}

/// Cylindrical or spherical (u, v) of a triangle's corners, u made continuous
/// across the seam and given to corners on the axis.
fn wrapped(
    frame: &Frame,
    p: [DVec3; 3],
    center: DVec3,
    projection: Projection,
    scale: f64,
    eps: f64,
    stats: &mut ProjectionStats,
) -> [[f64; 2]; 3] {
    let mut u = p.map(|p| frame.azimuth(p - center, eps));
    let v = p.map(|p| {
        let d = p - center;
        match projection {
            Projection::Cylindrical => -d.dot(frame.axis) / scale,
            _ => {
                let len = d.length();
                if len > eps {
                    (d.dot(frame.axis) / len).clamp(-1.0, 1.0).acos() / std::f64::consts::PI
                } else {
                    0.5
                }
            }
        }
    });
    // Seam: corners more than half a turn apart are on both sides of u = 0/1;
    // the ones below ½ move up by 1 (the glTF sampler repeats, so u ∈ [0, 1.5)).
    let known: Vec<f64> = u.iter().flatten().copied().collect();
    let (lo, hi) = known
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    if hi - lo > 0.5 {
        stats.seam_triangles += 1;
        u.iter_mut().flatten().filter(|x| **x < 0.5).for_each(|x| *x += 1.0);
    }
    // Poles and the axis: the azimuth of the triangle's centroid, nearest the others.
    if u.iter().any(Option::is_none) {
        let mean = if known.is_empty() {
            0.5
        } else {
            u.iter().flatten().sum::<f64>() / known.len() as f64
        };
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        let c = frame.azimuth(centroid - center, eps).unwrap_or(mean);
        let c = c + (mean - c).round();
        for x in u.iter_mut().filter(|x| x.is_none()) {
            stats.pole_corners += 1;
            *x = Some(c);
        }
    }
    std::array::from_fn(|i| [u[i].unwrap_or(0.5), v[i]])
}

/// `prim`'s attributes picked through `xref`, with new triangles.
fn gather(prim: &Primitive, xref: &[u32], triangles: &[[u32; 3]]) -> Primitive {
    fn pick<T: Copy>(v: &[T], xref: &[u32]) -> Vec<T> {
        xref.iter().map(|&i| v[i as usize]).collect()
    }
    Primitive {
        positions: pick(&prim.positions, xref),
        normals: prim.normals.as_deref().map(|v| pick(v, xref)),
        uv0: prim.uv0.as_deref().map(|v| pick(v, xref)),
        uv1: prim.uv1.as_deref().map(|v| pick(v, xref)),
        tangents: prim.tangents.as_deref().map(|v| pick(v, xref)),
        triangles: triangles.to_vec(),
        material: prim.material,
    }
}

/// Write the projected scene as `gltf` and `<stem>.bin` beside it, all or
/// nothing. Returns the files and the writer's warnings (images left external).
pub fn write(p: &Projected, gltf: &Path) -> Result<(Vec<PathBuf>, Vec<String>), BakeError> {
    let stem = gltf
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let mut warnings = Vec::new();
    let rewrite = gltf_rewrite::Rewrite {
        scene: &p.scene,
        primitives: &p.primitives,
        clones: &p.clones,
    };
    let (text, bin) = gltf_rewrite::projected_gltf(rewrite, &p.corner_tangents, &stem, &mut warnings)?;
    let files = vec![
        (gltf.to_path_buf(), text),
        (gltf.with_file_name(format!("{stem}.bin")), bin),
    ];
    crate::io::write_all_or_nothing(&files)?;
    Ok((files.into_iter().map(|(p, _)| p).collect(), warnings))
}
