//! Light maps: path-traced E/π into UV atlases, in named stages.
//!
//! [`settings`] (validated first) → [`plan`] (receivers, [`unwrap`] for meshes
//! without TEXCOORD_1, [`authored`] placement, rasterization, [`quality`]) →
//! [`lights`] (punctual lights dropped when they reach nothing, emitters, sky) →
//! BVH ([`crate::trace`]) → [`integrate`] every texel through the texel driver,
//! in one pass of full paths or in [`cache`] passes that read the previous
//! pass's light maps, with [`adaptive`] sampling when a target error is set →
//! [`calibrate`] the noise estimate against the noise between texels →
//! [`links`] between texels that see each other → [`denoise`] within them →
//! [`reduce`] each atlas
//! (statistics, error estimate, dilation into RGBA) → [`seams`] stitched.
//! [`output`] writes the
//! result (through [`crate::io`]); [`check`] verifies a written bake.

pub mod adaptive;
pub mod alpha;
pub mod authored;
pub mod cache;
pub mod calibrate;
pub mod check;
pub mod denoise;
pub mod directional;
pub mod integrate;
pub mod light_tree;
pub mod lights;
pub mod links;
pub mod output;
pub mod part;
pub mod pilot;
pub mod plan;
pub mod probes;
pub mod quality;
pub mod reduce;
pub mod reflection;
pub mod seams;
pub mod settings;
pub mod shard;
pub mod sparse;
pub mod unwrap;

pub use plan::{Plan, plan_layout};
pub use settings::{Estimator, Indirect, LightmapSettings};

use crate::BakeError;
use crate::texel::driver::{self, Progress};
use crate::texel::footprint::Footprint;
use crate::texel::placement::Placement;
use crate::trace::Tracer;
use kiln_scene::Scene;
use shard::Scope;
use std::time::Instant;

/// Statistics of one atlas.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct AtlasStats {
    pub covered_texels: u64,
    pub valid_texels: u64,
    pub invalid_texels: u64,
    pub unoccluded_texels: u64,
    pub charts: u32,
    pub overlapping_texels: u64,
    /// Texels touched by two different charts (see [`crate::texel::raster::AtlasRaster::shared_texels`]).
    pub shared_texels: u64,
    /// Mean and maximum E/π over valid texels.
    pub mean: [f32; 3],
    pub max: [f32; 3],
    /// Estimated relative RMSE of the atlas, √(Σ eᵢ²) / √(Σ |Eᵢ|²) over valid texels
    /// and RGB, from each texel's error estimate eᵢ = |I_n − I_{n/2}| (see
    /// [`integrate::TexelResult::err2`]): the error measure of the benchmarks.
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
    /// The `-dir` image of a directional bake (see [`directional::image`]):
    /// `width` × `height` × layers RGBA.
    pub dir: Option<Vec<[f32; 4]>>,
    /// The shadow mask (`--mixed shadowmask` with mixed lights): per texel,
    /// the unoccluded fraction of each channel's light × 255, dilated as RGB is.
    pub shadowmask: Option<Vec<[u8; 4]>>,
    pub stats: AtlasStats,
}

/// Time spent per stage, in seconds.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Timings {
    pub unwrap: f64,
    pub geometry: f64,
    pub bvh: f64,
    pub layout: f64,
    pub raster: f64,
    pub trace: f64,
    pub denoise: f64,
    pub dilate: f64,
    /// Seam stitching ([`seams`]); absent from manifests without it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub seams: f64,
    /// The emitter pilot ([`pilot`]); absent from manifests of scenes without
    /// emissive receivers.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub pilot: f64,
    /// Light probes (`--probes`); absent from manifests without them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub probes: f64,
    /// Reflection probes: capture and prefilter (split in the bake's
    /// `reflections`); absent from manifests without them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub reflections: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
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
    /// `--estimator cache`: samples traced by the passes before the last.
    #[serde(default)]
    pub cache_samples: u64,
    /// `--indirect sparse`: the sites, checks and refined texels that traced
    /// indirect light, and the texels that interpolated it. Absent when dense.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sparse: Option<sparse::SparseStats>,
    /// `--seams on`: the seams stitched (see [`seams`]). Absent when off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seams: Option<seams::SeamStats>,
    /// The halves' noise estimate checked against the noise between texels
    /// (see [`calibrate`]). Absent with `--indirect sparse`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_calibration: Option<calibrate::NoiseCalibration>,
}

