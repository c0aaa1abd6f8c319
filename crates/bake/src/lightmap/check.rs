//! `kiln check`: is a committed light-map bake complete, current and sound?
//!
//! Reads a bake directory (its `bake.json`, atlases and lightmapped glTF) and the
//! scene it was baked from, and runs five checks, each with its failures named by
//! file:
//! - **complete**: every file bake.json lists exists, with the BLAKE3 it had when
//!   written;
//! - **up to date**: the scene and every file it references (and the sky map) hash
//!   as recorded, with the same Kiln version and output format, and the recorded
//!   settings are a complete set of this Kiln's;
//! - **finite**: every atlas (and directional L1 image) decodes and holds no NaN or Inf;
//!   a shadow mask decodes as an RGBA8 PNG of its atlas's size;
//! - **coverage**: every lightmapped primitive of the output glTF covers texels of
//!   its atlas (through its node's `scale_offset`) and at least one is valid;
//! - **error**: the bake's estimated relative RMSE is at most a threshold.
//!
//! A bake or scene that cannot be read at all is an `Err` (the CLI exits 2);
//! failed checks are reported in the [`Report`] (exit 1).

use super::LightmapSettings;
use super::output::{LightmapManifest, MANIFEST, atlas_file};
use crate::BakeError;
use crate::io::manifest::{FORMAT_VERSION, Input, Kind, hash_file, inputs_now};
use crate::texel::coverage::{for_each_covered_texel, texel_coords};
use crate::texel::geometry::{Geometry, UvSet};
use crate::texel::placement::Placement;
use kiln_scene::io::Rgba;
use std::path::{Path, PathBuf};

/// One failed condition, with the file it concerns.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Failure {
    pub file: PathBuf,
    pub message: String,
}

/// One named check and what failed in it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub name: &'static str,
    pub ok: bool,
    /// What was verified, for the report.
    pub summary: String,
    pub failures: Vec<Failure>,
}

/// The result of checking a bake directory.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub dir: PathBuf,
    pub scene: PathBuf,
    pub ok: bool,
    pub estimated_rel_rmse: Option<f64>,
    pub checks: Vec<Check>,
}

