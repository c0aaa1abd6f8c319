//! High-poly → low-poly normal (and displacement, AO) maps on the low-poly's
//! TEXCOORD_0 layout.
//!
//! For every texel the low-poly covers (conservative UV rasterization, as for light
//! maps), `samples` points spread over the texel (Owen-scrambled Sobol) each cast a ray
//! along the interpolated low-poly normal, forward and backward within
//! `max_distance` (one traversal for the two, [`crate::trace::Tracer::nearest_both_ways`]; or from the cage's matching point towards the low-poly). The hit
//! nearest the low-poly surface wins, preferring faces that agree with the low-poly's
//! orientation. Its interpolated high-poly normal is expressed in the low-poly's
//! MikkTSpace frame ([`kiln_scene::tangent`], [`frames`]) by solving [t b n]·c = N exactly (so the
//! runtime's normalize(x·t + y·b + z·n) reproduces N), or in the low-poly's object
//! space. Samples are averaged and renormalised. Texels whose rays all miss get the
//! low-poly's own normal and are counted in the miss mask. Gutters within `padding`
//! texels take the nearest covered texel of their chart.

mod ao;
pub mod frames;
mod search;

use crate::BakeError;
use crate::io::manifest::Kind;
use crate::lightmap::part::{self, Part, Record};
use crate::lightmap::shard::{Partition, Shard};
use crate::texel::MAX_RESOLUTION;
use crate::texel::coverage::closest_point_barycentric;
use crate::texel::dilate;
use crate::texel::driver::{self, Progress};
use crate::texel::geometry::{Frame, Geometry, UvSet};
use crate::texel::placement::Placement;
use crate::texel::raster::{AtlasRaster, TexelSample, rasterize};
use crate::trace::Tracer;
use crate::trace::sample::TexelSampler;
use frames::{Tangents, TriFrame};
use glam::{Mat3, Vec2, Vec3};
use kiln_scene::{Location, Scene};
use search::Search;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    #[default]
    Tangent,
    Object,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeshSettings {
    pub resolution: u32,
    pub space: Space,
    /// Search distance along the low-poly normal, world units. None: 5 % of the
    /// diagonal of the high- and low-poly's common bounds.
    pub max_distance: Option<f32>,
    /// Rays per texel (supersampling).
    pub samples: u32,
    /// Gutter texels filled around each chart.
    pub padding: u32,
    pub seed: u64,
    /// Also compute signed displacement along the low-poly normal.
    pub displacement: bool,
    /// Also compute ambient occlusion of the high-poly, with this many rays per sample.
    pub ao_samples: u32,
    /// AO ray length, world units. None: 10 % of the bounds' largest extent.
    pub ao_distance: Option<f32>,
}

impl Default for MeshSettings {
    fn default() -> Self {
        MeshSettings {
            resolution: 1024,
            space: Space::Tangent,
            max_distance: None,
            samples: 4,
            padding: 16,
            seed: 0,
            displacement: false,
            ao_samples: 0,
            ao_distance: None,
        }
    }
}

/// The result of a high → low bake, one value per texel, top row first.
pub struct MeshBake {
    pub size: u32,
    /// Unit normals in the requested space (OpenGL convention).
    pub normals: Vec<Vec3>,
    /// Texels the low-poly covers.
    pub covered: Vec<bool>,
    /// Covered texels whose rays found no high-poly surface.
    pub miss: Vec<bool>,
    pub covered_count: u64,
    pub miss_count: u64,
    /// Signed distance from the low-poly to the high-poly along the low-poly
    /// normal (world units, positive outwards), if requested.
    pub displacement: Option<Vec<f32>>,
    /// Ambient occlusion (1 = unoccluded), if requested.
    pub ao: Option<Vec<f32>>,
    pub rays: u64,
    /// Search distance used, world units.
    pub max_distance: f32,
    /// Per low-poly (mesh, primitive): MikkTSpace tangents per face corner (for writing the mesh).
    pub tangents: Tangents,
    pub warnings: Vec<String>,
}

fn input_err(scene: &Scene, mesh: usize, prim: usize, problem: &str) -> BakeError {
    let at = Location {
        file: scene.path.clone(),
        mesh: Some((mesh, scene.meshes[mesh].name.clone())),
        primitive: Some(prim),
        accessor: None,
    };
    BakeError::Input {
        path: scene.path.clone(),
        message: format!("{at}: {problem}"),
    }
}

/// A point clamped onto a triangle's edge may sit on an open boundary, where a ray
/// along the normal can pass beside the mesh: move it 1e-3 of the way to the
/// centroid (a negligible move) so it lies strictly inside.
#[inline]
pub(crate) fn inset(b1: f32, b2: f32) -> (f32, f32) {
    (b1 + (1.0 / 3.0 - b1) * 1e-3, b2 + (1.0 / 3.0 - b2) * 1e-3)
}

/// Bake `high` onto `low`'s TEXCOORD_0 layout.
pub fn bake_from_mesh(
    high: &Scene,
    low: &Scene,
    cage: Option<&Scene>,
    s: &MeshSettings,
    progress: &dyn Progress,
) -> Result<MeshBake, BakeError> {
    match bake_scoped(high, low, cage, s, Texels::All, progress)? {
        Scoped::Bake(b) => Ok(b),
        Scoped::Part { .. } => Err(BakeError::Merge("internal error: a whole bake gave a part".into())),
    }
}

