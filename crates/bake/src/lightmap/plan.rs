//! The layout stage of a light-map bake (and all of `kiln unwrap`), in named
//! steps: which instances receive light maps, which meshes need generated UVs
//! (including authored layouts too large to move), the generated UVs, bake-frame
//! geometry, atlas placements (authored first, generated after) and the texel
//! rasterization with its quality.

use super::authored::{self, Layout};
use super::pilot::Negligible;
use super::{LightmapSettings, SkippedNode, Timings, quality, unwrap};
use crate::BakeError;
use crate::texel::geometry::{Geometry, UvSet};
use crate::texel::placement::Placement;
use crate::texel::raster::{self, AtlasRaster};
use kiln_scene::Scene;
use std::time::Instant;

/// The layout of a light-map bake: generated UVs where needed, bake-frame
/// geometry, atlas placements and the texel rasterization, with its quality.
pub struct Plan {
    pub generated: Option<unwrap::Generated>,
    pub geom: Geometry,
    /// Bake triangles of each instance.
    pub by_instance: Vec<Vec<u32>>,
    pub placements: Vec<Placement>,
    pub rasters: Vec<AtlasRaster>,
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

/// Lay out `scene`'s light maps.
pub fn plan_layout(scene: &Scene, settings: &LightmapSettings) -> Result<Plan, BakeError> {
    plan_layout_skipping(scene, settings, &[])
}

/// Lay out `scene`'s light maps without the emitters the pilot found
/// negligible ([`super::pilot`]).
pub fn plan_layout_skipping(
    scene: &Scene,
    settings: &LightmapSettings,
    negligible: &[Negligible],
) -> Result<Plan, BakeError> {
    settings.validate_layout()?;
    let mut timings = Timings::default();
    let mut warnings = scene.warnings.clone();
    // 1. Receivers.
    let (receive, skipped_receivers) = receivers(scene, settings, negligible)?;
    if !receive.contains(&true) {
        return Err(BakeError::Layout(
            "no instance receives a light map (extras.kiln.lightmap is false, none is named by --only, or every mesh is an emitter that needs none: black, or reflecting at most 1 % of its emission)".into(),
        ));
    }
    // 2. Meshes that need generated UVs, and those UVs.
    let t = Instant::now();
    let (mut needs, trial_geom) = meshes_to_unwrap(scene, settings, &receive, &mut warnings)?;
    let matched = trial_geom
        .as_ref()
        .and_then(|g| density_to_match(scene, g, settings, &receive, &mut needs, &mut warnings));
    let generated = generate(scene, settings, &receive, &needs, matched, &mut warnings)?;
    let scene = generated.as_ref().map_or(scene, |g| &g.scene);
    timings.unwrap = t.elapsed().as_secs_f64();
    // 3. Bake-frame geometry (without generated UVs the scene is the input, whose
    //    geometry the trial layout built).
    let t = Instant::now();
    let geom = match trial_geom {
        Some(g) if generated.is_none() => g,
        _ => Geometry::build(scene),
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
    let by_instance = triangles_by_instance(scene, &geom, |_| true);
    timings.geometry = t.elapsed().as_secs_f64();
    // 4. Placements: authored layouts first (atlas 0 onwards), generated ones after.
    let t = Instant::now();
    let (layout, sizes) = place(
        scene,
        &geom,
        &by_instance,
        &receive,
        &needs,
        generated.as_ref(),
        settings,
    )?;
    timings.layout = t.elapsed().as_secs_f64();
    let texels: u64 = sizes.iter().map(|&s| s as u64 * s as u64).sum();
    if texels > MAX_BAKE_TEXELS {
        return Err(too_many_texels(texels, sizes.len()));
    }
    let mut skipped_receivers = skipped_receivers;
    skipped_receivers.extend(unplaced(scene, &receive, &by_instance, &layout.placements));
    // 5. Texels, and the layout's quality.
    let t = Instant::now();
    let rasters: Vec<AtlasRaster> = (0..layout.atlases)
        .map(|a| {
            let s = sizes[a as usize];
            raster::rasterize(&geom, UvSet::Lightmap, &by_instance, &layout.placements, a, s, s)
        })
        .collect();
    let quality = quality::measure(&geom, &by_instance, &layout.placements, &rasters);
    timings.raster = t.elapsed().as_secs_f64();
    warnings.extend(raster_warnings(&rasters));
    Ok(Plan {
        generated,
        geom,
        by_instance,
        placements: layout.placements,
        rasters,
        relocated: layout.relocated,
        quality,
        skipped_receivers,
        timings,
        warnings,
    })
}

/// Receiving instances that the layout placed nowhere, and why: every
/// receiving instance is placed or said to be skipped, never silently left out
/// (issue 16: three diorama nodes were, by a layout with no area).
fn unplaced(scene: &Scene, receive: &[bool], by_instance: &[Vec<u32>], placements: &[Placement]) -> Vec<SkippedNode> {
    let placed = |i: usize| placements.iter().any(|p| p.instance as usize == i);
    scene
        .instances
        .iter()
        .enumerate()
        .filter(|&(i, _)| receive[i] && !placed(i))
        .map(|(i, inst)| SkippedNode {
            node: inst.node,
            name: inst.name.clone(),
            reason: if by_instance[i].is_empty() {
                "no bakeable triangles (every one degenerate)"
            } else {
                "its light-map UVs cover no texel"
            }
            .into(),
        })
        .collect()
}

/// An error (the setting `only`) for the first name in `only` that no node with
/// a mesh has, listing some that exist. Shared by every stage that takes `--only`.
pub(crate) fn check_only(scene: &Scene, only: &[String]) -> Result<(), BakeError> {
    for name in only {
        if !scene.instances.iter().any(|i| &i.name == name) {
            let mut names: Vec<&str> = scene.instances.iter().map(|i| i.name.as_str()).collect();
            names.dedup();
            let more = if names.len() > 12 { ", …" } else { "" };
            names.truncate(12);
            return Err(BakeError::setting(
                "only",
                format!(
                    "{name}: no node with a mesh has that name (nodes: {}{more})",
                    names.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// Instances that get light maps: `extras.kiln.lightmap` and `only` (see
/// [`LightmapSettings::only`]), less black emitters and the emitters of
/// `negligible`, with the skipped ones and why.
pub fn receivers(
    scene: &Scene,
    settings: &LightmapSettings,
    negligible: &[Negligible],
) -> Result<(Vec<bool>, Vec<SkippedNode>), BakeError> {
    check_only(scene, &settings.only)?;
    let mut skipped = Vec::new();
    let flags = scene
        .instances
        .iter()
        .enumerate()
        .map(|(k, i)| {
            let reason = if !i.flags.lightmap {
                Some("extras.kiln.lightmap is false".to_string())
            } else if !settings.only.is_empty() && !settings.only.contains(&i.name) {
                Some("not named by --only".to_string())
            } else if black_emitter(scene, i.mesh) {
                // A lamp modelled as pure emission: base colour × light map is 0
                // whatever the light, so a runtime shows its emission alone.
                Some("emissive with a black base colour: reflects no light".to_string())
            } else {
                negligible.iter().find(|n| n.instance == k).map(Negligible::reason)
            };
            let receives = reason.is_none();
            if let Some(r) = reason {
                skipped.push(SkippedNode {
                    node: i.node,
                    name: i.name.clone(),
                    reason: r,
                });
            }
            receives
        })
        .collect();
    Ok((flags, skipped))
}

/// Every primitive of `mesh` is emissive with a black base colour factor (which
/// the base colour texture multiplies): a lamp that reflects no light. Black
/// surfaces that do not emit keep their texels: E/π is the light a white surface
/// would reflect there, which tools and tests read.
fn black_emitter(scene: &Scene, mesh: usize) -> bool {
    every_material(scene, mesh, |m| {
        m.base_color.truncate() == glam::Vec3::ZERO && m.emissive != glam::Vec3::ZERO
    })
}

/// `mesh` has primitives and `f` holds for every one's material (a primitive
/// without one fails).
pub(crate) fn every_material(scene: &Scene, mesh: usize, f: impl Fn(&kiln_scene::Material) -> bool) -> bool {
    let prims = &scene.meshes[mesh].primitives;
    !prims.is_empty()
        && prims
            .iter()
            .all(|p| p.material.and_then(|m| scene.materials.get(m)).is_some_and(&f))
}

/// Each instance's bake triangles, for the instances `keep` selects.
fn triangles_by_instance(scene: &Scene, geom: &Geometry, keep: impl Fn(usize) -> bool) -> Vec<Vec<u32>> {
    let mut by = vec![Vec::new(); scene.instances.len()];
    for (i, s) in geom.source.iter().enumerate() {
        if keep(s.instance as usize) {
            by[s.instance as usize].push(i as u32);
        }
    }
    by
}

/// Meshes whose light-map UVs Kiln generates: those without TEXCOORD_1 (all with
/// `repack`), plus authored layouts that would have to move (they collide with
/// another mesh's, or belong to a further instance) but are too large to fit an
/// atlas whole — the unwrapper repacks those, keeping their islands. Also returns
/// the geometry of the trial layout, when one was needed.
fn meshes_to_unwrap(
    scene: &Scene,
    settings: &LightmapSettings,
    receive: &[bool],
    warnings: &mut Vec<String>,
) -> Result<(Vec<usize>, Option<Geometry>), BakeError> {
    let mut needs = if settings.repack {
        unwrap::all_meshes(scene, receive)
    } else {
        unwrap::meshes_needing_uvs(scene, receive)
    };
    let flat: Vec<usize> = unwrap::meshes_with_flat_uv1(scene, receive)
        .into_iter()
        .filter(|m| !needs.contains(m))
        .collect();
    if !flat.is_empty() {
        let names: Vec<String> = flat
            .iter()
            .take(3)
            .map(|&m| format!("'{}'", scene.meshes[m].name))
            .collect();
        let more = if flat.len() > 3 { ", …" } else { "" };
        warnings.push(format!(
            "{} meshes' authored TEXCOORD_1 has no area (every triangle degenerate in uv: {}{more}); they get generated light-map UVs",
            flat.len(),
            names.join(", ")
        ));
        needs.extend(flat);
        needs.sort_unstable();
    }
    let stray: Vec<(usize, f32)> = unwrap::meshes_with_stray_uv1(scene, receive)
        .into_iter()
        .filter(|(m, _)| !needs.contains(m))
        .collect();
    if !stray.is_empty() {
        let names: Vec<String> = stray
            .iter()
            .take(3)
            .map(|&(m, c)| format!("'{}' ({c:e})", scene.meshes[m].name))
            .collect();
        let more = if stray.len() > 3 { ", …" } else { "" };
        warnings.push(format!(
            "{} meshes' authored TEXCOORD_1 lies more than {} units outside the unit square ({}{more}): not a light-map layout; they get generated light-map UVs",
            stray.len(),
            unwrap::MAX_UV1_OFFSET,
            names.join(", ")
        ));
        needs.extend(stray.iter().map(|&(m, _)| m));
        needs.sort_unstable();
    }
    if needs.len() >= unwrap::all_meshes(scene, receive).len() {
        return Ok((needs, None));
    }
    let geom = Geometry::build(scene);
    let authored = triangles_by_instance(scene, &geom, |i| {
        receive[i] && !needs.contains(&scene.instances[i].mesh)
    });
    let trial = authored::layout(scene, &geom, &authored, settings.resolution, settings.padding)?;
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
    Ok((needs, Some(geom)))
}

/// The density generated charts take from the authored layouts (None without
/// them, or with `--texel-density`). Meshes without TEXCOORD_1 (and authored
/// layouts that had to be repacked) next to authored layouts take the density
/// of those that stay, unless those are outliers: a small share of the scene
/// (under [`MAX_OUTLIER_SHARE`] of its light-mapped area) whose density would
/// cost the rest more than [`MATCH_ATLASES`] atlases. Then every light-mapped
/// mesh joins `needs`, to be repacked at one density, with a warning.
fn density_to_match(
    scene: &Scene,
    trial: &Geometry,
    settings: &LightmapSettings,
    receive: &[bool],
    needs: &mut Vec<usize>,
    warnings: &mut Vec<String>,
) -> Option<f32> {
    if settings.texel_density.is_some() {
        return None;
    }
    let d = authored_density(scene, trial, receive, needs, settings.resolution)?;
    let texels = chart_texels(scene, receive, needs, d);
    let budget = MATCH_ATLASES as f64 * (settings.resolution as f64).powi(2);
    let all = unwrap::all_meshes(scene, receive);
    let share = authored_share(scene, receive, needs, &all);
    if texels <= budget || share >= MAX_OUTLIER_SHARE {
        return Some(d);
    }
    warnings.push(format!(
        "the authored TEXCOORD_1 layouts ({} of {} light-mapped meshes, {:.3} % of their area) are at {d:.2} texels per unit, where the rest would need about {:.2e} texels (more than {MATCH_ATLASES} atlases of {r}²): every light-mapped mesh was repacked at one density instead (--texel-density T keeps the authored layouts and gives the rest T)",
        all.len() - needs.len(),
        all.len(),
        100.0 * share,
        texels,
        r = settings.resolution
    ));
    *needs = all;
    None
}

/// Texels per world unit of the authored light-map layouts that receive light
/// maps (area-weighted over their triangles), None when there are none.
fn authored_density(scene: &Scene, geom: &Geometry, receive: &[bool], needs: &[usize], res: u32) -> Option<f32> {
    let (mut texels, mut world) = (0.0f64, 0.0f64);
    let scale2 = geom.frame.scale * geom.frame.scale;
    for (t, src) in geom.source.iter().enumerate() {
        let i = src.instance as usize;
        let Some(uv) = geom.uv1[t] else { continue };
        if !receive[i] || needs.contains(&scene.instances[i].mesh) {
            continue;
        }
        texels += 0.5 * (uv[1] - uv[0]).perp_dot(uv[2] - uv[0]).abs() as f64 * (res as f64 * res as f64);
        world += geom.area[t] as f64 * scale2;
    }
    let d = (texels / world).sqrt() as f32;
    (texels > 0.0 && world > 0.0 && d.is_finite() && d > 0.0).then_some(d)
}

/// Generated light-map UVs for `needs` (None when no mesh needs them).
///
/// Density: `texel_density` when set. Otherwise, in a scene that also has authored
/// layouts, the generated charts get the authored layouts' density (`matched`), so
/// a small mesh without TEXCOORD_1 (a lamp, a prop) does not get an atlas's worth
/// of texels; a mesh that cannot fit one atlas at that density falls back to
/// filling the atlas, with a warning. Without authored layouts everything is
/// fitted into `resolution`².
fn generate(
    scene: &Scene,
    settings: &LightmapSettings,
    receive: &[bool],
    needs: &[usize],
    matched: Option<f32>,
    warnings: &mut Vec<String>,
) -> Result<Option<unwrap::Generated>, BakeError> {
    if needs.is_empty() {
        return Ok(None);
    }
    let fit = unwrap::Density::Fit {
        resolution: settings.resolution,
    };
    let (density, how) = match (settings.texel_density, matched) {
        (Some(texels_per_unit), _) => (
            unwrap::Density::Fixed {
                texels_per_unit,
                max_resolution: settings.max_resolution,
                help: "lower --texel-density or raise --max-resolution",
            },
            "",
        ),
        (None, Some(texels_per_unit)) => (
            unwrap::Density::Fixed {
                texels_per_unit,
                max_resolution: settings.resolution,
                help: "raise --resolution, or choose the density with --texel-density",
            },
            " (the authored layouts' density)",
        ),
        (None, None) => (fit, ""),
    };
    // Bound the packer's work before it starts: a fixed density over a large
    // scene would otherwise fill thousands of pages. Too many texels, like a
    // mesh too large for one atlas, is an error at an explicit density and the
    // fallback below at a matched one.
    let over = match density {
        unwrap::Density::Fixed {
            texels_per_unit,
            max_resolution,
            ..
        } => Some((chart_texels(scene, receive, needs, texels_per_unit), max_resolution))
            .filter(|&(t, _)| t > MAX_BAKE_TEXELS as f64),
        unwrap::Density::Fit { .. } => None,
    };
    let attempt = match over {
        Some((texels, side)) => Err(too_many_texels(
            texels as u64,
            (texels / (side as f64).powi(2)).ceil() as usize,
        )),
        None => unwrap::generate(scene, receive, needs, density, unwrap::Pack::of(settings), 0),
    };
    let (g, how) = match attempt {
        Err(BakeError::Layout(e)) if matched.is_some() && settings.texel_density.is_none() => {
            warnings.push(format!(
                "generated light-map UVs cannot match the authored layouts' {:.2} texels per unit in {r}² atlases ({e}); they fill their atlas instead",
                matched.unwrap_or_default(),
                r = settings.resolution
            ));
            (
                unwrap::generate(scene, receive, needs, fit, unwrap::Pack::of(settings), 0)?,
                "",
            )
        }
        other => (other?, how),
    };
    let repacked = needs
        .iter()
        .filter(|&&m| unwrap::has_authored_islands(scene, m))
        .count();
    let what = match repacked {
        0 => format!("{} meshes without TEXCOORD_1", needs.len()),
        r if r == needs.len() => format!("{r} meshes, their authored TEXCOORD_1 islands repacked"),
        r => format!(
            "{} meshes ({r} of them repacking authored TEXCOORD_1 islands)",
            needs.len()
        ),
    };
    warnings.push(format!(
        "generated light-map UVs for {what}: {} charts in {} atlases of {}², {:.2} texels per unit{how}",
        g.charts, g.atlases, g.atlas_size, g.texels_per_unit
    ));
    Ok(Some(g))
}

/// Most texels one bake holds (docs/CONVENTIONS.md, "Input limits"): those of
/// one 16384² atlas, about 2.7·10⁸, some 20 GB of bake state. Checked on the
/// density before generated UVs are packed, and on the atlases before any
/// texel is rasterised.
pub const MAX_BAKE_TEXELS: u64 = 1 << 28;

fn too_many_texels(texels: u64, atlases: usize) -> BakeError {
    BakeError::Layout(format!(
        "the layout needs about {texels} texels ({atlases} atlases), more than the {MAX_BAKE_TEXELS} (one 16384² atlas) one bake holds: lower --texel-density or --resolution, or bake parts of the scene with --only"
    ))
}

/// Most atlases of `--resolution`² that generated charts may take to match the
/// authored layouts' density (see [`plan_layout_skipping`]), in the texels their
/// charts cover before padding. A lamp or a few props without TEXCOORD_1 next
/// to an authored room take a fraction of one; the PICA PICA diorama, whose only
/// authored layouts are three small pins' (those that stay in place hold 0.034 %
/// of its light-mapped area, at 179 texels per unit), would have needed 4.7·10⁸
/// texels for the rest.
pub const MATCH_ATLASES: u32 = 4;

/// Largest share of the light-mapped world area that authored layouts may hold
/// and still be outliers (see [`MATCH_ATLASES`]): where they hold more, they
/// are a level's own layout, kept however many atlases matching takes.
pub const MAX_OUTLIER_SHARE: f64 = 0.01;

/// The share of the light-mapped world area (of `all` meshes' receiving
/// instances) that keeps authored layouts (those not in `needs`).
fn authored_share(scene: &Scene, receive: &[bool], needs: &[usize], all: &[usize]) -> f64 {
    let authored: Vec<usize> = all.iter().copied().filter(|m| !needs.contains(m)).collect();
    let total = chart_texels(scene, receive, all, 1.0);
    if total > 0.0 {
        chart_texels(scene, receive, &authored, 1.0) / total
    } else {
        0.0
    }
}

/// Texels generated charts at `texels_per_unit` cover (world area × density²,
/// over every receiving instance of `needs`), before any padding.
fn chart_texels(scene: &Scene, receive: &[bool], needs: &[usize], texels_per_unit: f32) -> f64 {
    let mut area = 0.0f64;
    for (inst, _) in scene
        .instances
        .iter()
        .zip(receive)
        .filter(|(i, r)| **r && needs.contains(&i.mesh))
    {
        for p in &scene.meshes[inst.mesh].primitives {
            for t in &p.triangles {
                let [a, b, c] = t.map(|i| inst.world.transform_point3(p.positions[i as usize].as_dvec3()));
                area += 0.5 * (b - a).cross(c - a).length();
            }
        }
    }
    area * texels_per_unit as f64 * texels_per_unit as f64
}

/// Authored layouts placed into atlases 0.., generated ones appended after them.
/// Returns the layout and each atlas's side.
fn place(
    scene: &Scene,
    geom: &Geometry,
    by_instance: &[Vec<u32>],
    receive: &[bool],
    needs: &[usize],
    generated: Option<&unwrap::Generated>,
    settings: &LightmapSettings,
) -> Result<(Layout, Vec<u32>), BakeError> {
    let res = settings.resolution;
    let authored: Vec<Vec<u32>> = by_instance
        .iter()
        .zip(&scene.instances)
        .zip(receive)
        .map(|((tris, inst), &r)| {
            if !r || needs.contains(&inst.mesh) {
                Vec::new()
            } else {
                tris.clone()
            }
        })
        .collect();
    let mut layout = if authored.iter().any(|t| !t.is_empty()) {
        let l = authored::layout(scene, geom, &authored, res, settings.padding)?;
        if let Some(&i) = l.unplaced.first() {
            let inst = &scene.instances[i as usize];
            return Err(BakeError::Layout(format!(
                "instance '{}' (node {}): its light-map UVs do not fit a {res}² atlas",
                inst.name, inst.node
            )));
        }
        l
    } else {
        Layout {
            placements: Vec::new(),
            atlases: 0,
            relocated: 0,
            unplaced: Vec::new(),
        }
    };
    let mut sizes = vec![res; layout.atlases as usize];
    if let Some(g) = generated {
        let first = layout.atlases;
        layout.placements.extend(g.placements.iter().map(|p| Placement {
            atlas: p.atlas + first,
            ..*p
        }));
        sizes.extend(std::iter::repeat_n(g.atlas_size, g.atlases as usize));
        layout.atlases += g.atlases;
    }
    Ok((layout, sizes))
}

/// Warnings about texels two charts share.
fn raster_warnings(rasters: &[AtlasRaster]) -> Vec<String> {
    let mut w = Vec::new();
    for (a, r) in rasters.iter().enumerate() {
        if r.shared_texels > 0 {
            w.push(format!(
                "atlas {a}: {} texels are touched by two charts, so filtering blends them; raise --padding for generated layouts, or --resolution (or --repack) where authored TEXCOORD_1 islands lie closer than a texel",
                r.shared_texels
            ));
        }
        if r.overlapping_texels > 0 {
            w.push(format!(
                "atlas {a}: {} texels lie inside triangles of two different charts (overlapping TEXCOORD_1)",
                r.overlapping_texels
            ));
        }
    }
    w
}
