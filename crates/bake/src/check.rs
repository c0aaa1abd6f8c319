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
//! - **finite**: every atlas decodes and holds no NaN or Inf;
//! - **coverage**: every lightmapped primitive of the output glTF covers texels of
//!   its atlas (through its node's `scale_offset`) and at least one is valid;
//! - **error**: the bake's estimated relative RMSE is at most a threshold.
//!
//! A bake or scene that cannot be read at all is an `Err` (the CLI exits 2);
//! failed checks are reported in the [`Report`] (exit 1).

use crate::geometry::Geometry;
use crate::output::{FORMAT_VERSION, hash_file};
use crate::{BakeError, atlas::Placement, raster};
use serde_json::Value;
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
    let manifest_path = dir.join("bake.json");
    let text = std::fs::read(&manifest_path).map_err(|e| unreadable(&manifest_path, e))?;
    let m: Value = serde_json::from_slice(&text).map_err(|e| unreadable(&manifest_path, e))?;
    if m["kind"] != "lightmap" {
        return Err(unreadable(
            &manifest_path,
            "not a Kiln light-map bake (kind is not \"lightmap\")",
        ));
    }
    let recorded_scene = m["scene"]
        .as_str()
        .map(PathBuf::from)
        .ok_or_else(|| unreadable(&manifest_path, "no \"scene\" entry"))?;
    let scene_path = scene.map_or(recorded_scene, Path::to_path_buf);
    let scene = kiln_scene::load(&scene_path)?;

    let fail = |file: &Path, message: String| Failure {
        file: file.to_path_buf(),
        message,
    };
    let mut checks = Vec::new();

    // Complete: listed files present with their recorded hashes.
    let files: Vec<String> = m["files"]
        .as_array()
        .map(|f| f.iter().filter_map(|s| s.as_str().map(str::to_string)).collect())
        .unwrap_or_default();
    let mut failures = Vec::new();
    if files.is_empty() {
        failures.push(fail(&manifest_path, "lists no output files".into()));
    }
    for f in files.iter().filter(|f| *f != "bake.json") {
        let p = dir.join(f);
        match (hash_file(&p), m["file_hashes"][f].as_str()) {
            (None, _) => failures.push(fail(&p, "missing or unreadable".into())),
            (Some(h), Some(rec)) if h != rec => failures.push(fail(
                &p,
                "changed since the bake (BLAKE3 differs from bake.json)".into(),
            )),
            (Some(_), None) => failures.push(fail(&p, "bake.json records no hash for it".into())),
            _ => {}
        }
    }
    checks.push(Check {
        name: "complete",
        ok: failures.is_empty(),
        summary: format!("{} files listed in bake.json", files.len()),
        failures,
    });

    // Up to date: same Kiln, same inputs.
    let mut failures = Vec::new();
    if m["format"] != FORMAT_VERSION || m["kiln_version"] != env!("CARGO_PKG_VERSION") {
        failures.push(fail(
            &manifest_path,
            format!(
                "baked by Kiln {} (format {}), this is Kiln {} (format {FORMAT_VERSION})",
                m["kiln_version"],
                m["format"],
                env!("CARGO_PKG_VERSION")
            ),
        ));
    }
    if let Err(e) = serde_json::from_value::<crate::LightmapSettings>(m["settings"].clone()) {
        failures.push(fail(
            &manifest_path,
            format!("its settings are not this Kiln's ({e}): rebake"),
        ));
    }
    let mut expected: Vec<PathBuf> = scene.files.clone();
    if let Some(sky) = m["settings"]["sky_map"].as_str() {
        expected.push(PathBuf::from(sky));
    }
    let recorded = m["inputs"].as_array().cloned().unwrap_or_default();
    if recorded.len() != expected.len() {
        failures.push(fail(
            &scene_path,
            format!(
                "the scene now reads {} files, the bake read {}",
                expected.len(),
                recorded.len()
            ),
        ));
    }
    for (p, r) in expected.iter().zip(&recorded) {
        let now = hash_file(p);
        if now.is_none() {
            failures.push(fail(p, "input missing or unreadable".into()));
        } else if now.as_deref() != r["blake3"].as_str() {
            failures.push(fail(
                p,
                "changed since the bake (BLAKE3 differs from bake.json): rebake".into(),
            ));
        }
    }
    checks.push(Check {
        name: "up to date",
        ok: failures.is_empty(),
        summary: format!("{} input files hashed", expected.len()),
        failures,
    });

    // Finite: every atlas decodes and is free of NaN and Inf.
    let atlases = m["atlases"].as_array().cloned().unwrap_or_default();
    let mut images: Vec<Option<(usize, usize, Vec<[f32; 4]>)>> = Vec::new();
    let mut failures = Vec::new();
    for a in &atlases {
        let Some(name) = a["file"].as_str() else {
            failures.push(fail(&manifest_path, "an atlas entry has no \"file\"".into()));
            images.push(None);
            continue;
        };
        let p = dir.join(name);
        match read_exr(&p) {
            Ok((w, h, texels)) => {
                let bad = texels.iter().filter(|t| t.iter().any(|v| !v.is_finite())).count();
                if bad > 0 {
                    failures.push(fail(&p, format!("{bad} texels are NaN or Inf")));
                }
                let (ew, eh) = (a["width"].as_u64(), a["height"].as_u64());
                if ew != Some(w as u64) || eh != Some(h as u64) {
                    failures.push(fail(&p, format!("is {w}×{h}, bake.json says {ew:?}×{eh:?}")));
                }
                images.push(Some((w, h, texels)));
            }
            Err(e) => {
                failures.push(fail(&p, format!("cannot be decoded: {e}")));
                images.push(None);
            }
        }
    }
    checks.push(Check {
        name: "finite",
        ok: failures.is_empty(),
        summary: format!(
            "{} of {} atlases decoded",
            images.iter().filter(|i| i.is_some()).count(),
            atlases.len()
        ),
        failures,
    });

    // Coverage: every lightmapped primitive of the output glTF has valid texels.
    let failures = coverage(dir, &m, &images);
    let covered = failures.1;
    checks.push(Check {
        name: "coverage",
        ok: failures.0.is_empty(),
        summary: format!("{covered} lightmapped primitives have valid texels"),
        failures: failures.0,
    });

    // Error: the bake's own estimate against the threshold.
    let estimate = m["error"]["estimated_rel_rmse"].as_f64();
    let mut failures = Vec::new();
    if let Some(max) = max_error {
        match estimate {
            None => failures.push(fail(&manifest_path, "records no error estimate".into())),
            Some(e) if e.is_nan() || e > max => failures.push(fail(
                &manifest_path,
                format!("estimated relative RMSE {e:.4} is above --max-error {max}: bake with more --samples or a lower --target-error"),
            )),
            _ => {}
        }
    }
    checks.push(Check {
        name: "error",
        ok: failures.is_empty(),
        summary: match (estimate, max_error) {
            (Some(e), Some(max)) => format!("estimated relative RMSE {e:.4} (max {max})"),
            (Some(e), None) => format!("estimated relative RMSE {e:.4} (no --max-error)"),
            (None, _) => "no error estimate".into(),
        },
        failures,
    });

    Ok(Report {
        dir: dir.to_path_buf(),
        scene: scene_path,
        ok: checks.iter().all(|c| c.ok),
        estimated_rel_rmse: estimate,
        checks,
    })
}

