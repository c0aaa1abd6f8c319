//! Writing a light-map bake: the output contract (docs/CONVENTIONS.md, "Bake output").
//!
//! `DIR/lightmap-<i>.exr` (RGBA f32: RGB = E/π, A = validity), with
//! `--directional` its L1 in `DIR/lightmap-<i>-dir.exr`, a tone-mapped
//! `DIR/lightmap-<i>.png` preview, optionally `DIR/atlas-<i>.png`, `DIR/<stem>.gltf`
//! with `DIR/<stem>.bin` (the input scene with `extras.kiln_lightmap` on every
//! lightmapped node) and `DIR/bake.json` ([`LightmapManifest`]). Every file is
//! encoded in memory, then the directory is replaced all or nothing
//! ([`kiln_scene::io::replace_dir`]): `bake.json` goes last, so a directory with a
//! `bake.json` is always a complete bake, and files in DIR that are not outputs of
//! a Kiln bake are never overwritten or deleted.

use super::directional::Directional;
use super::{AtlasStats, BakeStats, LightmapBake, LightmapSettings, Plan, Skipped, Timings, quality};
use crate::BakeError;
use crate::io::compact::{self, Encoded, Encoding};
use crate::io::manifest::{self, Input, Kind, Manifest};
use crate::io::{gltf_rewrite, image, out_err};
use kiln_scene::Scene;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// An output file: its name in the bake directory and its bytes.
type NamedFile = (String, Vec<u8>);

/// The manifest's name in a bake directory.
pub const MANIFEST: &str = "bake.json";

pub use crate::io::gltf_rewrite::{atlas_file, dir_file, mask_file};

/// What a light-map bake records in bake.json besides the common manifest fields.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LightmapRecord {
    /// The directional mode written (`auto` resolved); absent for `none`.
    #[serde(default = "Directional::none", skip_serializing_if = "Directional::is_none")]
    pub directional: Directional,
    pub atlases: Vec<AtlasRecord>,
    pub instances: Vec<InstanceRecord>,
    pub stats: BakeStats,
    pub layout: quality::LayoutQuality,
    pub skipped: Skipped,
    pub error: ErrorRecord,
    pub timings_s: TimingsRecord,
    pub warnings: Vec<String>,
    /// Every light's bake mode, when any is not `baked`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lights: Vec<LightRecord>,
    /// The shadow mask's channels (`--mixed shadowmask` with mixed lights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shadowmask: Option<ShadowmaskRecord>,
    /// Light probes (`--probes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probes: Option<ProbesRecord>,
    /// Reflection probes (`--reflection-probe`, probe nodes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflections: Option<ReflectionsRecord>,
}

/// File name of the reflection probes (docs/CONVENTIONS.md, "Reflection probes").
pub const REFLECTIONS: &str = "reflections.json";

/// bake.json `reflections`: the file, the probes' cube maps and their cost.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReflectionsRecord {
    pub file: String,
    pub count: usize,
    /// Each probe's KTX2 file.
    pub cubes: Vec<String>,
    /// Rays per level-0 texel, and rays traced for all probes.
    pub samples: u32,
    pub rays: u64,
}

/// File name of the light probes (docs/CONVENTIONS.md, "Light probes").
pub const PROBES: &str = "probes.json";
/// The light probes as Bevy's irradiance volume (KTX2, 3D).
pub const PROBES_BEVY: &str = "probes-bevy.ktx2";

/// bake.json `probes`: the files, the grid and how many probes lie inside geometry.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProbesRecord {
    pub file: String,
    pub visibility: String,
    pub grid: kiln_scene::probes::ProbeGrid,
    pub count: usize,
    pub invalid: u32,
    /// Directions per probe, and rays traced for all probes.
    pub samples: u32,
    pub rays: u64,
}

/// A light and how it was baked.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LightRecord {
    pub name: String,
    /// The glTF node that places it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node: Option<usize>,
    pub mode: kiln_scene::LightMode,
}

/// Every scene light's record, when any light is not `baked` (else empty).
fn light_records(scene: &Scene, bake: &LightmapBake) -> Vec<LightRecord> {
    bake.light_modes
        .iter()
        .zip(&scene.lights)
        .map(|((name, mode), l)| LightRecord {
            name: name.clone(),
            node: l.node,
            mode: *mode,
        })
        .collect()
}

/// The lights of a shadow mask's R, G, B and A channels, in order (unused
/// channels hold 255).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ShadowmaskRecord {
    pub channels: Vec<String>,
}

/// bake.json: the manifest of a light-map bake.
pub type LightmapManifest = Manifest<LightmapRecord>;

