//! `kiln check DIR`: passes a fresh bake; fails a stale one (scene edited), a
//! truncated EXR, an EXR with a NaN, and an error above `--max-error`, each failure
//! named with its file; cannot-read cases exit 2.

use crate::common::*;
use glam::Vec3;
use kiln_fixtures::{Light, Prim, Scene};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

fn scene() -> Scene {
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    let mut b = Prim {
        material: m,
        ..Default::default()
    };
    b.cuboid(Vec3::ZERO, Vec3::splat(0.25), false);
    let block = s.mesh("block", vec![b]);
    s.node("block", block, Vec3::new(0.0, 0.5, 0.0));
    s.light(
        "sun",
        Light::Directional {
            color: [1.0; 3],
            intensity: 3.0,
        },
        Vec3::Y,
        Vec3::new(0.2, -1.0, 0.1),
    );
    s.pack(32, 2);
    s
}

fn fresh(dir: &Path) -> (PathBuf, PathBuf) {
    let path = write_scene(&scene(), dir, "scene.gltf");
    let out = dir.join("out");
    bake_ok(
        &path,
        &out,
        &["--resolution", "32", "--samples", "16", "--sky", "0.2,0.2,0.2"],
    );
    (path, out)
}

fn check(out: &Path, extra: &[&str]) -> Output {
    kiln().arg("check").arg(out).args(extra).output().expect("kiln runs")
}

fn json_report(out: &Path, extra: &[&str]) -> (Option<i32>, Value) {
    let o = check(out, &[extra, &["--json"]].concat());
    let v = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)));
    (o.status.code(), v)
}

/// The failures of check `name` in a JSON report.
fn failures(v: &Value, name: &str) -> Vec<(String, String)> {
    let c = v["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap();
    c["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["file"].as_str().unwrap().to_string(),
                f["message"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn a_fresh_bake_passes_every_check() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out) = fresh(dir.path());
    let o = check(&out, &["--max-error", "0.5"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}");
    for name in ["complete", "up to date", "finite", "coverage", "error"] {
        assert!(text.contains(name), "{name} in {text}");
    }
    let (code, v) = json_report(&out, &["--max-error", "0.5"]);
    assert_eq!(code, Some(0));
    assert_eq!(v["ok"], true);
    assert_eq!(v["checks"].as_array().unwrap().len(), 5);
    let e = v["estimated_rel_rmse"].as_f64().unwrap();
    assert!(e > 0.0 && e < 0.5, "{e}");
    // Two primitives (plane, block) each have valid texels.
    let cov = v["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "coverage")
        .unwrap();
    assert!(
        cov["summary"].as_str().unwrap().starts_with("2 lightmapped primitives"),
        "{cov}"
    );
}

#[test]
fn an_edited_scene_makes_the_bake_stale() {
    let dir = tempfile::tempdir().unwrap();
    let (path, out) = fresh(dir.path());
    let text = std::fs::read_to_string(&path).unwrap().replacen(
        "\"generator\": \"kiln-fixtures\"",
        "\"generator\": \"kiln-fixtures (edited)\"",
        1,
    );
    std::fs::write(&path, text).unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1));
    let f = failures(&v, "up to date");
    assert_eq!(f.len(), 1, "{f:?}");
    assert!(
        f[0].0.ends_with("scene.gltf") && f[0].1.contains("changed since the bake"),
        "{f:?}"
    );
    assert!(failures(&v, "complete").is_empty() && failures(&v, "finite").is_empty());
}

#[test]
fn a_truncated_exr_fails_with_its_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out) = fresh(dir.path());
    let exr = out.join("lightmap-0.exr");
    let bytes = std::fs::read(&exr).unwrap();
    std::fs::write(&exr, &bytes[..bytes.len() / 2]).unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1));
    let f = failures(&v, "finite");
    assert!(
        f.len() == 1 && f[0].0.ends_with("lightmap-0.exr") && f[0].1.contains("cannot be decoded"),
        "{f:?}"
    );
    assert!(failures(&v, "complete")[0].1.contains("changed since the bake"));
    // Human-readable output names the file too, and exits 1.
    let o = check(&out, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("lightmap-0.exr: cannot be decoded"));
}