fn unreadable(path: &Path, message: impl std::fmt::Display) -> BakeError {
    BakeError::Input {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Check the bake in `dir`. `scene` overrides the scene path recorded in bake.json;
/// `max_error` is the largest acceptable estimated relative RMSE.
pub fn check(dir: &Path, scene: Option<&Path>, max_error: Option<f64>) -> Result<Report, BakeError> {
    let manifest_path = dir.join(MANIFEST);
    if !manifest_path.exists() && dir.join(super::part::PART_MANIFEST).exists() {
        return Err(unreadable(
            &manifest_path,
            "missing: this is one shard's partial bake (part.json); join all the parts with `kiln merge` and check the result",
        ));
    }
    let text = std::fs::read(&manifest_path).map_err(|e| unreadable(&manifest_path, e))?;
    let kind: serde_json::Value = serde_json::from_slice(&text).map_err(|e| unreadable(&manifest_path, e))?;
    if kind["kind"] != "lightmap" {
        return Err(unreadable(
            &manifest_path,
            "not a Kiln light-map bake (kind is not \"lightmap\")",
        ));
    }
    let m: LightmapManifest = match serde_json::from_slice(&text) {
        Ok(m) => m,
        // A bake.json another Kiln wrote, in a layout this one cannot read: the
        // bake is not current (a failed check, exit 1), not an unreadable input.
        Err(e)
            if kind["kiln_version"]
                .as_str()
                .is_some_and(|v| v != env!("CARGO_PKG_VERSION")) =>
        {
            let failure = fail(
                &manifest_path,
                format!(
                    "written by Kiln {} (format {}), which this Kiln {} cannot read ({e}): rebake",
                    kind["kiln_version"].as_str().unwrap_or("?"),
                    kind["format"],
                    env!("CARGO_PKG_VERSION")
                ),
            );
            return Ok(Report {
                dir: dir.to_path_buf(),
                scene: scene.map_or_else(
                    || PathBuf::from(kind["scene"].as_str().unwrap_or("")),
                    Path::to_path_buf,
                ),
                ok: false,
                estimated_rel_rmse: None,
                checks: vec![named("complete", "bake.json from another Kiln".into(), vec![failure])],
            });
        }
        Err(e) => return Err(unreadable(&manifest_path, e)),
    };
    debug_assert_eq!(m.kind, Kind::Lightmap);
    let recorded_scene = m
        .scene
        .as_deref()
        .map(PathBuf::from)
        .ok_or_else(|| unreadable(&manifest_path, "no \"scene\" entry"))?;
    let scene_path = scene.map_or(recorded_scene, Path::to_path_buf);
    let scene = kiln_scene::load(&scene_path)?;
    let (finite, images) = finite(dir, &m);
    let mut checks = vec![
        complete(dir, &m),
        up_to_date(&manifest_path, &m, &scene, &scene_path),
        finite,
        coverage(dir, &m, &images),
        error(&manifest_path, &m, max_error),
    ];
    if m.record.atlases.iter().any(|a| !a.encoded.is_empty()) {
        checks.push(encodings(dir, &m, &images));
    }
    Ok(Report {
        dir: dir.to_path_buf(),
        scene: scene_path,
        ok: checks.iter().all(|c| c.ok),
        estimated_rel_rmse: Some(m.record.error.estimated_rel_rmse),
        checks,
    })
}

fn fail(file: &Path, message: impl Into<String>) -> Failure {
    Failure {
        file: file.to_path_buf(),
        message: message.into(),
    }
}

fn named(name: &'static str, summary: String, failures: Vec<Failure>) -> Check {
    Check {
        name,
        ok: failures.is_empty(),
        summary,
        failures,
    }
}

/// Complete: listed files present with their recorded hashes.
fn complete(dir: &Path, m: &LightmapManifest) -> Check {
    let mut failures = Vec::new();
    if m.files.is_empty() {
        failures.push(fail(&dir.join(MANIFEST), "lists no output files"));
    }
    for f in m.files.iter().filter(|f| *f != MANIFEST) {
        let p = dir.join(f);
        match (hash_file(&p), m.hash_of(f)) {
            (None, _) => failures.push(fail(&p, "missing or unreadable")),
            (Some(h), Some(rec)) if h != rec => {
                failures.push(fail(&p, "changed since the bake (BLAKE3 differs from bake.json)"))
            }
            (Some(_), None) => failures.push(fail(&p, "bake.json records no hash for it")),
            _ => {}
        }
    }
    named(
        "complete",
        format!("{} files listed in bake.json", m.files.len()),
        failures,
    )
}

/// Up to date: same Kiln, a complete set of this Kiln's settings, same inputs.
fn up_to_date(manifest_path: &Path, m: &LightmapManifest, scene: &kiln_scene::Scene, scene_path: &Path) -> Check {
    let mut failures = Vec::new();
    if m.format != FORMAT_VERSION || m.kiln_version != env!("CARGO_PKG_VERSION") {
        failures.push(fail(
            manifest_path,
            format!(
                "baked by Kiln {:?} (format {}), this is Kiln {:?} (format {FORMAT_VERSION})",
                m.kiln_version,
                m.format,
                env!("CARGO_PKG_VERSION")
            ),
        ));
    }
    let settings = serde_json::from_value::<LightmapSettings>(m.settings.clone());
    if let Err(e) = &settings {
        failures.push(fail(
            manifest_path,
            format!("its settings are not this Kiln's ({e}): rebake"),
        ));
    }
    // The scene's files as its import just read them, and the sky map on disk.
    let mut expected: Vec<Input> = scene.files.iter().map(Input::from).collect();
    if let Some(sky) = m.settings["sky_map"].as_str() {
        expected.extend(inputs_now(&[PathBuf::from(sky)]));
    }
    if m.inputs.len() != expected.len() {
        failures.push(fail(
            scene_path,
            format!(
                "the scene now reads {} files, the bake read {}",
                expected.len(),
                m.inputs.len()
            ),
        ));
    }
    for (now, r) in expected.iter().zip(&m.inputs) {
        let p = Path::new(&now.path);
        if now.blake3.is_none() {
            failures.push(fail(p, "input missing or unreadable"));
        } else if now.blake3 != r.blake3 {
            failures.push(fail(
                p,
                "changed since the bake (BLAKE3 differs from bake.json): rebake",
            ));
        }
    }
    named("up to date", format!("{} input files hashed", expected.len()), failures)
}

/// Finite: every atlas decodes, has its recorded size and is free of NaN and Inf.
fn finite(dir: &Path, m: &LightmapManifest) -> (Check, Vec<Option<Rgba>>) {
    let mut images = Vec::new();
    let mut failures = Vec::new();
    for a in &m.record.atlases {
        let p = dir.join(&a.file);
        match kiln_scene::io::read_exr_rgba(&p) {
            Ok((w, h, texels)) => {
                let bad = texels.iter().filter(|t| t.iter().any(|v| !v.is_finite())).count();
                if bad > 0 {
                    failures.push(fail(&p, format!("{bad} texels are NaN or Inf")));
                }
                if (a.width as usize, a.height as usize) != (w, h) {
                    failures.push(fail(&p, format!("is {w}×{h}, bake.json says {}×{}", a.width, a.height)));
                }
                images.push(Some((w, h, texels)));
            }
            Err(e) => {
                failures.push(fail(&p, format!("cannot be decoded: {e}")));
                images.push(None);
            }
        }
        // A directional bake's L1 image: finite, and as wide as its atlas with
        // a whole number of layers.
        if let Some(file) = &a.directional {
            let p = dir.join(file);
            match kiln_scene::io::read_exr_rgba(&p) {
                Ok((w, h, texels)) => {
                    let bad = texels.iter().filter(|t| t.iter().any(|v| !v.is_finite())).count();
                    if bad > 0 {
                        failures.push(fail(&p, format!("{bad} texels are NaN or Inf")));
                    }
                    let layers = h / (a.height as usize).max(1);
                    if w != a.width as usize || !matches!(layers, 1 | 3) || layers * a.height as usize != h {
                        failures.push(fail(
                            &p,
                            format!("is {w}×{h}, not 1 or 3 layers of the atlas's {}×{}", a.width, a.height),
                        ));
                    }
                }
                Err(e) => failures.push(fail(&p, format!("cannot be decoded: {e}"))),
            }
        }
        if let Some(file) = &a.shadowmask {
            failures.extend(shadowmask_failure(&dir.join(file), a.width, a.height));
        }
    }
    // Light probes: the file and its visibility read and validated, and as
    // many probes as bake.json says.
    if let Some(p) = &m.record.probes {
        let path = dir.join(&p.file);
        match kiln_scene::probes::read(&path) {
            Ok((file, _)) if file.probes.len() != p.count => failures.push(fail(
                &path,
                format!("{} probes, bake.json says {}", file.probes.len(), p.count),
            )),
            Ok(_) => {}
            Err((path, message)) => failures.push(fail(&path, message)),
        }
    }
    // Reflection probes: the file and every cube map read and validated, and
    // as many probes as bake.json says.
    if let Some(r) = &m.record.reflections {
        let path = dir.join(&r.file);
        match kiln_scene::reflection::read(&path) {
            Ok((file, _)) if file.probes.len() != r.count => failures.push(fail(
                &path,
                format!("{} reflection probes, bake.json says {}", file.probes.len(), r.count),
            )),
            Ok(_) => {}
            Err((path, message)) => failures.push(fail(&path, message)),
        }
    }
    let decoded = images.iter().filter(|i| i.is_some()).count();
    let summary = format!("{decoded} of {} atlases decoded", m.record.atlases.len());
    (named("finite", summary, failures), images)
}

/// A shadow mask that does not decode as an 8-bit RGBA PNG of its atlas's size.
fn shadowmask_failure(p: &Path, width: u32, height: u32) -> Option<Failure> {
    let img = match image::ImageReader::open(p).and_then(|r| r.with_guessed_format()) {
        Ok(r) => r.decode(),
        Err(e) => return Some(fail(p, format!("cannot be read: {e}"))),
    };
    match img {
        Ok(image::DynamicImage::ImageRgba8(i)) if i.dimensions() == (width, height) => None,
        Ok(i) => Some(fail(
            p,
            format!(
                "is a {}×{} {:?} image, not the atlas's {width}×{height} RGBA8",
                i.width(),
                i.height(),
                i.color()
            ),
        )),
        Err(e) => Some(fail(p, format!("cannot be decoded: {e}"))),
    }
}

/// A compact copy read back: width, height and per texel its decoded RGB and,
/// for RGBM, its bound.
type Decoded = (u32, u32, Vec<([f32; 3], Option<f32>)>);

/// Encodings: every compact copy decodes, has its atlas's size, and holds each
/// texel's RGB within its documented bound of the EXR (docs/CONVENTIONS.md,
/// "Compact encodings"); RGBM's range covers the atlas.
fn encodings(dir: &Path, m: &LightmapManifest, images: &[Option<Rgba>]) -> Check {
    use crate::io::compact::{self, Encoding};
    let mut failures = Vec::new();
    let mut worst: Vec<(Encoding, f32)> = Vec::new();
    for (a, img) in m.record.atlases.iter().zip(images) {
        let Some((w, h, exr)) = img else { continue };
        for e in &a.encoded {
            let p = dir.join(&e.uri);
            let bytes = match std::fs::read(&p) {
                Ok(b) => b,
                Err(err) => {
                    failures.push(fail(&p, format!("cannot be read: {err}")));
                    continue;
                }
            };
            // Per texel: decoded RGB and, for RGBM, its bound (KTX2's depends on
            // the EXR value: `half_bound`).
            let decoded: Result<Decoded, String> = match e.encoding {
                Encoding::Rgbm => match e.range {
                    Some(r) if r.is_finite() && r > 0.0 => compact::read_rgbm_png(&bytes).map(|(w, h, px)| {
                        let t = px
                            .into_iter()
                            .map(|p| (compact::rgbm_decode(p, r), Some(compact::rgbm_bound(p, r))));
                        (w, h, t.collect())
                    }),
                    _ => Err("bake.json gives RGBM no positive range".into()),
                },
                Encoding::Ktx2 => compact::read_ktx2_rgba16f(&bytes).map(|(w, h, px)| {
                    let t = px.into_iter().map(|p| ([p[0], p[1], p[2]], None));
                    (w, h, t.collect())
                }),
            };
            let (dw, dh, texels) = match decoded {
                Ok(d) => d,
                Err(err) => {
                    failures.push(fail(&p, format!("cannot be decoded: {err}")));
                    continue;
                }
            };
            if (dw as usize, dh as usize) != (*w, *h) {
                failures.push(fail(&p, format!("is {dw}×{dh}, its atlas {w}×{h}")));
                continue;
            }
            let max = exr
                .iter()
                .flat_map(|t| [t[0], t[1], t[2]])
                .fold(0.0f32, f32::max)
                .max(1e-30);
            let (mut over, mut err_max) = (0usize, 0.0f32);
            for (t, (d, bound)) in exr.iter().zip(&texels) {
                for k in 0..3 {
                    let bound = bound.unwrap_or_else(|| compact::half_bound(t[k]));
                    let err = (d[k] - t[k]).abs();
                    // Over the bound, or not a number.
                    if !matches!(
                        err.partial_cmp(&bound),
                        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
                    ) {
                        over += 1;
                    }
                    err_max = err_max.max(err);
                }
            }
            if over > 0 {
                failures.push(fail(
                    &p,
                    format!(
                        "{over} texel channels differ from {} by more than the {} bound: re-bake",
                        a.file,
                        e.encoding.name()
                    ),
                ));
            }
            match worst.iter_mut().find(|(k, _)| *k == e.encoding) {
                Some((_, w)) => *w = w.max(err_max / max),
                None => worst.push((e.encoding, err_max / max)),
            }
        }
    }
    let summary = worst
        .iter()
        .map(|(e, w)| format!("{}: largest error {:.3} % of the atlas maximum", e.name(), w * 100.0))
        .collect::<Vec<_>>()
        .join(", ");
    named("encodings", summary, failures)
}

/// Error: the bake's own estimate against the threshold.
fn error(manifest_path: &Path, m: &LightmapManifest, max_error: Option<f64>) -> Check {
    let e = m.record.error.estimated_rel_rmse;
    let mut failures = Vec::new();
    if let Some(max) = max_error
        && (e.is_nan() || e > max)
    {
        failures.push(fail(
                manifest_path,
                format!("estimated relative RMSE {e:.4} is above --max-error {max}: bake with more --samples or a lower --target-error"),
            ));
    }
    let summary = match max_error {
        Some(max) => format!("estimated relative RMSE {e:.4} (max {max})"),
        None => format!("estimated relative RMSE {e:.4} (no --max-error)"),
    };
    named("error", summary, failures)
}

/// Coverage: every lightmapped primitive of the output glTF has valid texels.
fn coverage(dir: &Path, m: &LightmapManifest, images: &[Option<Rgba>]) -> Check {
    let (failures, ok, hidden) = coverage_failures(dir, m, images);
    let also = if hidden > 0 {
        format!("; {hidden} lie entirely inside other geometry, as bake.json records (skipped.hidden)")
    } else {
        String::new()
    };
    named(
        "coverage",
        format!("{ok} lightmapped primitives have valid texels{also}"),
        failures,
    )
}

/// The output glTF of the bake, and the placements bake.json records for its nodes.
fn output_placements(
    dir: &Path,
    m: &LightmapManifest,
    failures: &mut Vec<Failure>,
) -> Option<(kiln_scene::Scene, PathBuf, Vec<Placement>)> {
    let Some(gltf) = m.files.iter().find(|f| f.ends_with(".gltf")) else {
        failures.push(fail(&dir.join(MANIFEST), "lists no lightmapped glTF"));
        return None;
    };
    let gpath = dir.join(gltf);
    let out = match kiln_scene::load(&gpath) {
        Ok(s) => s,
        Err(e) => {
            failures.push(fail(&gpath, format!("cannot be read: {e}")));
            return None;
        }
    };
    let mut placements = Vec::new();
    for inst in &m.record.instances {
        let Some(i) = out.instances.iter().position(|i| i.node == inst.node) else {
            failures.push(fail(
                &gpath,
                format!(
                    "bake.json places node {}, which has no mesh in the output glTF",
                    inst.node
                ),
            ));
            continue;
        };
        placements.push(Placement {
            instance: i as u32,
            atlas: inst.atlas,
            scale_offset: inst.scale_offset,
        });
    }
    Some((out, gpath, placements))
}

/// Failures of the coverage check, the number of primitives that passed, and
/// the number without valid texels that the bake recorded as hidden.
fn coverage_failures(dir: &Path, m: &LightmapManifest, images: &[Option<Rgba>]) -> (Vec<Failure>, usize, usize) {
    let mut failures = Vec::new();
    let Some((out, gpath, placements)) = output_placements(dir, m, &mut failures) else {
        return (failures, 0, 0);
    };
    let recorded_hidden = |node: usize, p: u32| {
        m.record
            .skipped
            .hidden
            .iter()
            .any(|h| h.node == node && h.primitive == p as usize)
    };
    let mut hidden = 0;
    let geom = Geometry::build(&out);
    // Per (instance, primitive): covered texels and valid ones (A = 1).
    let mut counts = std::collections::BTreeMap::<(u32, u32), (u64, u64)>::new();
    for pl in &placements {
        let Some(Some((w, h, texels))) = images.get(pl.atlas as usize) else {
            failures.push(fail(
                &dir.join(atlas_file(pl.atlas as usize)),
                format!(
                    "atlas {} of node {} is missing or unreadable",
                    pl.atlas, out.instances[pl.instance as usize].node
                ),
            ));
            continue;
        };
        for (t, src) in geom
            .source
            .iter()
            .enumerate()
            .filter(|(_, s)| s.instance == pl.instance)
        {
            let c = counts.entry((src.instance, src.primitive)).or_default();
            let Some(tc) = texel_coords(&geom, UvSet::Lightmap, t, pl.scale_offset, *w as u32, *h as u32) else {
                continue;
            };
            for_each_covered_texel(tc, *w as u32, *h as u32, |x, y| {
                c.0 += 1;
                c.1 += (texels[y as usize * w + x as usize][3] > 0.0) as u64;
            });
        }
    }
    let mut ok = 0;
    for (&(i, p), &(covered, valid)) in &counts {
        let inst = &out.instances[i as usize];
        let what = format!(
            "node {} '{}', mesh {} '{}', primitive {p}",
            inst.node, inst.name, inst.mesh, out.meshes[inst.mesh].name
        );
        if covered == 0 {
            failures.push(fail(
                &gpath,
                format!("{what}: its TEXCOORD_1 covers no texel of its atlas"),
            ));
        } else if valid == 0 && recorded_hidden(inst.node, p) {
            hidden += 1;
        } else if valid == 0 {
            let atlas = placements.iter().find(|pl| pl.instance == i).map_or(0, |pl| pl.atlas);
            failures.push(fail(
                &dir.join(atlas_file(atlas as usize)),
                format!("{what}: none of its {covered} texels is valid (alpha 0)"),
            ));
        } else {
            ok += 1;
        }
    }
    (failures, ok, hidden)
}