/// What the bake skipped, and why (the end-of-bake summary and bake.json `skipped`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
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
    /// Light-mapped primitives none of whose texels is valid: they lie entirely
    /// inside or behind other geometry (a part sunk into a wall). Expected, and
    /// so not a `kiln check` failure.
    #[serde(default)]
    pub hidden: Vec<HiddenPrimitive>,
}

/// A primitive whose every texel is invalid (see [`Skipped::hidden`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HiddenPrimitive {
    pub node: usize,
    pub name: String,
    pub mesh: usize,
    pub primitive: usize,
    /// Its texels (by the triangle at their centre), all invalid.
    pub texels: u64,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SkippedNode {
    pub node: usize,
    pub name: String,
    pub reason: String,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SkippedLight {
    pub name: String,
    pub reason: String,
}

/// Light probes as baked: `probes.json`, its visibility bytes, and the rays
/// they took.
pub type ProbeBake = ((kiln_scene::probes::ProbeFile, Vec<u8>), u64);

/// A finished bake, not yet written.
#[derive(Debug, Clone)]
pub struct LightmapBake {
    pub settings: LightmapSettings,
    /// The directional mode written (`settings.directional` with `auto` resolved).
    pub directional: directional::Directional,
    pub atlases: Vec<Atlas>,
    pub placements: Vec<Placement>,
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
    /// Every file the bake read (the scene's, then the sky map), hashed as read.
    pub inputs: Vec<kiln_scene::SourceFile>,
    /// Every scene light's bake mode, by name, when any is not `baked` (else empty).
    pub light_modes: Vec<(String, kiln_scene::LightMode)>,
    /// The lights of the shadow mask's channels (empty without a mask).
    pub shadowmask: Vec<String>,
    /// Light probes (`--probes`): `probes.json`, its visibility bytes, and the
    /// rays they took (not in `stats.rays`, the light maps').
    pub probes: Option<ProbeBake>,
    /// Reflection probes (`--reflection-probe`, probe nodes).
    pub reflections: Option<reflection::ReflectionBake>,
}

/// Bake light maps for every mesh instance of `scene`.
pub fn bake_lightmap(
    scene: &Scene,
    settings: &LightmapSettings,
    progress: &dyn Progress,
) -> Result<LightmapBake, BakeError> {
    let setup = Setup::new(scene, settings)?;
    let traced = setup.trace(Scope::All, progress);
    setup.finish(traced)
}

/// Shard `shard` of a bake of `scene` (see [`shard`]): the last pass of the
/// texels it owns, as a partial bake for [`merge_parts`].
pub fn bake_shard(
    scene: &Scene,
    settings: &LightmapSettings,
    shard: shard::Shard,
    progress: &dyn Progress,
) -> Result<part::LightmapPart, BakeError> {
    if settings.indirect != Indirect::Dense {
        return Err(BakeError::setting(
            "indirect",
            "sparse interpolates between texels of every shard: shards bake --indirect dense",
        ));
    }
    let setup = Setup::new(scene, settings)?;
    let partition = shard::Partition::new(&setup.plan.rasters, shard.count);
    let traced = setup.trace(Scope::Shard(&partition, shard.index), progress);
    Ok(part::Part::new(
        shard,
        scene,
        &setup.plan.rasters,
        settings,
        &setup.inputs,
        traced,
    ))
}

/// The bake the shards `parts` of `scene` add up to, bit for bit that of
/// [`bake_lightmap`] with their settings: the parts are checked to be of this
/// scene, these settings and this Kiln, and to cover every texel once
/// ([`part::check`]); adaptive rounds, links, denoising and dilation run here.
/// Its timings are the merge's own, and `stats.mrays_per_s` is 0.
pub fn merge_parts(
    scene: &Scene,
    parts: &[part::LightmapPart],
    progress: &dyn Progress,
) -> Result<LightmapBake, BakeError> {
    let settings = part::check(parts)?;
    let setup = Setup::new(scene, settings)?;
    part::check_inputs(parts, &setup.inputs)?;
    let partition = shard::Partition::new(&setup.plan.rasters, parts.len() as u32);
    let mut traced = part::assemble(parts, &setup.plan.rasters, &partition)?;
    if settings.target_error.is_some() {
        traced = setup.trace(Scope::Refine(traced.results), progress);
    }
    let mut bake = setup.finish(traced)?;
    // Most rays were traced in other processes: no rate of this one means anything.
    bake.stats.mrays_per_s = 0.0;
    Ok(bake)
}

/// Stages 1–4, which every process of a bake runs alike (a whole bake, a shard,
/// a merge): settings and sky, layout, lights, BVH.
struct Setup<'s> {
    input: &'s Scene,
    settings: &'s LightmapSettings,
    plan: Plan,
    lights: lights::SceneLights,
    tracer: Tracer,
    footprints: Vec<Footprint>,
    directional: directional::Directional,
    /// Each scene light's bake mode.
    modes: Vec<kiln_scene::LightMode>,
    skipped: Skipped,
    timings: Timings,
    warnings: Vec<String>,
    inputs: Vec<kiln_scene::SourceFile>,
}