/// One atlas: its statistics, file and size.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AtlasRecord {
    #[serde(flatten)]
    pub stats: AtlasStats,
    pub file: String,
    pub width: u32,
    pub height: u32,
    /// A directional bake's L1 image (`lightmap-<i>-dir.exr`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub directional: Option<String>,
    /// The atlas's shadow mask (`shadowmask-<i>.png`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shadowmask: Option<String>,
    /// Compact copies beside the EXR (`--encoding`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub encoded: Vec<Encoded>,
}

/// One lightmapped instance: its node, atlas and `scale_offset`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InstanceRecord {
    pub node: usize,
    pub name: String,
    pub atlas: u32,
    pub scale_offset: [f32; 4],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorRecord {
    /// Estimated relative RMSE of the whole bake (what `kiln check --max-error` reads).
    pub estimated_rel_rmse: f64,
}

/// Seconds per stage, and for writing.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimingsRecord {
    #[serde(flatten)]
    pub stages: Timings,
    pub write: f64,
}

/// What [`write`](fn@write) produced.
#[derive(Debug, Clone)]
pub struct Written {
    pub dir: PathBuf,
    pub files: Vec<String>,
    pub warnings: Vec<String>,
}

/// Scene file stem used for the output glTF.
fn stem(scene: &Scene) -> String {
    scene
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}

/// Every input a bake would read now: the scene's files as its import read
/// them, and the sky map as it is on disk.
fn inputs_now(scene: &Scene, settings: &LightmapSettings) -> Vec<Input> {
    let mut inputs: Vec<Input> = scene.files.iter().map(Input::from).collect();
    inputs.extend(manifest::inputs_now(settings.sky_map.as_slice()));
    inputs
}

/// Write all outputs of `bake` into `dir` atomically (see module docs).
pub fn write(scene: &Scene, bake: &LightmapBake, dir: &Path) -> Result<Written, BakeError> {
    let start = std::time::Instant::now();
    let mut warnings = bake.warnings.clone();
    let (mut files, encoded) = atlas_files(bake, dir)?;
    let refs: Vec<gltf_rewrite::AtlasRef> = bake
        .atlases
        .iter()
        .zip(&encoded)
        .map(|(a, e)| gltf_rewrite::AtlasRef {
            width: a.width,
            height: a.height,
            encoded: e.clone(),
            directional: a.dir.as_ref().map(|_| bake.directional.name()),
            shadowmask: a.shadowmask.as_ref().map(|_| bake.shadowmask.clone()),
        })
        .collect();
    let stem = stem(scene);
    let lights = serde_json::to_value(light_records(scene, bake)).map_err(|e| out_err(dir, e))?;
    // Light probes: their file, and the glTF's root names it.
    let mut extra = serde_json::json!({});
    if let Some(((p, vis), _)) = &bake.probes {
        let json = serde_json::to_vec_pretty(p).map_err(|e| out_err(&dir.join(PROBES), e))?;
        files.push((PROBES.into(), json));
        files.push((p.visibility.clone(), vis.clone()));
        // The same grid in Bevy's irradiance-volume layout.
        let volume = kiln_scene::probes::bevy_volume(p);
        let ktx = kiln_scene::ktx::write_rgba16f(&volume).map_err(|e| out_err(&dir.join(PROBES_BEVY), e))?;
        files.push((PROBES_BEVY.into(), ktx));
        extra["probes"] = serde_json::json!({"uri": PROBES});
    }
    if let Some(rb) = &bake.reflections {
        let json = serde_json::to_vec_pretty(&rb.file).map_err(|e| out_err(&dir.join(REFLECTIONS), e))?;
        files.push((REFLECTIONS.into(), json));
        for (i, (p, cube)) in rb.file.probes.iter().zip(&rb.cubes).enumerate() {
            let ktx = kiln_scene::ktx::write_rgba16f(cube).map_err(|e| out_err(&dir.join(&p.uri), e))?;
            files.push((p.uri.clone(), ktx));
            let diffuse = kiln_scene::reflection::diffuse_cube(&p.sh, kiln_scene::reflection::DIFFUSE_SIZE);
            let ktx = kiln_scene::ktx::write_rgba16f(&diffuse).map_err(|e| out_err(&dir.join(&p.diffuse), e))?;
            files.push((p.diffuse.clone(), ktx));
            // A picture of level 0, for people.
            let (w, h, cross) = super::reflection::cross_picture(&cube.levels[0], p.size as usize);
            let png = format!("reflection-{i}.png");
            let bytes = image::preview_png(w, h, &cross).map_err(|e| out_err(&dir.join(&png), e))?;
            files.push((png, bytes));
        }
        extra["reflections"] = serde_json::json!({"uri": REFLECTIONS});
    }
    let (gltf, bin) = gltf_rewrite::lightmapped_gltf(
        scene,
        &stem,
        &bake.placements,
        (&refs, &lights, &extra),
        bake.generated.as_ref().map(|g| g.rewrite()),
        &mut warnings,
    )?;
    files.push((format!("{stem}.gltf"), gltf));
    files.push((format!("{stem}.bin"), bin));
    let mut m = manifest(scene, bake, start.elapsed().as_secs_f64(), &warnings);
    for (record, e) in m.record.atlases.iter_mut().zip(encoded) {
        record.encoded = e;
    }
    m.list_files(files.iter().map(|(f, b)| (f.clone(), b.as_slice())), MANIFEST);
    let json = m.to_json().map_err(|e| out_err(&dir.join(MANIFEST), e))?;
    files.push((MANIFEST.into(), json));
    kiln_scene::io::replace_dir(dir, &files, MANIFEST, || manifest::listed_files(&dir.join(MANIFEST)))
        .map_err(|e| out_err(&e.path, e.message))?;
    Ok(Written {
        dir: dir.to_path_buf(),
        files: files.into_iter().map(|(f, _)| f).collect(),
        warnings,
    })
}