#[test]
fn an_exr_with_a_nan_fails() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out) = fresh(dir.path());
    let exr = out.join("lightmap-0.exr");
    let lm = kiln_runtime::Lightmap::load(&exr).unwrap();
    let mut texels = lm.texels.clone();
    let i = texels.iter().position(|t| t[3] == 1.0).unwrap();
    texels[i][1] = f32::NAN;
    std::fs::write(
        &exr,
        kiln_bake::io::image::exr_bytes(lm.width as u32, lm.height as u32, &texels).unwrap(),
    )
    .unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1));
    let f = failures(&v, "finite");
    assert!(
        f.len() == 1 && f[0].0.ends_with("lightmap-0.exr") && f[0].1 == "1 texels are NaN or Inf",
        "{f:?}"
    );
}

#[test]
fn an_error_above_the_threshold_and_unreadable_bakes() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out) = fresh(dir.path());
    let (code, v) = json_report(&out, &["--max-error", "0.0001"]);
    assert_eq!(code, Some(1));
    assert!(failures(&v, "error")[0].1.contains("above --max-error 0.0001"));
    // No bake there, or a scene that cannot be read: exit 2.
    let o = check(&dir.path().join("nothing"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bake.json"));
    let o = check(&out, &["--scene", dir.path().join("missing.gltf").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.gltf"));
    // Settings from another Kiln (a field missing) are not up to date.
    let mpath = out.join("bake.json");
    let original = std::fs::read(&mpath).unwrap();
    let mut m: Value = serde_json::from_slice(&original).unwrap();
    m["settings"].as_object_mut().unwrap().remove("samples");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1));
    let f = failures(&v, "up to date");
    assert!(f[0].0.ends_with("bake.json") && f[0].1.contains("settings"), "{f:?}");
    std::fs::write(&mpath, original).unwrap();
    // A deleted output is incomplete.
    std::fs::remove_file(out.join("lightmap-0.png")).unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1));
    assert!(failures(&v, "complete")[0].0.ends_with("lightmap-0.png"));
}

#[test]
fn a_primitive_sunk_inside_other_geometry_is_expected_not_a_failure() {
    // A small cube entirely inside a solid block: every one of its texels sees
    // the block's inside, so none is valid. The bake lists it in
    // skipped.hidden with a warning, and `kiln check` passes, naming the case
    // (it used to fail coverage).
    let d = tempfile::tempdir().unwrap();
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let floor = plane(&mut s, 1.0, m);
    s.node("floor", floor, Vec3::ZERO);
    let mut big = Prim {
        material: m,
        ..Default::default()
    };
    big.cuboid(Vec3::ZERO, Vec3::splat(0.4), false);
    let big = s.mesh("block", vec![big]);
    s.node("block", big, Vec3::new(0.0, 0.4, 0.0));
    let mut small = Prim {
        material: m,
        ..Default::default()
    };
    small.cuboid(Vec3::ZERO, Vec3::splat(0.1), false);
    let small = s.mesh("sunk", vec![small]);
    s.node("sunk", small, Vec3::new(0.0, 0.4, 0.0));
    s.pack(64, 2);
    let path = write_scene(&s, d.path(), "scene.gltf");
    let out = d.path().join("out");
    let b = bake_ok(
        &path,
        &out,
        &["--resolution", "64", "--samples", "16", "--sky", "1,1,1"],
    );
    let hidden = b.manifest["skipped"]["hidden"].as_array().unwrap();
    assert_eq!(hidden.len(), 1, "{hidden:?}");
    assert_eq!(hidden[0]["name"], "sunk");
    assert!(
        b.manifest["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("entirely inside or behind other geometry"))
    );
    let o = check(&out, &[]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("1 lie entirely inside other geometry"), "{text}");
}

#[test]
fn a_bake_json_from_another_kiln_fails_the_check_instead_of_being_unreadable() {
    // A bake.json an older Kiln wrote, missing a record this one requires
    // (`layout`): not current, so check `complete` fails with exit 1 and says
    // to rebake; the same damage under this Kiln's own version is a corrupt
    // file (exit 2, cannot read), as before.
    let d = tempfile::tempdir().unwrap();
    let (_, out) = fresh(d.path());
    let mpath = out.join("bake.json");
    let mut m: Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m.as_object_mut().unwrap().remove("layout");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    assert_eq!(
        check(&out, &[]).status.code(),
        Some(2),
        "same version, damaged: unreadable"
    );
    m["kiln_version"] = Value::String("0.0.1".into());
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    let (code, v) = json_report(&out, &[]);
    assert_eq!(code, Some(1), "{v}");
    let f = failures(&v, "complete");
    assert!(
        f.iter()
            .any(|(file, msg)| file.ends_with("bake.json") && msg.contains("Kiln 0.0.1") && msg.contains("rebake")),
        "{f:?}"
    );
}