impl<'s> Setup<'s> {
    fn new(input: &'s Scene, settings: &'s LightmapSettings) -> Result<Setup<'s>, BakeError> {
        // 1. Settings and sky, before any work.
        settings.validate()?;
        let (sky, sky_file) = lights::Sky::from_settings(settings)?;
        let inputs: Vec<kiln_scene::SourceFile> = input.files.iter().cloned().chain(sky_file).collect();
        // 2. Emitters whose reflected light is negligible next to their
        //    emission (a pilot), then the layout without them: UVs,
        //    placements, texel rasters.
        let t = Instant::now();
        let (receive, _) = plan::receivers(input, settings, &[])?;
        let negligible = pilot::negligible_emitters(input, settings, &sky, &receive)?;
        // Recorded only where a pilot ran.
        let pilot_s = negligible.as_ref().map_or(0.0, |_| t.elapsed().as_secs_f64());
        let plan = plan::plan_layout_skipping(input, settings, negligible.as_deref().unwrap_or_default())?;
        let scene = plan.scene(input);
        let geom = &plan.geom;
        let mut timings = plan.timings.clone();
        timings.pilot = pilot_s;
        let mut warnings = plan.warnings.clone();
        // 3. Lights that can reach a surface, and what rays pass through.
        let t = Instant::now();
        let modes = lights::light_modes(scene, &settings.light_modes, settings.mixed)?;
        let lights = lights::SceneLights::gather(scene, geom, sky, &modes, settings.mixed);
        let directional = settings.directional.resolve(scene, &plan.placements);
        warnings.extend(lights.dark_warning());
        let skipped = Skipped {
            receivers: plan.skipped_receivers.clone(),
            non_casters: non_casters(scene),
            lights: lights.dropped.clone(),
            ..Default::default()
        };
        timings.geometry += t.elapsed().as_secs_f64();
        // 4. BVH of the instances that cast shadows.
        let t = Instant::now();
        let tracer = alpha::scene_tracer(scene, geom);
        timings.bvh = t.elapsed().as_secs_f64();
        // Footprints of every atlas's texels (light-map UVs: placed triangles are
        // where they lie).
        let footprints = match settings.footprint {
            true => plan.rasters.iter().map(Footprint::build).collect(),
            false => Vec::new(),
        };
        Ok(Setup {
            input,
            settings,
            plan,
            lights,
            tracer,
            footprints,
            directional,
            modes,
            skipped,
            timings,
            warnings,
            inputs,
        })
    }

    /// Stage 5: the texels `scope` asks for, fixed or adaptive, in one pass of
    /// full paths or in passes that read the previous pass's light maps (the
    /// radiance cache; with no bounces it has nothing to hold).
    fn trace(&self, scope: Scope, progress: &dyn Progress) -> Traced {
        let (settings, plan) = (self.settings, &self.plan);
        let ctx = integrate::Context {
            scene: plan.scene(self.input),
            geom: &plan.geom,
            tracer: &self.tracer,
            punctual: &self.lights.punctual,
            emitters: &self.lights.emitters,
            sky: &self.lights.sky,
            samples: settings.samples,
            bounces: settings.bounces,
            seed: settings.seed,
            cache: None,
            second: None,
            second_from: None,
            footprints: settings.footprint.then_some(&self.footprints[..]),
            directional: !self.directional.is_none(),
            receiver_mixed: false,
            shadowmask: !self.lights.mask_channels.is_empty(),
            part: integrate::Part::All,
            dark: self.lights.is_dark(),
        };
        let t = Instant::now();
        // A scene without light (`SceneLights::is_dark`) has nothing to cache or
        // interpolate: its texels trace their first hits alone (for validity),
        // in one pass.
        let dark = ctx.dark;
        let mut traced = if settings.estimator == Estimator::Cache && settings.bounces > 0 && !dark {
            let passes = cache::trace_passes(&ctx, plan, settings, scope, progress);
            Traced {
                results: passes.results,
                cache_samples: passes.cache_samples,
                sparse: passes.sparse,
                regions: Some(passes.links.atlases.into_iter().map(|a| a.regions).collect()),
                extra_rays: passes.extra_rays,
                trace_s: 0.0,
            }
        } else {
            let rasters = &plan.rasters;
            let (mut sparse, mut regions, mut extra_rays) = (None, None, 0);
            let results = match (settings.target_error, settings.indirect) {
                // Validated: sparse indirect light is a whole bake's, with fixed samples.
                (None, Indirect::Sparse { spacing }) if settings.bounces > 0 && !dark => {
                    let s = sparse::trace(&ctx, rasters, None, None, spacing, progress);
                    sparse = Some(s.stats);
                    // Its links are the denoiser's regions too.
                    if let Some(l) = s.built {
                        extra_rays = l.rays;
                        regions = Some(l.atlases.into_iter().map(|a| a.regions).collect());
                    }
                    s.results
                }
                (None, _) => driver::run(rasters, "tracing", scope.total(rasters), progress, |at| {
                    let ts = rasters[at.atlas as usize].texels[at.index].filter(|_| scope.owns(at))?;
                    Some(ctx.bake_texel(&ts, at.atlas, at.x, at.y))
                }),
                (Some(target), _) => adaptive::sample(&ctx, rasters, settings, target, scope, progress),
            };
            Traced {
                results,
                cache_samples: 0,
                sparse,
                regions,
                extra_rays,
                trace_s: 0.0,
            }
        };
        traced.trace_s = t.elapsed().as_secs_f64();
        traced
    }

    /// Stage 8 (`--probes`): light probes over the scene's bounds, with the
    /// light maps' lights, bounces and seed (see [`probes`]); (probes, rays).
    fn probes(&self) -> Result<Option<ProbeBake>, BakeError> {
        let Some(ps) = &self.settings.probes else {
            return Ok(None);
        };
        let scene = self.plan.scene(self.input);
        let Some((lo, hi)) = scene.world_bounds() else {
            return Ok(None);
        };
        let grid = probes::grid((lo.as_vec3(), hi.as_vec3()), ps.spacing)?;
        probes::check_points(&scene.light_probes, (lo, hi))?;
        let settings = self.settings;
        let ctx = self.probe_context(ps.samples);
        let (file, vis, rays) = probes::bake(
            &ctx,
            settings.bounces > 0,
            (grid, &scene.light_probes),
            ps,
            self.plan.geom.frame,
        );
        Ok(Some(((file, vis), rays)))
    }

    /// The context probes trace in: the light maps' lights, seed and scene; the
    /// probe's ray is the first bounce.
    fn probe_context(&self, samples: u32) -> integrate::Context<'_> {
        let settings = self.settings;
        // The probe's ray is the first bounce; a mixed light's light reflected at
        // the hit is the probe's indirect light (full paths count it).
        integrate::Context::full_paths(
            self.plan.scene(self.input),
            &self.plan.geom,
            &self.tracer,
            &self.lights,
            (samples, settings.bounces.saturating_sub(1), settings.seed),
        )
    }

    /// Stage 9: reflection probes, the scene's nodes' and `--reflection-probe`'s,
    /// seeing the finished light maps `atlases` (see [`reflection`]).
    fn reflections(&self, atlases: &[Atlas]) -> Result<Option<reflection::ReflectionBake>, BakeError> {
        let scene = self.plan.scene(self.input);
        let defaults = reflection::ReflectionSettings::default();
        let rs = self.settings.reflections.as_ref().unwrap_or(&defaults);
        let Some((lo, hi)) = scene.world_bounds() else {
            return Ok(None);
        };
        let list = reflection::probes(&scene.reflection_probes, rs, (lo.as_vec3(), hi.as_vec3()))?;
        if list.is_empty() {
            return Ok(None);
        }
        let ctx = self.probe_context(rs.samples);
        let lit = reflection::LitAtlases::new(self.plan.geom.len(), &self.plan.rasters, atlases);
        Ok(Some(reflection::bake(
            &ctx,
            &lit,
            &list,
            rs.samples,
            self.plan.geom.frame,
        )))
    }

    /// Stages 6–8, over every texel's result: denoise within charts, before
    /// dilation; then per atlas statistics, the error estimate and dilation;
    /// then the light probes.
    fn finish(mut self, traced: Traced) -> Result<LightmapBake, BakeError> {
        let t = Instant::now();
        let probes = self.probes()?;
        let probe_s = t.elapsed().as_secs_f64();
        let mut skipped = std::mem::take(&mut self.skipped);
        let mut timings = std::mem::take(&mut self.timings);
        let mut warnings = std::mem::take(&mut self.warnings);
        let light_nodes = self.plan.scene(self.input).light_probes.len();
        if self.settings.probes.is_none() && light_nodes > 0 {
            warnings.push(format!(
                "{light_nodes} nodes place light probes (extras.kiln.probe = \"light\"): not baked without --probes"
            ));
        }
        let plan = &self.plan;
        let settings = self.settings;
        let mut results = traced.results;
        timings.trace = traced.trace_s;
        add_rays(
            &mut results,
            traced.extra_rays,
            driver::covered_texels(&plan.rasters).max(1),
        );
        skipped.hidden = hidden_primitives(plan.scene(self.input), plan, &results);
        warnings.extend(hidden_warning(&skipped.hidden));
        // 5b. The halves' noise estimate against the noise between texels (not
        // for sparse indirect light, which neighbouring texels share).
        // With the denoiser the estimate keeps the halves as they are (see
        // `calibrate`: its bias term would miss the filter's blur of smooth light).
        let calibration = traced
            .sparse
            .is_none()
            .then(|| calibrate::calibrate(&plan.rasters, &results, !settings.denoise));
        // 6. Denoise within charts, before dilation.
        let t = Instant::now();
        if settings.denoise {
            denoise_atlases(plan, &mut results, traced.regions, &self.tracer);
        }
        timings.denoise = t.elapsed().as_secs_f64();
        // 7. Per atlas: statistics, error estimate, dilation.
        let t = Instant::now();
        let channels = self.lights.mask_channels.len();
        let mut reduced = reduce::reduce(
            &plan.rasters,
            &results,
            (
                settings.samples,
                calibration.as_ref().unwrap_or(&calibrate::Calibration::none()),
            ),
            self.directional,
            channels,
        );
        timings.dilate = t.elapsed().as_secs_f64();
        // 7b. Seams stitched, over the dilated light maps.
        let t = Instant::now();
        let seams = settings.seams.then(|| {
            seams::stitch(
                &plan.geom,
                &plan.by_instance,
                &plan.placements,
                &mut reduced.atlases,
                &mut reduced.estimated_rel_rmse,
            )
        });
        timings.seams = t.elapsed().as_secs_f64();
        let stats = BakeStats {
            cache_samples: traced.cache_samples,
            sparse: traced.sparse.clone(),
            seams,
            noise_calibration: calibration.map(|c| c.stats),
            ..BakeStats::of(plan, &reduced, timings.trace)
        };
        skipped.light_samples_culled = reduced.culled;
        skipped.converged_texels = reduced.converged_texels;
        skipped.samples_saved = reduced.samples_saved;
        warnings.extend(reduced.warnings());
        let light_modes = light_modes(plan.scene(self.input), &self.modes);
        timings.probes = probe_s;
        // 9. Reflection probes see the finished light maps.
        let t = Instant::now();
        let reflections = self.reflections(&reduced.atlases)?;
        timings.reflections = t.elapsed().as_secs_f64();
        Ok(LightmapBake {
            settings: settings.clone(),
            directional: self.directional,
            atlases: reduced.atlases,
            placements: plan.placements.clone(),
            stats,
            timings,
            warnings,
            layout: plan.quality.clone(),
            generated: self.plan.generated.take(),
            skipped,
            estimated_rel_rmse: reduced.estimated_rel_rmse,
            inputs: self.inputs,
            light_modes,
            shadowmask: self.lights.mask_channels,
            probes,
            reflections,
        })
    }
}