/// Each atlas's EXR, preview PNG, compact copies (`--encoding`) and (when
/// asked) chart picture; and each atlas's list of compact copies.
fn atlas_files(bake: &LightmapBake, dir: &Path) -> Result<(Vec<NamedFile>, Vec<Vec<Encoded>>), BakeError> {
    let mut files = Vec::new();
    let mut encoded = Vec::new();
    for (i, a) in bake.atlases.iter().enumerate() {
        let bad = |name: &str, e: String| out_err(&dir.join(name), e);
        if a.rgba.iter().any(|t| t.iter().any(|v| !v.is_finite())) {
            return Err(bad(&atlas_file(i), "internal error: non-finite texel".into()));
        }
        let exr = image::exr_bytes(a.width, a.height, &a.rgba).map_err(|e| bad(&atlas_file(i), e))?;
        files.push((atlas_file(i), exr));
        if let Some(dir) = &a.dir {
            // W × H × layers, the layers stacked vertically.
            let name = dir_file(i);
            if dir.iter().any(|t| t.iter().any(|v| !v.is_finite())) {
                return Err(bad(&name, "internal error: non-finite directional texel".into()));
            }
            let rows = (dir.len() / a.width.max(1) as usize) as u32;
            let exr = image::exr_bytes(a.width, rows, dir).map_err(|e| bad(&name, e))?;
            files.push((name, exr));
        }
        if let Some(mask) = &a.shadowmask {
            let name = mask_file(i);
            let bytes = image::png_bytes(a.width, a.height, 4, mask.iter().flatten().copied().collect())
                .map_err(|e| bad(&name, e))?;
            files.push((name, bytes));
        }
        let png = format!("lightmap-{i}.png");
        let bytes = image::preview_png(a.width, a.height, &a.rgba).map_err(|e| bad(&png, e))?;
        files.push((png, bytes));
        let mut copies = Vec::new();
        for &e in &bake.settings.encodings {
            let uri = e.file(i);
            let (bytes, range) = match e {
                Encoding::Rgbm => {
                    let max = a.rgba.iter().flat_map(|t| [t[0], t[1], t[2]]).fold(0.0f32, f32::max);
                    let range = compact::rgbm_range(max);
                    let png = compact::rgbm_png(a.width, a.height, &a.rgba, range).map_err(|e| bad(&uri, e))?;
                    (png, Some(range))
                }
                Encoding::Ktx2 => (
                    compact::ktx2_rgba16f(a.width, a.height, &a.rgba).map_err(|e| bad(&uri, e))?,
                    None,
                ),
            };
            files.push((uri.clone(), bytes));
            copies.push(Encoded {
                encoding: e,
                uri,
                range,
            });
        }
        encoded.push(copies);
        if bake.settings.atlas_picture {
            let pic = format!("atlas-{i}.png");
            let bytes = image::atlas_picture_png(a.width, a.height, &a.charts).map_err(|e| bad(&pic, e))?;
            files.push((pic, bytes));
        }
    }
    Ok((files, encoded))
}