/// Stage 3 over the texels `which` asks for, in texel order (None elsewhere):
/// traced by `baker`, or taken from the parts of a merge.
fn texels_of(
    which: &Texels,
    rasters: &[AtlasRaster; 1],
    baker: &TexelBaker,
    progress: &dyn Progress,
) -> Result<Vec<Option<TexelOut>>, BakeError> {
    let (partition, shard) = match which {
        Texels::All => (None, 0),
        Texels::Shard(sh) => (Some(Partition::new(rasters, sh.count)), sh.index),
        Texels::Merged(parts) => (Some(Partition::new(rasters, parts.len() as u32)), 0),
    };
    let mut texels = match (which, &partition) {
        (Texels::Merged(parts), Some(p)) => part::texels(parts, rasters, p)?
            .into_iter()
            .map(|a| a.into_iter().map(|t| t.map(|(r, _)| r)).collect())
            .collect(),
        _ => {
            let total = partition
                .as_ref()
                .map_or(driver::covered_texels(rasters), |p| p.texels[shard as usize]);
            driver::run(rasters, "baking", total, progress, |at| {
                let owned = partition.as_ref().is_none_or(|p| p.owner(0, at.x, at.y) == shard);
                let ts = rasters[0].texels[at.index].as_ref().filter(|_| owned)?;
                Some(baker.texel(at.x, at.y, ts))
            })
        }
    };
    Ok(texels.pop().unwrap_or_default())
}

/// Which texels [`bake_scoped`] traces.
pub enum Texels<'p> {
    /// Every texel: a whole bake.
    All,
    /// The texels this shard owns ([`crate::lightmap::shard`]'s partition of the
    /// map): a part.
    Shard(Shard),
    /// None: every texel comes from the shards' parts (a merge).
    Merged(&'p [NormalPart]),
}

/// What [`bake_scoped`] gives: a whole bake, or one shard's texels.
pub enum Scoped {
    Bake(MeshBake),
    Part {
        /// The shard's texels (others None), in texel order.
        texels: Vec<Option<TexelOut>>,
        /// Covered texels of the whole map.
        covered: u64,
        trace_s: f64,
    },
}

/// A shard's part of a high → low bake: its texels, and the job that gives the
/// rest of the outputs.
pub type NormalPart = Part<TexelOut, super::NormalPartSettings>;

/// The low-poly side of a high → low bake.
struct Low {
    tangents: Tangents,
    lg: Geometry,
    cage_tris: Option<Vec<[Vec3; 3]>>,
    /// Texels of the low-poly's TEXCOORD_0 layout.
    raster: AtlasRaster,
    warnings: Vec<String>,
}

/// Stages 1 and 2 for the low-poly: its tangents, its triangles (and the
/// cage's) in the bake frame, and the texels of its TEXCOORD_0 layout.
fn prepare_low(low: &Scene, cage: Option<&Scene>, frame: Frame, res: u32) -> Result<Low, BakeError> {
    let tangents = frames::low_poly_tangents(low)?;
    let lg = Geometry::build_in(low, frame);
    if lg.is_empty() {
        return Err(BakeError::Empty(low.path.clone()));
    }
    let cage_tris = cage.map(|c| cage_triangles(c, frame, &lg)).transpose()?;
    // 2. Texels of the low-poly's TEXCOORD_0 layout.
    let by_instance: Vec<Vec<u32>> = {
        let mut v = vec![Vec::new(); low.instances.len()];
        for (i, src) in lg.source.iter().enumerate() {
            v[src.instance as usize].push(i as u32);
        }
        v
    };
    let placements = Placement::identity_for(low.instances.len());
    let raster = rasterize(&lg, UvSet::Material, &by_instance, &placements, 0, res, res);
    let mut warnings = Vec::new();
    if raster.overlapping_texels > 0 {
        warnings.push(format!(
            "{} texels are covered by two charts of the low-poly's TEXCOORD_0 (overlapping or mirrored UVs); the nearest triangle wins",
            raster.overlapping_texels
        ));
    }
    Ok(Low {
        tangents,
        lg,
        cage_tris,
        raster,
        warnings,
    })
}

/// Bake `high` onto `low`'s TEXCOORD_0 layout, for the texels `which` asks for.
pub fn bake_scoped(
    high: &Scene,
    low: &Scene,
    cage: Option<&Scene>,
    s: &MeshSettings,
    which: Texels,
    progress: &dyn Progress,
) -> Result<Scoped, BakeError> {
    s.validate()?;
    // 1. All three meshes in one bake frame; the low-poly side first (its
    // errors before the BVH build). A merge of shards' parts traces nothing, so
    // it builds no BVH.
    let mut scenes = vec![high, low];
    scenes.extend(cage);
    let frame = Frame::enclosing(&scenes);
    let Low {
        tangents,
        lg,
        cage_tris,
        raster,
        warnings,
    } = prepare_low(low, cage, frame, s.resolution)?;
    let hg = Geometry::build_in(high, frame);
    if hg.is_empty() {
        return Err(BakeError::Empty(high.path.clone()));
    }
    // The high-poly as its materials' alphaMode has it: rays pass through a
    // MASK surface's cut-out parts and through BLEND ones by their alpha, as
    // the light-map bake's do (docs/CONVENTIONS.md, "Alpha").
    let tracer = match which {
        Texels::Merged(_) => Tracer::build(&[]),
        _ => crate::lightmap::alpha::covered_tracer(high, &hg, |_| true),
    };
    // 3. Every texel: search, frame, AO.
    let (lo, hi) = hg
        .positions
        .iter()
        .chain(&lg.positions)
        .flatten()
        .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), p| {
            (a.min(*p), b.max(*p))
        });
    let scale = frame.scale as f32;
    let dist = s.max_distance.map_or(0.05 * (hi - lo).length(), |d| d / scale);
    // Rays start a little behind the low-poly so a coincident high-poly surface is
    // found. obvhs ignores box entries closer than f32::EPSILON (in bake-frame units:
    // the scene spans 1), so the start offset never goes below 1e-5.
    let baker = TexelBaker {
        s,
        lg: &lg,
        frames: frames::triangle_frames(low, &lg, &tangents),
        to_object: frames::to_object(low),
        search: Search {
            tracer: &tracer,
            high: &hg,
            cage: cage_tris.as_deref(),
            dist,
            eps: (1e-4 * dist).max(1e-5),
        },
        ao_dist: s.ao_distance.map_or(0.1, |d| d / scale),
        scale,
    };
    let rasters = [raster];
    let covered = driver::covered_texels(&rasters);
    let t = std::time::Instant::now();
    let texels = texels_of(&which, &rasters, &baker, progress)?;
    if let Texels::Shard(_) = which {
        let trace_s = t.elapsed().as_secs_f64();
        return Ok(Scoped::Part {
            texels,
            covered,
            trace_s,
        });
    }
    // 4. Gutters, and the result.
    Ok(Scoped::Bake(assemble(
        s,
        &rasters[0],
        texels,
        tangents,
        dist * scale,
        warnings,
    )))
}