/// Every light's mode by name, when any is not `baked`.
fn light_modes(scene: &Scene, modes: &[kiln_scene::LightMode]) -> Vec<(String, kiln_scene::LightMode)> {
    if modes.iter().all(|m| *m == kiln_scene::LightMode::Baked) {
        return Vec::new();
    }
    scene
        .lights
        .iter()
        .zip(modes)
        .map(|(l, m)| (l.name.clone(), *m))
        .collect()
}

/// The warning that names the first hidden primitives, if any.
fn hidden_warning(hidden: &[HiddenPrimitive]) -> Option<String> {
    if hidden.is_empty() {
        return None;
    }
    let names: Vec<String> = hidden
        .iter()
        .take(3)
        .map(|h| format!("node '{}' primitive {}", h.name, h.primitive))
        .collect();
    let more = if hidden.len() > 3 { ", …" } else { "" };
    Some(format!(
        "{} primitives lie entirely inside or behind other geometry, so none of their texels is valid ({}{more}): expected for parts sunk into other geometry, and listed in bake.json's skipped.hidden",
        hidden.len(),
        names.join(", ")
    ))
}

/// Primitives whose texels (each counted for the triangle at its centre) are all
/// invalid, in instance and primitive order.
fn hidden_primitives(
    scene: &Scene,
    plan: &Plan,
    results: &[Vec<Option<integrate::TexelResult>>],
) -> Vec<HiddenPrimitive> {
    let mut counts = std::collections::BTreeMap::<(u32, u32), (u64, u64)>::new();
    for (raster, res) in plan.rasters.iter().zip(results) {
        for (t, r) in raster.texels.iter().zip(res) {
            if let (Some(ts), Some(r)) = (t, r) {
                let src = &plan.geom.source[ts.tri as usize];
                let c = counts.entry((src.instance, src.primitive)).or_default();
                c.0 += 1;
                c.1 += r.valid as u64;
            }
        }
    }
    counts
        .into_iter()
        .filter(|(_, (n, valid))| *n > 0 && *valid == 0)
        .map(|((i, p), (n, _))| {
            let inst = &scene.instances[i as usize];
            HiddenPrimitive {
                node: inst.node,
                name: inst.name.clone(),
                mesh: inst.mesh,
                primitive: p as usize,
                texels: n,
            }
        })
        .collect()
}

