//! Kiln's light-map baker.
//!
//! Data flows one way, one module per stage:
//! [`geometry`] (scene → bake-frame triangles) → [`trace`] (BVH) → [`atlas`]
//! (instance regions) → [`raster`] (texel sample points) → [`integrate`] (path
//! tracing per texel, in parallel; [`adaptive`] decides how many paths with
//! `--target-error`) → [`dilate`] (gutters and invalid texels) →
//! [`output`] (EXR atlases, lightmapped glTF, bake.json, written atomically).
//!
//! The library never prints: progress goes through [`Progress`], problems come
//! back as [`BakeError`] or as warnings in [`LightmapBake`].
//!
//! ```no_run
//! use kiln_bake::{bake_lightmap, LightmapSettings, NoProgress};
//! let scene = kiln_scene::load("fixtures/demo/demo.gltf".as_ref()).unwrap();
//! let bake = bake_lightmap(&scene, &LightmapSettings::default(), &NoProgress).unwrap();
//! kiln_bake::output::write(&scene, &bake, "out/demo".as_ref()).unwrap();
//! ```

pub mod adaptive;
pub mod atlas;
pub mod check;
pub mod dilate;
mod error;
pub mod geometry;
pub mod gltf_write;
pub mod integrate;
pub mod lights;
pub mod normal;
pub mod output;
pub mod quality;
pub mod raster;
pub mod sample;
pub mod trace;
pub mod unwrap;

pub use error::BakeError;

use glam::Vec3;
use kiln_scene::Scene;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Settings of a light-map bake (the `kiln bake lightmap` flags).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LightmapSettings {
    /// Width and height of each atlas in texels.
    pub resolution: u32,
    /// Paths per texel.
    pub samples: u32,
    /// Indirect bounces (0 = direct light only).
    pub bounces: u32,
    /// Constant sky radiance (linear RGB), used when `sky_map` is None.
    pub sky: [f32; 3],
    /// Equirectangular environment map (.exr or .hdr).
    pub sky_map: Option<PathBuf>,
    pub seed: u64,
    /// Texels kept free around each chart of a generated layout and around a
    /// copied instance layout.
    pub padding: u32,
    /// Generated layouts: texels per world unit (None: fit everything into
    /// `resolution`²).
    pub texel_density: Option<f32>,
    /// Generated layouts at a fixed density: largest atlas side; more atlases when
    /// the charts do not fit one.
    pub max_resolution: u32,
    /// Repack authored TEXCOORD_1 islands at uniform density too.
    pub repack: bool,
    /// Also write a picture of each atlas's charts (`atlas-<i>.png`).
    pub atlas_picture: bool,
    /// Adaptive sampling: stop a texel once its estimated relative standard error
    /// is at most this (`samples` stays the cap). None: `samples` everywhere.
    pub target_error: Option<f32>,
    /// Adaptive sampling: paths every texel traces before it may stop.
    pub min_samples: u32,
    /// Bake light maps only for instances whose node name is listed (empty: all).
    /// The rest of the scene still occludes and bounces light.
    pub only: Vec<String>,
}

impl Default for LightmapSettings {
    fn default() -> Self {
        LightmapSettings {
            resolution: 512,
            samples: 256,
            bounces: 3,
            sky: [0.0; 3],
            sky_map: None,
            seed: 0,
            padding: 2,
            texel_density: None,
            max_resolution: 4096,
            repack: false,
            atlas_picture: false,
            target_error: None,
            min_samples: 32,
            only: Vec::new(),
        }
    }
}