/// Read an EXR atlas without rejecting non-finite texels (they are counted).
fn read_exr(path: &Path) -> Result<(usize, usize, Vec<[f32; 4]>), String> {
    let image = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), res.height(), vec![[0.0f32; 4]; res.width() * res.height()]),
        |img: &mut (usize, usize, Vec<[f32; 4]>), pos, (r, g, b, a): (f32, f32, f32, f32)| {
            let w = img.0;
            img.2[pos.y() * w + pos.x()] = [r, g, b, a];
        },
    )
    .map_err(|e| e.to_string())?;
    Ok(image.layer_data.channel_data.pixels)
}

/// Failures of the coverage check and the number of primitives that passed.
fn coverage(dir: &Path, m: &Value, images: &[Option<(usize, usize, Vec<[f32; 4]>)>]) -> (Vec<Failure>, usize) {
    let mut failures = Vec::new();
    let Some(gltf) = m["files"]
        .as_array()
        .and_then(|f| f.iter().filter_map(Value::as_str).find(|f| f.ends_with(".gltf")))
    else {
        failures.push(Failure {
            file: dir.join("bake.json"),
            message: "lists no lightmapped glTF".into(),
        });
        return (failures, 0);
    };
    let gpath = dir.join(gltf);
    let out = match kiln_scene::load(&gpath) {
        Ok(s) => s,
        Err(e) => {
            failures.push(Failure {
                file: gpath,
                message: format!("cannot be read: {e}"),
            });
            return (failures, 0);
        }
    };
    let geom = Geometry::build(&out);
    // Placements from bake.json, by node index of the output glTF.
    let mut placements = Vec::new();
    for inst in m["instances"].as_array().into_iter().flatten() {
        let node = inst["node"].as_u64().unwrap_or(u64::MAX) as usize;
        let so: Vec<f32> = inst["scale_offset"]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_f64().map(|v| v as f32)).collect())
            .unwrap_or_default();
        let (Some(i), Ok(so), Some(atlas)) = (
            out.instances.iter().position(|i| i.node == node),
            <[f32; 4]>::try_from(so),
            inst["atlas"].as_u64(),
        ) else {
            failures.push(Failure {
                file: gpath.clone(),
                message: format!("bake.json places node {node}, which has no mesh in the output glTF"),
            });
            continue;
        };
        placements.push(Placement {
            instance: i as u32,
            atlas: atlas as u32,
            scale_offset: so,
        });
    }
    // Per (instance, primitive): covered texels and valid ones (A = 1).
    let mut counts = std::collections::BTreeMap::<(u32, u32), (u64, u64)>::new();
    for pl in &placements {
        let file = dir.join(crate::output::atlas_file(pl.atlas as usize));
        let Some(Some((w, h, texels))) = images.get(pl.atlas as usize) else {
            failures.push(Failure {
                file,
                message: format!(
                    "atlas {} of node {} is missing or unreadable",
                    pl.atlas, out.instances[pl.instance as usize].node
                ),
            });
            continue;
        };
        for (t, src) in geom.source.iter().enumerate() {
            if src.instance != pl.instance {
                continue;
            }
            let c = counts.entry((src.instance, src.primitive)).or_default();
            let Some(tc) = raster::atlas_texel_coords(&geom, t, pl.scale_offset, *w as u32, *h as u32) else {
                continue;
            };
            raster::for_each_covered_texel(tc, *w as u32, *h as u32, |x, y| {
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
            failures.push(Failure {
                file: gpath.clone(),
                message: format!("{what}: its TEXCOORD_1 covers no texel of its atlas"),
            });
        } else if valid == 0 {
            failures.push(Failure {
                file: dir.join(crate::output::atlas_file(
                    placements.iter().find(|pl| pl.instance == i).map_or(0, |pl| pl.atlas) as usize,
                )),
                message: format!("{what}: none of its {covered} texels is valid (alpha 0)"),
            });
        } else {
            ok += 1;
        }
    }
    (failures, ok)
}