impl MeshSettings {
    pub fn validate(&self) -> Result<(), BakeError> {
        if self.resolution == 0 || self.resolution > MAX_RESOLUTION {
            return Err(BakeError::setting(
                "resolution",
                format!("must be 1..={MAX_RESOLUTION}, got {}", self.resolution),
            ));
        }
        if self.samples == 0 {
            return Err(BakeError::setting("samples", "must be at least 1"));
        }
        // A search or AO distance of 0, below 0 or not finite would find nothing
        // (or everything) and report it as misses.
        for (field, d) in [("max_distance", self.max_distance), ("ao_distance", self.ao_distance)] {
            if let Some(d) = d.filter(|d| !(*d > 0.0 && d.is_finite())) {
                return Err(BakeError::setting(
                    field,
                    format!("must be a positive, finite distance, got {d}"),
                ));
            }
        }
        Ok(())
    }
}

/// The cage's triangle matching each low-poly triangle (same topology required).
fn cage_triangles(c: &Scene, frame: Frame, lg: &Geometry) -> Result<Vec<[Vec3; 3]>, BakeError> {
    let cg = Geometry::build_in(c, frame);
    let index: std::collections::HashMap<_, _> = cg.source.iter().enumerate().map(|(i, s)| (*s, i)).collect();
    let mut out = Vec::with_capacity(lg.len());
    for src in &lg.source {
        let Some(&i) = index.get(src) else {
            return Err(BakeError::Input {
                path: c.path.clone(),
                message: format!(
                    "cage does not match the low-poly: no triangle {} of primitive {} of instance {}",
                    src.triangle, src.primitive, src.instance
                ),
            });
        };
        out.push(cg.positions[i]);
    }
    Ok(out)
}

/// One texel's result.
#[derive(Debug, Clone, Copy)]
pub struct TexelOut {
    n: Vec3,
    miss: bool,
    disp: f32,
    ao: f32,
    rays: u64,
}

/// A part's record of a texel: n, displacement and AO as float bits, rays, miss.
impl Record for TexelOut {
    const BYTES: usize = 4 * 5 + 8 + 1;
    const KIND: Kind = Kind::NormalPart;
    fn write(&self, out: &mut Vec<u8>) {
        for f in [self.n.x, self.n.y, self.n.z, self.disp, self.ao] {
            out.extend_from_slice(&f.to_bits().to_le_bytes());
        }
        out.extend_from_slice(&self.rays.to_le_bytes());
        out.push(self.miss as u8);
    }
    /// None where a float is not finite or the miss flag is not 0 or 1.
    fn read(b: &[u8]) -> Option<Self> {
        let b: &[u8; Self::BYTES] = b.try_into().ok()?;
        let f = |i: usize| f32::from_bits(u32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]));
        let mut rays = [0u8; 8];
        rays.copy_from_slice(&b[20..28]);
        let t = TexelOut {
            n: Vec3::new(f(0), f(1), f(2)),
            disp: f(3),
            ao: f(4),
            rays: u64::from_le_bytes(rays),
            miss: match b[28] {
                0 => false,
                1 => true,
                _ => return None,
            },
        };
        (t.n.is_finite() && t.disp.is_finite() && t.ao.is_finite()).then_some(t)
    }
}

/// What every texel reads.
struct TexelBaker<'a> {
    s: &'a MeshSettings,
    lg: &'a Geometry,
    frames: Vec<TriFrame>,
    to_object: Vec<Mat3>,
    search: Search<'a>,
    ao_dist: f32,
    scale: f32,
}