/// Progress of the long stages; implemented by the CLI's progress bar.
pub trait Progress: Sync {
    fn stage(&self, _name: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn finish_stage(&self) {}
}

/// Reports nothing.
pub struct NoProgress;
impl Progress for NoProgress {}

/// Statistics of one atlas.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AtlasStats {
    pub covered_texels: u64,
    pub valid_texels: u64,
    pub invalid_texels: u64,
    pub unoccluded_texels: u64,
    pub charts: u32,
    pub overlapping_texels: u64,
    /// Texels touched by two different charts (see [`raster::AtlasRaster::shared_texels`]).
    pub shared_texels: u64,
    /// Mean and maximum E/π over valid texels.
    pub mean: [f32; 3],
    pub max: [f32; 3],
    /// Estimated relative RMSE of the atlas, √(Σ σ̂²ᵢ/nᵢ) / √(Σ |Eᵢ|²) over valid
    /// texels and RGB: the error measure of the benchmarks, predicted from each
    /// texel's sample variance (conservative for the Sobol sampler).
    pub estimated_rel_rmse: f64,
    /// Mean path samples per covered texel.
    pub mean_samples: f64,
}

/// One baked atlas: RGBA, RGB = E/π, A = 1 for valid texels and 0 elsewhere.
#[derive(Debug, Clone)]
pub struct Atlas {
    pub width: u32,
    pub height: u32,
    /// Chart of each texel (u32::MAX in gutters), for pictures of the layout.
    pub charts: Vec<u32>,
    pub rgba: Vec<[f32; 4]>,
    pub stats: AtlasStats,
}

/// Time spent per stage, in seconds.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Timings {
    pub unwrap: f64,
    pub geometry: f64,
    pub bvh: f64,
    pub layout: f64,
    pub raster: f64,
    pub trace: f64,
    pub dilate: f64,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BakeStats {
    pub triangles: u64,
    pub degenerate_triangles: u64,
    pub texels: u64,
    pub rays: u64,
    pub mrays_per_s: f64,
    pub dropped_samples: u64,
    pub relocated_instances: u64,
    /// Path samples traced over all texels (pilot included).
    pub samples_traced: u64,
}