impl BakeStats {
    fn of(plan: &Plan, reduced: &reduce::Reduced, trace_s: f64) -> BakeStats {
        BakeStats {
            triangles: plan.geom.len() as u64,
            degenerate_triangles: plan.geom.degenerate as u64,
            relocated_instances: plan.relocated as u64,
            mrays_per_s: if trace_s > 0.0 {
                reduced.rays as f64 / trace_s / 1e6
            } else {
                0.0
            },
            texels: reduced.texels,
            rays: reduced.rays,
            dropped_samples: reduced.dropped_samples,
            samples_traced: reduced.samples_traced,
            cache_samples: 0,
            sparse: None,
            seams: None,
            noise_calibration: None,
        }
    }
}

/// Stage 5's results: the texels traced (every texel's, or a shard's), the
/// cache passes' samples, the denoiser's regions when the cache built them, the
/// rays traced outside the texels' own loops, and the seconds it took.
pub struct Traced {
    pub results: Vec<Vec<Option<integrate::TexelResult>>>,
    pub cache_samples: u64,
    /// Per atlas, each texel's region ([`links::AtlasLinks::regions`]).
    pub regions: Option<Vec<Vec<u32>>>,
    pub extra_rays: u64,
    pub trace_s: f64,
    /// `--indirect sparse`: what the last pass traced.
    pub sparse: Option<sparse::SparseStats>,
}