impl TexelBaker<'_> {
    /// `samples` points over texel (x, y) (Owen-scrambled Sobol; the texel's own
    /// sample point with one), each searched, expressed in the requested space and
    /// averaged; the low-poly's own normal where every ray misses.
    fn texel(&self, x: u32, y: u32, ts: &TexelSample) -> TexelOut {
        let (s, lg) = (self.s, self.lg);
        let tri = ts.tri as usize;
        // The texel's copy of the triangle: its uvs shifted by the whole tile it
        // was rasterized at (material UVs repeat).
        let tile = Vec2::new(ts.tile[0] as f32, ts.tile[1] as f32);
        let uv = lg.shading[tri].uv0.map(|u| (u - tile) * s.resolution as f32);
        let sampler = TexelSampler::new(s.seed, 0, x, y);
        let (mut sum, mut hits, mut disp, mut ao, mut rays) = (Vec3::ZERO, 0u32, 0.0f32, 0.0f32, 0u64);
        let sh = &lg.shading[tri];
        for k in 0..s.samples {
            let (b1, b2) = if s.samples == 1 {
                (ts.b1, ts.b2)
            } else {
                let j = sampler.get_2d(k, 0);
                let (b1, b2, _) = closest_point_barycentric(uv, Vec2::new(x as f32 + j[0], y as f32 + j[1]));
                (b1, b2)
            };
            let (b1, b2) = inset(b1, b2);
            let b = [1.0 - b1 - b2, b1, b2];
            let p = lg.positions[tri][0] * b[0] + lg.positions[tri][1] * b[1] + lg.positions[tri][2] * b[2];
            let n_i = sh.n[0] * b[0] + sh.n[1] * b[1] + sh.n[2] * b[2];
            let n = n_i.normalize_or(sh.ng);
            let Some((h, signed)) = self.search.find(tri, b, p, n, &mut rays) else {
                continue;
            };
            let (q, nh) = self.search.high.surface(h.tri, h.b1, h.b2);
            let c = match s.space {
                Space::Object => self.to_object[lg.source[tri].instance as usize] * nh,
                Space::Tangent => frames::to_tangent(&self.frames[tri], b, n_i, n, nh),
            };
            sum += c.normalize_or(Vec3::Z);
            hits += 1;
            disp += signed * self.scale;
            if s.ao_samples > 0 {
                let t = self.search.tracer;
                ao += ao::occlusion(
                    t,
                    self.search.high,
                    &h,
                    q,
                    nh,
                    &sampler,
                    k,
                    s.ao_samples,
                    self.ao_dist,
                    &mut rays,
                );
            }
        }
        if hits == 0 {
            let n = (sh.n[0] * (1.0 - ts.b1 - ts.b2) + sh.n[1] * ts.b1 + sh.n[2] * ts.b2).normalize_or(sh.ng);
            let own = match s.space {
                Space::Tangent => Vec3::Z,
                Space::Object => (self.to_object[lg.source[tri].instance as usize] * n).normalize_or(Vec3::Z),
            };
            return TexelOut {
                n: own,
                miss: true,
                disp: 0.0,
                ao: 1.0,
                rays,
            };
        }
        TexelOut {
            n: sum.normalize_or(Vec3::Z),
            miss: false,
            disp: disp / hits as f32,
            ao: ao / hits as f32,
            rays,
        }
    }
}

/// Gutters within `padding` texels take the nearest covered texel of their chart
/// (flat elsewhere); the maps, masks and counts of the bake.
fn assemble(
    s: &MeshSettings,
    raster: &AtlasRaster,
    texels: Vec<Option<TexelOut>>,
    tangents: Tangents,
    max_distance: f32,
    mut warnings: Vec<String>,
) -> MeshBake {
    let res = s.resolution;
    let n = (res * res) as usize;
    let chart: Vec<Option<u32>> = raster.texels.iter().map(|t| t.map(|t| t.chart)).collect();
    let covered: Vec<bool> = texels.iter().map(Option::is_some).collect();
    let src = dilate::dilate(res as usize, res as usize, &chart, &covered);
    let pick = |i: usize| -> Option<&TexelOut> {
        let j = src[i];
        if j == u32::MAX {
            return None;
        }
        let (x, y, sx, sy) = (
            i % res as usize,
            i / res as usize,
            j as usize % res as usize,
            j as usize / res as usize,
        );
        let d2 = (x as i64 - sx as i64).pow(2) + (y as i64 - sy as i64).pow(2);
        (d2 <= (s.padding as i64).pow(2))
            .then(|| texels[j as usize].as_ref())
            .flatten()
    };
    // Flat (+Z) outside every chart's padding, in either space.
    let normals: Vec<Vec3> = (0..n).map(|i| pick(i).map_or(Vec3::Z, |t| t.n)).collect();
    let miss: Vec<bool> = texels.iter().map(|t| t.as_ref().is_some_and(|t| t.miss)).collect();
    let displacement = s
        .displacement
        .then(|| (0..n).map(|i| pick(i).map_or(0.0, |t| t.disp)).collect());
    let ao = (s.ao_samples > 0).then(|| (0..n).map(|i| pick(i).map_or(1.0, |t| t.ao)).collect());
    let covered_count = covered.iter().filter(|&&c| c).count() as u64;
    let miss_count = miss.iter().filter(|&&m| m).count() as u64;
    if miss_count > 0 {
        warnings.push(format!(
            "{miss_count} of {covered_count} texels found no high-poly surface within the search distance"
        ));
    }
    let rays = texels.iter().flatten().map(|t| t.rays).sum();
    MeshBake {
        size: res,
        normals,
        covered,
        miss,
        covered_count,
        miss_count,
        displacement,
        ao,
        rays,
        max_distance,
        tangents,
        warnings,
    }
}

#[cfg(test)]
mod tests {
    fn bake(high: &Scene, low: &Scene, cage: Option<&Scene>, s: &MeshSettings) -> Result<MeshBake, BakeError> {
        bake_from_mesh(high, low, cage, s, &crate::NoProgress)
    }
    use super::*;
    use crate::normal::encode::{Format, angle_deg, quantize};
    use glam::DMat4;
    use kiln_scene::Primitive;