/// bake.json of `bake`, before its file list.
fn manifest(scene: &Scene, bake: &LightmapBake, write_s: f64, warnings: &[String]) -> LightmapManifest {
    let atlases = bake
        .atlases
        .iter()
        .enumerate()
        .map(|(i, a)| AtlasRecord {
            stats: a.stats.clone(),
            file: atlas_file(i),
            width: a.width,
            height: a.height,
            directional: a.dir.as_ref().map(|_| dir_file(i)),
            shadowmask: a.shadowmask.as_ref().map(|_| mask_file(i)),
            encoded: Vec::new(),
        })
        .collect();
    let instances = bake
        .placements
        .iter()
        .map(|p| {
            let inst = &scene.instances[p.instance as usize];
            InstanceRecord {
                node: inst.node,
                name: inst.name.clone(),
                atlas: p.atlas,
                scale_offset: p.scale_offset,
            }
        })
        .collect();
    let record = LightmapRecord {
        directional: bake.directional,
        atlases,
        instances,
        stats: bake.stats.clone(),
        layout: bake.layout.clone(),
        skipped: bake.skipped.clone(),
        error: ErrorRecord {
            estimated_rel_rmse: bake.estimated_rel_rmse,
        },
        timings_s: TimingsRecord {
            stages: bake.timings.clone(),
            write: write_s,
        },
        warnings: warnings.to_vec(),
        lights: light_records(scene, bake),
        shadowmask: (!bake.shadowmask.is_empty()).then(|| ShadowmaskRecord {
            channels: bake.shadowmask.clone(),
        }),
        probes: bake.probes.as_ref().map(|((p, _), rays)| ProbesRecord {
            file: PROBES.into(),
            visibility: p.visibility.clone(),
            grid: p.grid.clone(),
            count: p.probes.len(),
            invalid: p.invalid,
            samples: p.samples,
            rays: *rays,
        }),
        reflections: bake.reflections.as_ref().map(|r| ReflectionsRecord {
            file: REFLECTIONS.into(),
            count: r.file.probes.len(),
            cubes: r.file.probes.iter().map(|p| p.uri.clone()).collect(),
            samples: r.file.probes.first().map_or(0, |p| p.samples),
            rays: r.rays,
        }),
    };
    Manifest::new(
        Kind::Lightmap,
        Some(scene.path.to_string_lossy().into_owned()),
        serde_json::to_value(&bake.settings).expect("settings serialise"),
        bake.inputs.iter().map(Input::from).collect(),
        record,
    )
}

/// True when `dir` holds a complete Kiln bake of exactly this scene (every input
/// file's BLAKE3 unchanged), these settings and this Kiln version, with all its
/// files as written: re-baking would reproduce it bit for bit, so it can be skipped.
pub fn up_to_date(scene: &Scene, settings: &LightmapSettings, dir: &Path) -> bool {
    let path = dir.join(MANIFEST);
    let Some(m) = manifest::read(&path) else {
        return false;
    };
    let Ok(s) = serde_json::to_value(settings) else {
        return false;
    };
    let scene_path = scene.path.to_string_lossy();
    m.is_current(
        &path,
        Kind::Lightmap,
        Some(&scene_path),
        &s,
        &inputs_now(scene, settings),
    )
}

/// `kiln unwrap`: write `scene` with its generated TEXCOORD_1 and light-map
/// references (no bake) to `gltf` (+ `.bin`), and a picture of each atlas's
/// charts as `<stem>.atlas-<i>.png` beside it, all or nothing.
pub fn write_unwrapped(scene: &Scene, plan: &Plan, gltf: &Path) -> Result<Vec<PathBuf>, BakeError> {
    let atlases: Vec<gltf_rewrite::AtlasRef> = plan
        .rasters
        .iter()
        .map(|r| gltf_rewrite::AtlasRef {
            width: r.width,
            height: r.height,
            encoded: Vec::new(),
            directional: None,
            shadowmask: None,
        })
        .collect();
    let mut warnings = Vec::new();
    let stem = gltf
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let (text, bin) = gltf_rewrite::lightmapped_gltf(
        scene,
        &stem,
        &plan.placements,
        (
            &atlases,
            &serde_json::Value::Array(Vec::new()),
            &serde_json::Value::Null,
        ),
        plan.generated.as_ref().map(|g| g.rewrite()),
        &mut warnings,
    )?;
    let mut files = vec![
        (gltf.to_path_buf(), text),
        (gltf.with_file_name(format!("{stem}.bin")), bin),
    ];
    for (i, r) in plan.rasters.iter().enumerate() {
        let charts: Vec<u32> = r.texels.iter().map(|t| t.map_or(u32::MAX, |t| t.chart)).collect();
        let p = gltf.with_file_name(format!("{stem}.atlas-{i}.png"));
        let bytes = image::atlas_picture_png(r.width, r.height, &charts).map_err(|e| out_err(&p, e))?;
        files.push((p, bytes));
    }
    crate::io::write_all_or_nothing(&files)?;
    Ok(files.into_iter().map(|(p, _)| p).collect())
}