/// Stage 6: denoise every atlas within its regions of texels that see each other,
/// so the filter never mixes across a wall (the links are built here unless the
/// cache built them).
fn denoise_atlases(
    plan: &Plan,
    results: &mut [Vec<Option<integrate::TexelResult>>],
    built: Option<Vec<Vec<u32>>>,
    tracer: &Tracer,
) {
    let built = built.unwrap_or_else(|| {
        let l = links::TexelLinks::build(&plan.rasters, results, tracer);
        add_rays(results, l.rays, driver::covered_texels(&plan.rasters).max(1));
        l.atlases.into_iter().map(|a| a.regions).collect()
    });
    for ((r, res), regions) in plan.rasters.iter().zip(results.iter_mut()).zip(&built) {
        denoise::denoise(r, res, regions);
    }
}

/// Spread rays traced outside the texel loop (earlier cache passes, texel links)
/// over the texels' ray counts, so bake statistics count every ray traced (evenly:
/// the total is exact).
pub(crate) fn add_rays(results: &mut [Vec<Option<integrate::TexelResult>>], rays: u64, covered: u64) {
    let (per, mut rest) = (rays / covered, rays % covered);
    for r in results.iter_mut().flatten().flatten() {
        r.rays += per + u64::from(rest > 0);
        rest = rest.saturating_sub(1);
    }
}

/// Instances every ray passes through, and why.
fn non_casters(scene: &Scene) -> Vec<SkippedNode> {
    scene
        .instances
        .iter()
        .filter(|i| !i.flags.cast_shadows)
        .map(|i| SkippedNode {
            node: i.node,
            name: i.name.clone(),
            reason: "extras.kiln.cast_shadows is false".into(),
        })
        .collect()
}