    /// A UV sphere with smooth normals and latitude–longitude TEXCOORD_0 (v down from the north pole).
    fn sphere(r: f32, seg: u32, rings: u32) -> Primitive {
        let (mut positions, mut normals, mut uv0, mut triangles) = (vec![], vec![], vec![], vec![]);
        for i in 0..=rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..=seg {
                let ph = 2.0 * std::f32::consts::PI * j as f32 / seg as f32;
                let n = Vec3::new(th.sin() * ph.cos(), th.cos(), -th.sin() * ph.sin());
                positions.push(n * r);
                normals.push(n);
                uv0.push(Vec2::new(j as f32 / seg as f32, i as f32 / rings as f32));
            }
        }
        let w = seg + 1;
        for i in 0..rings {
            for j in 0..seg {
                let (a, b, c, d) = (i * w + j, i * w + j + 1, (i + 1) * w + j + 1, (i + 1) * w + j);
                if i != 0 {
                    triangles.push([a, d, b]);
                }
                if i != rings - 1 {
                    triangles.push([b, d, c]);
                }
            }
        }
        Primitive {
            positions,
            normals: Some(normals),
            uv0: Some(uv0),
            uv1: None,
            tangents: None,
            triangles,
            material: None,
        }
    }

    fn scene_of(prim: Primitive, world: DMat4) -> Scene {
        crate::test_scene::scene_of(vec![prim], world)
    }

    /// (texel, low-poly point, low-poly unit normal) of every covered texel, as the bake samples them with 1 spp.
    fn texel_points(low: &Scene, res: u32) -> Vec<(usize, Vec3, Vec3)> {
        let g = Geometry::build_in(
            low,
            Frame {
                center: glam::DVec3::ZERO,
                scale: 1.0,
            },
        );
        let by: Vec<Vec<u32>> = vec![(0..g.len() as u32).collect()];
        let r = rasterize(&g, UvSet::Material, &by, &Placement::identity_for(1), 0, res, res);
        r.texels
            .iter()
            .enumerate()
            .filter_map(|(i, t)| {
                t.map(|t| {
                    let (p, n) = g.surface(t.tri, t.b1, t.b2);
                    (i, p, n)
                })
            })
            .collect()
    }

    /// Exact unit-sphere normal where the ray p + t·n (either direction) meets |x| = r.
    fn sphere_hit_normal(p: Vec3, n: Vec3, r: f64) -> Vec3 {
        let (p, n) = (p.as_dvec3(), n.as_dvec3());
        let b = p.dot(n);
        let c = p.length_squared() - r * r;
        let t = -b + (b * b - c).sqrt(); // the root nearest p for p just inside the sphere
        (p + n * t).normalize().as_vec3()
    }

    fn settings(space: Space) -> MeshSettings {
        MeshSettings {
            resolution: 128,
            space,
            samples: 1,
            padding: 4,
            ..Default::default()
        }
    }

    #[test]
    fn object_space_sphere_matches_the_exact_normal_where_each_ray_meets_it() {
        // High: r = 1 sphere, 256×128; low: 24×12 sphere inscribed in it. The bake's
        // normal must match the analytic sphere normal at the ray's hit to < 0.5°
        // mean; the residual is the high-poly's own faceting (interpolated normals of
        // a 256-gon: ≈ 0.02°).
        let high = scene_of(sphere(1.0, 256, 128), DMat4::IDENTITY);
        let low = scene_of(sphere(1.0, 24, 12), DMat4::IDENTITY);
        let b = bake(&high, &low, None, &settings(Space::Object)).unwrap();
        assert_eq!(b.miss_count, 0);
        let pts = texel_points(&low, 128);
        let mean = pts
            .iter()
            .map(|&(i, p, n)| angle_deg(b.normals[i], sphere_hit_normal(p, n, 1.0)))
            .sum::<f64>()
            / pts.len() as f64;
        assert!(mean < 0.5, "mean error {mean}°");
        assert!(pts.len() > 8000, "{} texels", pts.len());
    }

    #[test]
    fn a_smooth_low_poly_baked_against_itself_is_flat() {
        let s = sphere(1.0, 32, 16);
        let (high, low) = (scene_of(s.clone(), DMat4::IDENTITY), scene_of(s, DMat4::IDENTITY));
        let b = bake(
            &high,
            &low,
            None,
            &MeshSettings {
                samples: 4,
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        assert_eq!(b.miss_count, 0);
        for (i, n) in b.normals.iter().enumerate() {
            assert_eq!(quantize(*n, 8, Format::Xyz), [128, 128, 255], "texel {i}: {n}");
        }
    }

    #[test]
    fn mirroring_high_and_low_together_leaves_the_tangent_space_map_unchanged() {
        // Mirroring the whole setup in X maps the detail, the surface and its
        // frame (t, b, n) to (Mt, Mb, Mn): the tangent-space map is the same, if
        // the bitangent is w·sign(det M)·cross(n, t). Without the sign its y flips
        // on every texel with detail along b.
        let mut bumpy = sphere(1.0, 128, 64);
        bumpy.positions.iter_mut().for_each(|p| {
            let (th, ph) = (p.y.clamp(-1.0, 1.0).acos(), p.z.atan2(p.x));
            *p *= 1.0 + 0.03 * (5.0 * ph).sin() * (4.0 * th).sin();
        });
        bumpy.normals = None;
        let mirror = DMat4::from_scale(glam::DVec3::new(-1.0, 1.0, 1.0));
        let s = settings(Space::Tangent);
        let plain = bake(
            &scene_of(bumpy.clone(), DMat4::IDENTITY),
            &scene_of(sphere(1.0, 24, 12), DMat4::IDENTITY),
            None,
            &s,
        )
        .unwrap();
        let mirrored = bake(
            &scene_of(bumpy, mirror),
            &scene_of(sphere(1.0, 24, 12), mirror),
            None,
            &s,
        )
        .unwrap();
        let (mut worst, mut detail) = (0.0f64, 0usize);
        for (a, b) in plain.normals.iter().zip(&mirrored.normals) {
            worst = worst.max(angle_deg(*a, *b));
            detail += (a.y.abs() > 0.05) as usize;
        }
        assert!(detail > 1000, "the map has detail along b on {detail} texels");
        assert!(worst < 0.05, "mirrored and plain maps differ by up to {worst}°");
    }

    #[test]
    fn tangent_space_decoded_with_the_same_frames_reproduces_the_high_poly() {
        // Decode each texel as the runtime does, normalize(x·t + y·b + z·n) with the
        // MikkTSpace frame at the sample, and compare with the object-space bake of
        // the same rays (< 0.01°: float round-off of the 3×3 solve). The high-poly is a bumpy, faceted sphere (r = 1 + 0.03·sin 6φ·
        // sin 6θ, flat normals) so that the map carries real detail: under 10 % of
        // its texels may be flat.
        let mut bumpy = sphere(1.0, 256, 128);
        bumpy.positions.iter_mut().for_each(|p| {
            let (th, ph) = (p.y.clamp(-1.0, 1.0).acos(), p.z.atan2(p.x));
            *p *= 1.0 + 0.03 * (6.0 * ph).sin() * (6.0 * th).sin();
        });
        bumpy.normals = None;
        let high = scene_of(bumpy, DMat4::IDENTITY);
        let low = scene_of(sphere(1.0, 24, 12), DMat4::IDENTITY);
        let ts = bake(&high, &low, None, &settings(Space::Tangent)).unwrap();
        let os = bake(&high, &low, None, &settings(Space::Object)).unwrap();
        let g = Geometry::build_in(&low, Frame::enclosing(&[&high, &low]));
        let r = rasterize(
            &g,
            UvSet::Material,
            &[(0..g.len() as u32).collect()],
            &Placement::identity_for(1),
            0,
            128,
            128,
        );
        let tg = kiln_scene::tangent::mikktspace(&low.meshes[0].primitives[0]).unwrap();
        let (mut worst, mut flat) = (0.0f64, 0usize);
        for (i, t) in r.texels.iter().enumerate() {
            let Some(t) = t else { continue };
            let src = g.source[t.tri as usize];
            let sh = &g.shading[t.tri as usize];
            let (b1, b2) = inset(t.b1, t.b2);
            let b0 = 1.0 - b1 - b2;
            let n = sh.n[0] * b0 + sh.n[1] * b1 + sh.n[2] * b2;
            let c: Vec<[f32; 4]> = (0..3).map(|k| tg[src.triangle as usize * 3 + k]).collect();
            let tan = Vec3::new(c[0][0], c[0][1], c[0][2]) * b0
                + Vec3::new(c[1][0], c[1][1], c[1][2]) * b1
                + Vec3::new(c[2][0], c[2][1], c[2][2]) * b2;
            let bit = n.cross(tan) * c[0][3];
            let m = ts.normals[i];
            let decoded = (tan * m.x + bit * m.y + n * m.z).normalize();
            worst = worst.max(angle_deg(decoded, os.normals[i]));
            flat += (quantize(m, 8, Format::Xyz) == [128, 128, 255]) as usize;
        }
        assert!(
            worst < 0.01,
            "decoded tangent-space normal differs from object space by {worst}°"
        );
        assert!(
            flat < r.texels.iter().flatten().count() / 10,
            "the map is mostly flat ({flat})"
        );
    }

    fn plane(normal: Vec3, y: f32) -> Primitive {
        // A 2×2 quad centred at (0, y, 0) perpendicular to `normal`, u along its +X-ish
        // tangent, v along +Z-ish (down the image).
        let n = normal.normalize();
        let t = (Vec3::X - n * n.x).normalize();
        let bz = n.cross(t) * -1.0; // +Z-ish
        let c = Vec3::new(0.0, y, 0.0);
        let positions = vec![c - t - bz, c + t - bz, c + t + bz, c - t + bz];
        Primitive {
            positions,
            normals: Some(vec![n; 4]),
            uv0: Some(vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.0, 1.0),
            ]),
            uv1: None,
            tangents: None,
            triangles: vec![[0, 2, 1], [0, 3, 2]],
            material: None,
        }
    }

    #[test]
    fn green_is_up_the_image_and_red_is_plus_u() {
        // Low: plane facing +Y, u along +X, glTF v along +Z (down the image). High:
        // the same plane tilted to N = normalize(0.2, 1, −0.3), i.e. leaning towards
        // +u and towards the top of the image. OpenGL tangent space: t = +X, b = −Z,
        // so the map must hold exactly normalize(0.2, 0.3, 1).
        let tilt = Vec3::new(0.2, 1.0, -0.3).normalize();
        let high = scene_of(plane(tilt, 0.0), DMat4::IDENTITY);
        let low = scene_of(plane(Vec3::Y, 0.0), DMat4::IDENTITY);
        let b = bake(
            &high,
            &low,
            None,
            &MeshSettings {
                max_distance: Some(1.0),
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        let expected = Vec3::new(0.2, 0.3, 1.0).normalize();
        let centre = b.normals[64 * 128 + 64];
        assert!(angle_deg(centre, expected) < 1e-3, "{centre} vs {expected}");
        let q = quantize(centre, 8, Format::Xyz);
        assert!(q[0] > 128 && q[1] > 128, "red and green above 128: {q:?}");
    }

    #[test]
    fn rays_pass_through_the_cut_out_parts_of_a_masked_high_poly() {
        // Low: the plane facing +Y at y = 0. High: the tilted plane of
        // `green_is_up_the_image_and_red_is_plus_u` through (0, 0.2, 0) (0.1 to
        // 0.3 above the low-poly along the texels tested), MASK with its
        // texture's alpha 0 on u < ½ and 1 beyond (4 × 1 texels, clamped), and
        // above it at y = 0.5 a flat plane. Where the tilted
        // plane is cut out, the search finds the flat one: tangent-space
        // (0, 0, 1); elsewhere the tilted one's normalize(0.2, 0.3, 1). The
        // same high-poly made OPAQUE gives the tilted normal everywhere.
        let tilt = Vec3::new(0.2, 1.0, -0.3).normalize();
        let mut cut = plane(tilt, 0.2);
        cut.material = Some(0);
        let high = |mode: kiln_scene::AlphaMode| {
            let mut h = crate::test_scene::scene_of(vec![cut.clone(), plane(Vec3::Y, 0.5)], DMat4::IDENTITY);
            h.materials.push(kiln_scene::Material {
                base_color_texture: Some(kiln_scene::TextureRef {
                    texture: 0,
                    tex_coord: 0,
                }),
                alpha_mode: mode,
                ..Default::default()
            });
            let alpha = [0.0, 0.0, 1.0, 1.0].map(|a| glam::Vec4::new(1.0, 1.0, 1.0, a));
            let clamp = kiln_scene::Wrap::ClampToEdge;
            h.textures
                .push(kiln_scene::Texture::from_texels("cut", 4, 1, alpha.to_vec()).with_wrap(clamp, clamp));
            h
        };
        let low = scene_of(plane(Vec3::Y, 0.0), DMat4::IDENTITY);
        let s = MeshSettings {
            max_distance: Some(1.0),
            ..settings(Space::Tangent)
        };
        let tilted = Vec3::new(0.2, 0.3, 1.0).normalize();
        let masked = bake(&high(kiln_scene::AlphaMode::Mask { cutoff: 0.5 }), &low, None, &s).unwrap();
        let opaque = bake(&high(kiln_scene::AlphaMode::Opaque), &low, None, &s).unwrap();
        // Texels a quarter and three quarters along u (the tilted plane's u
        // there is within 0.01 of the low-poly's: far from the cutoff at ½).
        for (x, want) in [(32, Vec3::Z), (96, tilted)] {
            let got = masked.normals[64 * 128 + x];
            assert!(angle_deg(got, want) < 1e-3, "masked, texel {x}: {got} vs {want}");
            let solid = opaque.normals[64 * 128 + x];
            assert!(angle_deg(solid, tilted) < 1e-3, "opaque, texel {x}: {solid}");
        }
    }

    #[test]
    fn texture_coordinates_outside_the_unit_square_wrap_into_the_map() {
        // glTF's default sampler repeats TEXCOORD_0, so a low-poly whose uvs sit in
        // [1, 2]² (DamagedHelmet's v does) must bake exactly the map of the same
        // mesh in [0, 1]²: before, it covered no texel. Uvs shifted by half a tile
        // straddle the map's edge and give that map rolled by half its width.
        let tilt = Vec3::new(0.2, 1.0, -0.3).normalize();
        let high = scene_of(plane(tilt, 0.0), DMat4::IDENTITY);
        let shifted = |d: Vec2| {
            let mut p = plane(Vec3::Y, 0.0);
            p.uv0.as_mut().unwrap().iter_mut().for_each(|u| *u += d);
            scene_of(p, DMat4::IDENTITY)
        };
        let s = MeshSettings {
            max_distance: Some(1.0),
            samples: 4,
            ..settings(Space::Tangent)
        };
        let base = bake(&high, &shifted(Vec2::ZERO), None, &s).unwrap();
        let tile = bake(&high, &shifted(Vec2::ONE), None, &s).unwrap();
        assert_eq!(base.covered_count, 128 * 128);
        assert_eq!(tile.covered_count, base.covered_count);
        assert_eq!(tile.normals, base.normals, "uv + (1, 1) bakes the same map");
        let half = bake(&high, &shifted(Vec2::new(0.5, 0.0)), None, &s).unwrap();
        assert_eq!(half.covered_count, base.covered_count);
        // The tilted high-poly does not reach under the low-poly's rim (rays there
        // miss in every bake; the jitter is seeded per texel, so which rim texels
        // miss differs with the roll): compare where both found the surface.
        let mut compared = 0;
        for y in 0..128 {
            for x in 0..128 {
                let (i, j) = (y * 128 + x, y * 128 + (x + 64) % 128);
                if base.miss[i] || half.miss[j] {
                    continue;
                }
                let (a, b) = (base.normals[i], half.normals[j]);
                assert!(angle_deg(a, b) < 1e-3, "texel ({x}, {y}): {a} vs {b}");
                compared += 1;
            }
        }
        assert!(compared > 15_000, "{compared} texels compared");
    }

    #[test]
    fn search_and_ao_distances_must_be_positive_and_finite() {
        for d in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            for (field, s) in [
                (
                    "max_distance",
                    MeshSettings {
                        max_distance: Some(d),
                        ..Default::default()
                    },
                ),
                (
                    "ao_distance",
                    MeshSettings {
                        ao_distance: Some(d),
                        ..Default::default()
                    },
                ),
            ] {
                let e = s.validate().expect_err("rejected");
                assert!(e.to_string().contains(field), "{d}: {e}");
            }
        }
        let ok = MeshSettings {
            max_distance: Some(0.01),
            ao_distance: Some(2.0),
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
    }

    #[test]
    fn misses_are_counted_and_keep_the_low_poly_normal() {
        let high = scene_of(
            sphere(1.0, 16, 8),
            DMat4::from_translation(glam::DVec3::new(50.0, 0.0, 0.0)),
        );
        let low = scene_of(plane(Vec3::Y, 0.0), DMat4::IDENTITY);
        let b = bake(
            &high,
            &low,
            None,
            &MeshSettings {
                max_distance: Some(0.5),
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        assert!(b.covered_count > 10_000);
        assert_eq!(b.miss_count, b.covered_count);
        assert!(b.normals.iter().all(|n| *n == Vec3::Z));
        assert!(b.warnings.iter().any(|w| w.contains("found no high-poly surface")));
    }

    #[test]
    fn cage_rays_give_the_same_map_as_normal_rays_on_a_sphere() {
        // On a sphere the cage (the low-poly scaled by 1.2) sends rays along the same
        // radial lines as the low-poly normals would, up to interpolation: < 0.2° mean.
        let high = scene_of(sphere(1.0, 256, 128), DMat4::IDENTITY);
        let low = scene_of(sphere(1.0, 24, 12), DMat4::IDENTITY);
        let cage = scene_of(sphere(1.2, 24, 12), DMat4::IDENTITY);
        let a = bake(&high, &low, None, &settings(Space::Object)).unwrap();
        let c = bake(&high, &low, Some(&cage), &settings(Space::Object)).unwrap();
        assert_eq!(c.miss_count, 0);
        let mut sum = 0.0;
        let mut n = 0;
        for i in 0..a.normals.len() {
            if a.covered[i] {
                sum += angle_deg(a.normals[i], c.normals[i]);
                n += 1;
            }
        }
        assert!(sum / (n as f64) < 0.2, "mean difference {}°", sum / n as f64);
    }

    #[test]
    fn displacement_is_the_signed_distance_to_the_high_poly() {
        // High sphere r = 1.05 around a low sphere inscribed in r = 1: each texel's
        // displacement is t with |p + t·n| = 1.05 (< 2e-3: the high-poly's own
        // faceting at 256 segments is 1.05·(1 − cos(π/256)) ≈ 8e-5, plus float).
        let high = scene_of(sphere(1.05, 256, 128), DMat4::IDENTITY);
        let low = scene_of(sphere(1.0, 24, 12), DMat4::IDENTITY);
        let b = bake(
            &high,
            &low,
            None,
            &MeshSettings {
                displacement: true,
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        let d = b.displacement.unwrap();
        for (i, p, n) in texel_points(&low, 128) {
            let (pd, nd) = (p.as_dvec3(), n.as_dvec3());
            let bb = pd.dot(nd);
            let t = -bb + (bb * bb - (pd.length_squared() - 1.05 * 1.05)).sqrt();
            assert!((d[i] as f64 - t).abs() < 2e-3, "texel {i}: {} vs {t}", d[i]);
        }
    }

    #[test]
    fn ambient_occlusion_is_one_in_the_open_and_zero_in_a_closed_box() {
        let open = scene_of(plane(Vec3::Y, 0.0), DMat4::IDENTITY);
        let b = bake(
            &open,
            &open,
            None,
            &MeshSettings {
                ao_samples: 16,
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        assert_eq!(b.miss_count, 0, "the plane finds itself");
        let ao = b.ao.unwrap();
        assert!(b.covered.iter().zip(&ao).all(|(c, a)| !c || *a == 1.0));
        // The same plane under a lid 0.1 above it, with AO rays reaching 10: every ray is blocked
        // except those escaping sideways through the 2×2 × 0.1 gap, so AO is small (< 0.25).
        let mut lid = plane(Vec3::NEG_Y, 0.1);
        lid.positions.iter_mut().for_each(|p| {
            p.x *= 20.0;
            p.z *= 20.0;
        });
        let mut high = scene_of(plane(Vec3::Y, 0.0), DMat4::IDENTITY);
        high.meshes[0].primitives.push(lid);
        let b = bake(
            &high,
            &open,
            None,
            &MeshSettings {
                ao_samples: 64,
                ao_distance: Some(10.0),
                max_distance: Some(0.05),
                ..settings(Space::Tangent)
            },
        )
        .unwrap();
        assert_eq!(b.miss_count, 0);
        let ao = b.ao.unwrap();
        let mean: f32 = b
            .covered
            .iter()
            .zip(&ao)
            .filter(|(c, _)| **c)
            .map(|(_, a)| *a)
            .sum::<f32>()
            / b.covered_count as f32;
        assert!(mean < 0.05, "AO under a wide lid: {mean}");
    }

    #[test]
    fn open_boundaries_do_not_miss_in_a_self_bake() {
        // Regression (seen on Khronos NormalTangentTest): a quad whose UV rectangle is
        // not texel-aligned clamps its border texels' sample points onto the open
        // boundary, where rays along the normal passed beside the mesh.
        let mut q = plane(Vec3::Y, 0.0);
        // Smooth normals tilted outwards at the rim, as on a dome's edge.
        q.normals = Some(
            q.positions
                .iter()
                .map(|p| (Vec3::Y + Vec3::new(p.x, 0.0, p.z) * 0.7).normalize())
                .collect(),
        );
        q.uv0 = Some(vec![
            Vec2::new(0.103, 0.107),
            Vec2::new(0.897, 0.107),
            Vec2::new(0.897, 0.893),
            Vec2::new(0.103, 0.893),
        ]);
        let s = scene_of(q, DMat4::IDENTITY);
        let b = bake(&s, &s, None, &settings(Space::Tangent)).unwrap();
        assert!(b.covered_count > 10_000);
        assert_eq!(b.miss_count, 0);
    }
}