/// What the bake skipped, and why (the end-of-bake summary and bake.json `skipped`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Skipped {
    /// Instances with no light map: (node, name, reason).
    pub receivers: Vec<SkippedNode>,
    /// Instances rays pass through (`extras.kiln.cast_shadows = false`).
    pub non_casters: Vec<SkippedNode>,
    /// Punctual lights dropped before the bake: (name, reason).
    pub lights: Vec<SkippedLight>,
    /// Shadow rays not traced because a light could not reach the shading point.
    pub light_samples_culled: integrate::Culled,
    /// Adaptive sampling: texels that stopped before the cap, and path samples not
    /// traced compared with `samples` everywhere.
    pub converged_texels: u64,
    pub samples_saved: u64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SkippedNode {
    pub node: usize,
    pub name: String,
    pub reason: String,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SkippedLight {
    pub name: String,
    pub reason: String,
}

/// Instances that get light maps: `extras.kiln.lightmap` and `--only` (see
/// [`LightmapSettings::only`]), with the skipped ones and why.
pub fn receivers(scene: &Scene, settings: &LightmapSettings) -> Result<(Vec<bool>, Vec<SkippedNode>), BakeError> {
    for name in &settings.only {
        if !scene.instances.iter().any(|i| &i.name == name) {
            let mut names: Vec<&str> = scene.instances.iter().map(|i| i.name.as_str()).collect();
            names.dedup();
            let more = if names.len() > 12 { ", …" } else { "" };
            names.truncate(12);
            return Err(BakeError::Settings(format!(
                "--only {name}: no node with a mesh has that name (nodes: {}{more})",
                names.join(", ")
            )));
        }
    }
    let mut skipped = Vec::new();
    let flags = scene
        .instances
        .iter()
        .map(|i| {
            let reason = if !i.flags.lightmap {
                Some("extras.kiln.lightmap is false")
            } else if !settings.only.is_empty() && !settings.only.contains(&i.name) {
                Some("not named by --only")
            } else {
                None
            };
            if let Some(r) = reason {
                skipped.push(SkippedNode {
                    node: i.node,
                    name: i.name.clone(),
                    reason: r.into(),
                });
            }
            reason.is_none()
        })
        .collect();
    Ok((flags, skipped))
}

/// A finished bake, not yet written.
#[derive(Debug, Clone)]
pub struct LightmapBake {
    pub settings: LightmapSettings,
    pub atlases: Vec<Atlas>,
    pub placements: Vec<atlas::Placement>,
    pub stats: BakeStats,
    pub timings: Timings,
    pub warnings: Vec<String>,
    /// Light-map UVs Kiln generated, for meshes that had none.
    pub generated: Option<unwrap::Generated>,
    /// Quality of the layout the bake used.
    pub layout: quality::LayoutQuality,
    pub skipped: Skipped,
    /// Estimated relative RMSE of the whole bake (see [`AtlasStats::estimated_rel_rmse`]).
    pub estimated_rel_rmse: f64,
}

fn build_sky(settings: &LightmapSettings) -> Result<lights::Sky, BakeError> {
    let sky = Vec3::from_array(settings.sky);
    if !sky.is_finite() || sky.min_element() < 0.0 {
        return Err(BakeError::Settings(format!(
            "--sky must be finite and non-negative, got {:?}",
            settings.sky
        )));
    }
    Ok(match &settings.sky_map {
        None => lights::Sky::Constant(sky),
        Some(p) => {
            let img = kiln_scene::load_float_image(p).map_err(|e| BakeError::SkyMap {
                path: p.clone(),
                message: e.to_string(),
            })?;
            let texels = img
                .texels
                .iter()
                .map(|t| Vec3::new(t[0], t[1], t[2]).max(Vec3::ZERO))
                .collect();
            lights::Sky::Map(lights::EnvMap::new(img.width, img.height, texels))
        }
    })
}

/// The layout stage of a light-map bake: generated UVs where needed, bake-frame
/// geometry, atlas placements and the texel rasterization, with its quality.
pub struct Plan {
    pub generated: Option<unwrap::Generated>,
    pub geom: geometry::Geometry,
    /// Bake triangles of each instance.
    pub by_instance: Vec<Vec<u32>>,
    pub placements: Vec<atlas::Placement>,
    pub rasters: Vec<raster::AtlasRaster>,
    pub relocated: usize,
    pub quality: quality::LayoutQuality,
    /// Instances that get no light map, and why.
    pub skipped_receivers: Vec<SkippedNode>,
    pub timings: Timings,
    pub warnings: Vec<String>,
}

impl Plan {
    /// The scene the plan refers to: `input`, or its copy with generated UVs.
    pub fn scene<'a>(&'a self, input: &'a Scene) -> &'a Scene {
        self.generated.as_ref().map_or(input, |g| &g.scene)
    }
}

/// Lay out `scene`'s light maps (the first half of [`bake_lightmap`], and all of `kiln unwrap`).
pub fn plan_layout(scene: &Scene, settings: &LightmapSettings) -> Result<Plan, BakeError> {
    if settings.resolution == 0 || settings.resolution > 16384 {
        return Err(BakeError::Settings(format!(
            "--resolution must be 1..=16384, got {}",
            settings.resolution
        )));
    }
    if let Some(t) = settings.texel_density {
        if !(t > 0.0 && t.is_finite()) {
            return Err(BakeError::Settings(format!(
                "--texel-density must be positive, got {t}"
            )));
        }
    }
    let mut timings = Timings::default();
    let mut warnings = scene.warnings.clone();
    let (receive, skipped_receivers) = receivers(scene, settings)?;
    if !receive.contains(&true) {
        return Err(BakeError::Settings(
            "no instance receives a light map (extras.kiln.lightmap is false, or none is named by --only)".into(),
        ));
    }
    // Light-map UVs for meshes without TEXCOORD_1.
    let t = Instant::now();
    let mut needs = if settings.repack {
        unwrap::all_meshes(scene, &receive)
    } else {
        unwrap::meshes_needing_uvs(scene, &receive)
    };
    // Authored layouts that would have to move (they collide with another mesh's, or
    // belong to a further instance) but are too large to fit an atlas whole are
    // repacked by the unwrapper instead, keeping their islands.
    let mut trial_geom = None;
    if needs.len() < unwrap::all_meshes(scene, &receive).len() {
        let geom0 = geometry::Geometry::build(scene);
        let mut by0 = vec![Vec::new(); scene.instances.len()];
        for (i, s) in geom0.source.iter().enumerate() {
            if receive[s.instance as usize] && !needs.contains(&scene.instances[s.instance as usize].mesh) {
                by0[s.instance as usize].push(i as u32);
            }
        }
        let trial = atlas::layout(scene, &geom0, &by0, settings.resolution, settings.padding)?;
        let mut moved: Vec<usize> = trial
            .unplaced
            .iter()
            .map(|&i| scene.instances[i as usize].mesh)
            .collect();
        moved.sort_unstable();
        moved.dedup();
        if !moved.is_empty() {
            warnings.push(format!(
                "{} meshes' authored TEXCOORD_1 could not be placed whole in {r}² atlases (layouts overlapping others' and too large to move); their islands were repacked at uniform density",
                moved.len(),
                r = settings.resolution
            ));
            needs.extend(moved);
            needs.sort_unstable();
            needs.dedup();
        }
        trial_geom = Some(geom0);
    }
    let generated = if needs.is_empty() {
        None
    } else {
        let density = match settings.texel_density {
            Some(texels_per_unit) => unwrap::Density::Fixed {
                texels_per_unit,
                max_resolution: settings.max_resolution,
            },
            None => unwrap::Density::Fit {
                resolution: settings.resolution,
            },
        };
        let g = unwrap::generate(scene, &receive, &needs, density, settings.padding, 0)?;
        warnings.push(format!(
            "generated light-map UVs for {} meshes without TEXCOORD_1: {} charts in {} atlases of {}², {:.2} texels per unit",
            needs.len(),
            g.charts,
            g.atlases,
            g.atlas_size,
            g.texels_per_unit
        ));
        Some(g)
    };
    let scene = generated.as_ref().map_or(scene, |g| &g.scene);
    timings.unwrap = t.elapsed().as_secs_f64();

    let t = Instant::now();
    // Without generated UVs the scene is the input, whose geometry the trial built.
    let geom = match trial_geom {
        Some(g) if generated.is_none() => g,
        _ => geometry::Geometry::build(scene),
    };
    if geom.is_empty() {
        return Err(BakeError::Empty(scene.path.clone()));
    }
    if geom.degenerate > 0 {
        warnings.push(format!(
            "{} degenerate triangles (zero area, repeated vertices or slivers) skipped",
            geom.degenerate
        ));
    }
    let mut by_instance = vec![Vec::new(); scene.instances.len()];
    for (i, s) in geom.source.iter().enumerate() {
        by_instance[s.instance as usize].push(i as u32);
    }
    timings.geometry = t.elapsed().as_secs_f64();

    // Authored layouts first (atlas 0 onwards), generated ones after them.
    let t = Instant::now();
    let res = settings.resolution;
    let authored: Vec<Vec<u32>> = by_instance
        .iter()
        .zip(&scene.instances)
        .zip(&receive)
        .map(|((tris, inst), &r)| {
            if !r || needs.contains(&inst.mesh) {
                Vec::new()
            } else {
                tris.clone()
            }
        })
        .collect();
    let mut layout = if authored.iter().any(|t| !t.is_empty()) {
        let l = atlas::layout(scene, &geom, &authored, res, settings.padding)?;
        if let Some(&i) = l.unplaced.first() {
            let inst = &scene.instances[i as usize];
            return Err(BakeError::Layout(format!(
                "instance '{}' (node {}): its light-map UVs do not fit a {res}² atlas",
                inst.name, inst.node
            )));
        }
        l
    } else {
        atlas::Layout {
            placements: Vec::new(),
            atlases: 0,
            relocated: 0,
            unplaced: Vec::new(),
        }
    };
    let mut sizes = vec![res; layout.atlases as usize];
    if let Some(g) = &generated {
        let first = layout.atlases;
        layout.placements.extend(g.placements.iter().map(|p| atlas::Placement {
            atlas: p.atlas + first,
            ..*p
        }));
        sizes.extend(std::iter::repeat_n(g.atlas_size, g.atlases as usize));
        layout.atlases += g.atlases;
    }
    timings.layout = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let rasters: Vec<raster::AtlasRaster> = (0..layout.atlases)
        .map(|a| {
            raster::rasterize(
                &geom,
                &by_instance,
                &layout.placements,
                a,
                sizes[a as usize],
                sizes[a as usize],
            )
        })
        .collect();
    let layout_quality = quality::measure(&geom, &by_instance, &layout.placements, &rasters);
    timings.raster = t.elapsed().as_secs_f64();
    for (a, r) in rasters.iter().enumerate() {
        if r.shared_texels > 0 {
            warnings.push(format!(
                "atlas {a}: {} texels are touched by two charts, so filtering blends them; raise --padding",
                r.shared_texels
            ));
        }
        if r.overlapping_texels > 0 {
            warnings.push(format!(
                "atlas {a}: {} texels lie inside triangles of two different charts (overlapping TEXCOORD_1)",
                r.overlapping_texels
            ));
        }
    }

    Ok(Plan {
        generated,
        geom,
        by_instance,
        placements: layout.placements,
        rasters,
        relocated: layout.relocated,
        quality: layout_quality,
        skipped_receivers,
        timings,
        warnings,
    })
}

/// Bake light maps for every mesh instance of `scene`.
pub fn bake_lightmap(
    scene: &Scene,
    settings: &LightmapSettings,
    progress: &dyn Progress,
) -> Result<LightmapBake, BakeError> {
    if settings.resolution == 0 || settings.resolution > 16384 {
        return Err(BakeError::Settings(format!(
            "--resolution must be 1..=16384, got {}",
            settings.resolution
        )));
    }
    if settings.samples == 0 {
        return Err(BakeError::Settings("--samples must be at least 1".into()));
    }
    if let Some(e) = settings.target_error {
        if !(e > 0.0 && e.is_finite()) {
            return Err(BakeError::Settings(format!("--target-error must be positive, got {e}")));
        }
    }
    if settings.bounces > 64 {
        return Err(BakeError::Settings(format!(
            "--bounces must be at most 64, got {}",
            settings.bounces
        )));
    }
    let sky = build_sky(settings)?;

    let plan = plan_layout(scene, settings)?;
    let scene = plan.scene(scene);
    let (geom, rasters) = (&plan.geom, &plan.rasters);
    let mut timings = plan.timings.clone();
    let mut warnings = plan.warnings.clone();
    let t = Instant::now();
    let mut skipped = Skipped {
        receivers: plan.skipped_receivers.clone(),
        non_casters: scene
            .instances
            .iter()
            .filter(|i| !i.flags.cast_shadows)
            .map(|i| SkippedNode {
                node: i.node,
                name: i.name.clone(),
                reason: "extras.kiln.cast_shadows is false".into(),
            })
            .collect(),
        ..Default::default()
    };
    // Lights that cannot reach any surface are dropped here; the rest are culled
    // per shading point (range, cone, horizon) before any shadow ray.
    let (lo, hi) = geom
        .positions
        .iter()
        .flatten()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(*p), hi.max(*p))
        });
    let mut punctual = Vec::new();
    for (l, p) in scene
        .lights
        .iter()
        .zip(lights::Punctual::from_scene(scene, &geom.frame))
    {
        let reason = if p.intensity.max_element() <= 0.0 {
            Some("zero intensity")
        } else if !p.reaches_box(lo, hi) {
            Some("its range reaches no surface")
        } else {
            None
        };
        match reason {
            Some(r) => skipped.lights.push(SkippedLight {
                name: l.name.clone(),
                reason: r.into(),
            }),
            None => punctual.push(p),
        }
    }
    let emitters = lights::Emitters::build(geom, scene);
    if punctual.is_empty() && emitters.is_empty() && sky.is_black() {
        warnings.push(
            "the scene has no lights, no emissive materials and a black sky: the light maps will be black".into(),
        );
    }
    timings.geometry += t.elapsed().as_secs_f64();
    let t = Instant::now();
    let casts: Vec<bool> = scene.instances.iter().map(|i| i.flags.cast_shadows).collect();
    let tracer = trace::Tracer::build_subset(&geom.positions, |t| casts[geom.source[t].instance as usize]);
    timings.bvh = t.elapsed().as_secs_f64();
    let ctx = integrate::Context {
        scene,
        geom,
        tracer: &tracer,
        punctual: &punctual,
        emitters: &emitters,
        sky: &sky,
        samples: settings.samples,
        bounces: settings.bounces,
        seed: settings.seed,
    };
    let total: u64 = rasters
        .iter()
        .map(|r| r.texels.iter().filter(|t| t.is_some()).count() as u64)
        .sum();
    let t = Instant::now();
    // Every texel of atlas `a`, rows in parallel; rayon's ordered collect keeps the
    // output independent of scheduling.
    let per_texel = |stage: &str, f: &(dyn Fn(usize, u32, u32, u32) -> Option<integrate::TexelResult> + Sync)| {
        progress.stage(stage, total);
        let out: Vec<Vec<Option<integrate::TexelResult>>> = rasters
            .iter()
            .enumerate()
            .map(|(a, r)| {
                let rows: Vec<Vec<Option<integrate::TexelResult>>> = (0..r.height)
                    .into_par_iter()
                    .map(|y| {
                        let row: Vec<_> = (0..r.width).map(|x| f(a, x, y, r.width)).collect();
                        progress.advance(row.iter().filter(|t| t.is_some()).count() as u64);
                        row
                    })
                    .collect();
                rows.into_iter().flatten().collect()
            })
            .collect();
        progress.finish_stage();
        out
    };
    let results = match settings.target_error {
        None => per_texel("tracing", &|a, x, y, w| {
            rasters[a].texels[(y * w + x) as usize].map(|ts| ctx.bake_texel(&ts, a as u32, x, y))
        }),
        Some(target) => {
            // Adaptive (see the adaptive module): min_samples everywhere, then rounds
            // that grow each texel towards its Neyman allocation c·σᵢ.
            let (min_samples, cap) = (settings.min_samples.clamp(2, settings.samples), settings.samples);
            let mut res = per_texel("sampling", &|a, x, y, w| {
                rasters[a].texels[(y * w + x) as usize].map(|ts| {
                    let mut r = ctx.start_texel(&ts);
                    ctx.trace_texel(&mut r, a as u32, x, y, min_samples / 2);
                    r.checkpoint();
                    ctx.trace_texel(&mut r, a as u32, x, y, min_samples);
                    r
                })
            });
            let step = min_samples as f64;
            loop {
                let e2 = adaptive::smoothed_err2(rasters, &res);
                let c = adaptive::samples_per_sigma(&res, &e2, target);
                // Each texel's allocation c·σᵢ, in whole steps of min_samples.
                let wanted = |a: usize, i: usize| -> Option<u32> {
                    let r = res[a][i]?;
                    let n = (c * (e2[a][i] as f64 * r.samples as f64).sqrt() / step).ceil() * step;
                    let n = (n.min(cap as f64) as u32).min(2 * r.samples.max(1)).min(cap);
                    (n > r.samples).then_some(n)
                };
                if !(0..res.len()).any(|a| (0..res[a].len()).any(|i| wanted(a, i).is_some())) {
                    break;
                }
                let next = per_texel("refining", &|a, x, y, w| {
                    let i = (y * w + x) as usize;
                    let mut r = res[a][i]?;
                    if let Some(n) = wanted(a, i) {
                        r.checkpoint();
                        ctx.trace_texel(&mut r, a as u32, x, y, n);
                    }
                    Some(r)
                });
                res = next;
            }
            res
        }
    };
    timings.trace = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut stats = BakeStats {
        triangles: geom.len() as u64,
        degenerate_triangles: geom.degenerate as u64,
        relocated_instances: plan.relocated as u64,
        ..Default::default()
    };
    let (mut err_sum, mut ref_sum) = (0.0f64, 0.0f64);
    let mut atlases = Vec::new();
    for (r, res) in rasters.iter().zip(&results) {
        let (w, h) = (r.width as usize, r.height as usize);
        let chart: Vec<Option<u32>> = r.texels.iter().map(|t| t.map(|t| t.chart)).collect();
        let valid: Vec<bool> = res.iter().map(|t| t.is_some_and(|t| t.valid)).collect();
        let src = dilate::dilate(w, h, &chart, &valid);
        let mut st = AtlasStats {
            charts: r.charts,
            overlapping_texels: r.overlapping_texels as u64,
            shared_texels: r.shared_texels as u64,
            ..Default::default()
        };
        let mut sum = glam::DVec3::ZERO;
        let mut max = Vec3::ZERO;
        let (mut e2, mut r2, mut samples) = (0.0f64, 0.0f64, 0u64);
        for t in res.iter().flatten() {
            st.covered_texels += 1;
            stats.rays += t.rays;
            stats.dropped_samples += t.dropped as u64;
            samples += t.samples as u64;
            skipped.light_samples_culled.merge(&t.culled);
            skipped.converged_texels += (t.samples < settings.samples) as u64;
            st.unoccluded_texels += t.unoccluded as u64;
            if t.valid {
                st.valid_texels += 1;
                sum += t.value.as_dvec3();
                max = max.max(t.value);
                e2 += t.err2() as f64;
                r2 += t.value.as_dvec3().length_squared();
            } else {
                st.invalid_texels += 1;
            }
        }
        stats.samples_traced += samples;
        skipped.samples_saved += (st.covered_texels * settings.samples as u64).saturating_sub(samples);
        st.mean_samples = samples as f64 / st.covered_texels.max(1) as f64;
        st.estimated_rel_rmse = (e2 / r2.max(1e-30)).sqrt();
        (err_sum, ref_sum) = (err_sum + e2, ref_sum + r2);
        if st.valid_texels > 0 {
            st.mean = (sum / st.valid_texels as f64).as_vec3().to_array();
        }
        st.max = max.to_array();
        stats.texels += st.covered_texels;
        let rgba = (0..w * h)
            .map(|i| {
                let a = if valid[i] { 1.0 } else { 0.0 };
                match src[i] {
                    u32::MAX => [0.0, 0.0, 0.0, 0.0],
                    j => {
                        let v = res[j as usize].map_or(Vec3::ZERO, |t| t.value);
                        [v.x, v.y, v.z, a]
                    }
                }
            })
            .collect();
        let charts = r.texels.iter().map(|t| t.map_or(u32::MAX, |t| t.chart)).collect();
        atlases.push(Atlas {
            charts,
            width: r.width,
            height: r.height,
            rgba,
            stats: st,
        });
    }
    timings.dilate = t.elapsed().as_secs_f64();
    stats.mrays_per_s = if timings.trace > 0.0 {
        stats.rays as f64 / timings.trace / 1e6
    } else {
        0.0
    };
    let invalid: u64 = atlases.iter().map(|a| a.stats.invalid_texels).sum();
    if invalid > 0 {
        warnings.push(format!(
            "{invalid} texels sample inside or behind geometry; filled from valid neighbours"
        ));
    }
    if stats.dropped_samples > 0 {
        warnings.push(format!("{} non-finite path samples dropped", stats.dropped_samples));
    }
    Ok(LightmapBake {
        settings: settings.clone(),
        atlases,
        placements: plan.placements.clone(),
        stats,
        timings,
        warnings,
        layout: plan.quality.clone(),
        generated: plan.generated,
        skipped,
        estimated_rel_rmse: (err_sum / ref_sum.max(1e-30)).sqrt(),
    })
}
