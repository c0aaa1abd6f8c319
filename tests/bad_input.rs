//! Bad input never panics: a clear error naming the file (and mesh, primitive,
//! accessor where they apply), a non-zero exit, and the output directory exactly
//! as it was. Degenerate triangles are skipped with a counted warning.

use crate::common::*;
use glam::Vec3;
use kiln_fixtures::{Prim, Scene};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A small valid scene: a lit plane with light-map UVs.
fn scene() -> Scene {
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let mesh = plane(&mut s, 1.0, m);
    s.node("plane", mesh, Vec3::ZERO);
    s.light(
        "sun",
        kiln_fixtures::Light::Directional {
            color: [1.0; 3],
            intensity: 1.0,
        },
        Vec3::Y,
        Vec3::NEG_Y,
    );
    s.pack(16, 1);
    s
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut m = BTreeMap::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            m.insert(e.path(), std::fs::read(e.path()).unwrap_or_default());
        }
    }
    m
}

/// Bake `scene_path` into an output directory holding a user's file; the bake must
/// fail, say each of `needles`, and leave the directory and its parent untouched.
fn assert_rejected(scene_path: &Path, needles: &[&str]) {
    let work = tempfile::tempdir().unwrap();
    let out = work.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    let before = snapshot(&out);
    let parent_before: Vec<_> = snapshot(work.path()).into_keys().collect();
    let o = bake(scene_path, &out, &["--resolution", "16", "--samples", "1"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "expected failure for {}", scene_path.display());
    assert_eq!(o.status.code(), Some(1), "exit code; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}: {stderr}");
    }
    assert_eq!(snapshot(&out), before, "output directory changed");
    let parent_after: Vec<_> = snapshot(work.path()).into_keys().collect();
    assert_eq!(parent_after, parent_before, "temporary files left behind");
    // And a directory that did not exist is not created.
    let fresh = work.path().join("fresh");
    let o = bake(scene_path, &fresh, &["--resolution", "16", "--samples", "1"]);
    assert!(!o.status.success() && !fresh.exists());
}

/// Write `scene()` and return (gltf path, bin path, parsed JSON).
fn written(dir: &Path) -> (PathBuf, PathBuf, serde_json::Value) {
    let p = write_scene(&scene(), dir, "s.gltf");
    let json = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    (p.clone(), p.with_extension("bin"), json)
}

/// Byte offset in the .bin of element `i`, component `c` of `accessor`.
fn offset_of(json: &serde_json::Value, accessor: usize, i: usize, c: usize, size: usize, comps: usize) -> usize {
    let a = &json["accessors"][accessor];
    let v = &json["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
    v["byteOffset"].as_u64().unwrap() as usize + (i * comps + c) * size
}

fn accessor(json: &serde_json::Value, attr: &str) -> usize {
    json["meshes"][0]["primitives"][0]["attributes"][attr].as_u64().unwrap() as usize
}

#[test]
fn missing_scene_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("nope.gltf");
    assert_rejected(&p, &["nope.gltf", "cannot read"]);
}

#[test]
fn malformed_gltf_json_and_glb() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("broken.gltf");
    std::fs::write(&p, b"{ \"asset\": { \"version\": ").unwrap();
    assert_rejected(&p, &["broken.gltf", "malformed glTF"]);
    let g = write_scene(&scene(), d.path(), "t.glb");
    let bytes = std::fs::read(&g).unwrap();
    std::fs::write(&g, &bytes[..bytes.len() / 2]).unwrap();
    assert_rejected(&g, &["t.glb", "malformed glTF"]);
}

#[test]
fn missing_buffer_file() {
    let d = tempfile::tempdir().unwrap();
    let (p, bin, _) = written(d.path());
    std::fs::remove_file(bin).unwrap();
    assert_rejected(&p, &["s.gltf", "malformed glTF"]);
}

#[test]
fn nan_and_inf_vertex_data_name_mesh_primitive_and_accessor() {
    let d = tempfile::tempdir().unwrap();
    let (p, bin, json) = written(d.path());
    let pristine = std::fs::read(&bin).unwrap();
    for (attr, value, word) in [
        ("POSITION", f32::NAN, "NaN"),
        ("NORMAL", f32::INFINITY, "Inf"),
        ("TEXCOORD_1", f32::NAN, "NaN"),
    ] {
        let acc = accessor(&json, attr);
        let comps = if attr == "TEXCOORD_1" { 2 } else { 3 };
        let mut b = pristine.clone();
        let o = offset_of(&json, acc, 2, 1, 4, comps);
        b[o..o + 4].copy_from_slice(&value.to_le_bytes());
        std::fs::write(&bin, &b).unwrap();
        let acc_s = format!("accessor {acc} ({attr})");
        assert_rejected(
            &p,
            &["s.gltf", "mesh 0 'plane'", "primitive 0", &acc_s, word, "element 2"],
        );
    }
}

#[test]
fn light_and_material_values_beyond_f32_name_the_light_or_material() {
    // JSON holds 1e39, an f32 does not: the importer read it as infinite,
    // which dropped the light as "zero intensity" and the emission as 0,
    // silently. Each is now an error naming what holds it.
    let d = tempfile::tempdir().unwrap();
    let (p, _, pristine) = written(d.path());
    type Edit = fn(&mut serde_json::Value);
    let cases: [(Edit, &[&str]); 4] = [
        (
            |j| j["extensions"]["KHR_lights_punctual"]["lights"][0]["intensity"] = 1e39.into(),
            &["light 0 'sun'", "intensity"],
        ),
        (
            |j| j["extensions"]["KHR_lights_punctual"]["lights"][0]["color"] = serde_json::json!([1, 1e39, 1]),
            &["light 0 'sun'", "color"],
        ),
        (
            |j| j["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = serde_json::json!([0.5, 0.5, 1e39, 1]),
            &["material 0 'white'", "baseColorFactor"],
        ),
        // Each finite, their product not.
        (
            |j| {
                j["materials"][0]["emissiveFactor"] = serde_json::json!([1e30, 0, 0]);
                j["materials"][0]["extensions"] =
                    serde_json::json!({"KHR_materials_emissive_strength": {"emissiveStrength": 1e30}});
                j["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual", "KHR_materials_emissive_strength"]);
            },
            &["material 0 'white'", "emissiveFactor × emissiveStrength"],
        ),
    ];
    for (edit, needles) in cases {
        let mut j = pristine.clone();
        edit(&mut j);
        std::fs::write(&p, serde_json::to_vec(&j).unwrap()).unwrap();
        assert_rejected(&p, &[&["s.gltf", "not a finite 32-bit float"], needles].concat());
    }
    let obj = d.path().join("hot.obj");
    std::fs::write(&obj, "mtllib hot.mtl\nusemtl hot\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(d.path().join("hot.mtl"), "newmtl hot\nKd 0.5 0.5 0.5\nKe 1e39 0 0\n").unwrap();
    assert_rejected(&obj, &["hot.obj", "material 'hot'", "Ke is not a finite 32-bit float"]);
}

#[test]
fn vertices_beyond_the_world_limit_name_node_mesh_primitive_and_vertex() {
    // kiln-fuzz found a POSITION component set to f32::MAX: the scene's other
    // vertices collapsed into one point of the bake frame, and a normal bake
    // reported a NaN search distance. A world-space coordinate beyond ±1e18
    // (kiln_scene::MAX_WORLD_COORDINATE), from the data or from a node's
    // transform, is now an error; a plane 1e5 from the origin (the control,
    // an open world's offset) still bakes. (Unit-sized geometry already
    // loses its shape in f64 near 1e16, where f64 steps by 2: such a plane
    // bakes nothing, with the clear error that it has no triangles.)
    let d = tempfile::tempdir().unwrap();
    let (p, bin, pristine) = written(d.path());
    let bytes = std::fs::read(&bin).unwrap();
    let mut far = bytes.clone();
    let at = offset_of(&pristine, accessor(&pristine, "POSITION"), 2, 1, 4, 3);
    far[at..at + 4].copy_from_slice(&f32::MAX.to_le_bytes());
    std::fs::write(&bin, &far).unwrap();
    assert_rejected(
        &p,
        &[
            "s.gltf",
            "mesh 0 'plane'",
            "primitive 0",
            "node 0 'plane' places vertex 2",
            "beyond the ±1e18 units",
        ],
    );
    std::fs::write(&bin, &bytes).unwrap();
    let mut j = pristine.clone();
    j["nodes"][0]["scale"] = serde_json::json!([1e19, 1, 1]);
    std::fs::write(&p, serde_json::to_vec(&j).unwrap()).unwrap();
    assert_rejected(&p, &["node 0 'plane' places vertex", "a node's scale or translation"]);
    let mut j = pristine.clone();
    j["nodes"][0]["translation"] = serde_json::json!([1e5, 0, 0]);
    std::fs::write(&p, serde_json::to_vec(&j).unwrap()).unwrap();
    let o = bake(&p, &d.path().join("ok"), &["--resolution", "16", "--samples", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_base_colour_above_one_is_held_at_one_and_said() {
    // glTF gives baseColorFactor [0, 1]: in the demo room, whose walls light
    // each other, a white wall's red of 2 bakes as a red of 1, bit for bit,
    // with a warning naming the material; a red of 0.5 (the control) bakes
    // differently, so the albedo is seen.
    let d = tempfile::tempdir().unwrap();
    let args = ["--resolution", "32", "--samples", "4", "--bounces", "2"];
    let mut bakes = Vec::new();
    for red in [2.0, 1.0, 0.5] {
        let mut s = kiln_fixtures::demo_room();
        s.materials[0].base_color[0] = red;
        let out = d.path().join(format!("red{red}"));
        bake_ok(&write_scene(&s, d.path(), &format!("red{red}.gltf")), &out, &args);
        let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap();
        let warned = m["warnings"].as_array().unwrap().iter().any(|w| {
            let w = w.as_str().unwrap();
            w.contains("material 'white'") && w.contains("outside glTF's [0, 1]")
        });
        assert_eq!(warned, red > 1.0, "red {red}: {}", m["warnings"]);
        bakes.push(std::fs::read(out.join("lightmap-0.exr")).unwrap());
    }
    assert!(bakes[0] == bakes[1], "a red of 2 bakes as 1");
    assert!(bakes[1] != bakes[2], "the albedo changes the bake");
}

#[test]
fn out_of_range_index_and_accessor_past_its_buffer() {
    let d = tempfile::tempdir().unwrap();
    let (p, bin, mut json) = written(d.path());
    let idx = json["meshes"][0]["primitives"][0]["indices"].as_u64().unwrap() as usize;
    let mut b = std::fs::read(&bin).unwrap();
    let o = offset_of(&json, idx, 4, 0, 4, 1);
    b[o..o + 4].copy_from_slice(&9999u32.to_le_bytes());
    std::fs::write(&bin, &b).unwrap();
    let acc_s = format!("accessor {idx} (indices)");
    assert_rejected(&p, &["s.gltf", "primitive 0", &acc_s, "index 9999", "out of range"]);

    let (p, _, _) = written(d.path());
    let pos = accessor(&json, "POSITION");
    json["accessors"][pos]["count"] = serde_json::json!(100000);
    std::fs::write(&p, serde_json::to_vec(&json).unwrap()).unwrap();
    // The glTF crate's validation or Kiln's accessor check: either names the file.
    assert_rejected(&p, &["s.gltf"]);
}

#[test]
fn obj_problems() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("nan.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n").unwrap();
    assert_rejected(&p, &["nan.obj", "NaN"]);
    let p = d.path().join("bad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n").unwrap();
    assert_rejected(&p, &["bad.obj", "malformed OBJ"]);
    // A valid OBJ has no light-map UVs (one UV set): Kiln generates them.
    let p = d.path().join("ok.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n").unwrap();
    let b = bake_ok(
        &p,
        &d.path().join("ok_out"),
        &["--resolution", "16", "--samples", "1", "--sky", "1,1,1"],
    );
    assert!(b.atlases[0].texels.iter().any(|t| t[3] == 1.0));
}

#[test]
fn bad_settings_and_sky_maps() {
    let d = tempfile::tempdir().unwrap();
    let (p, _, _) = written(d.path());
    let out = d.path().join("o");
    for args in [
        &["--resolution", "0"][..],
        &["--samples", "0"],
        &["--sky", "1,nan,1"],
        &["--sky", "1,2"],
        &["--sky-map", "/no/such.exr"],
    ] {
        let o = bake(&p, &out, args);
        assert!(!o.status.success(), "{args:?} accepted");
        assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
        assert!(!out.exists());
    }
    let sky = d.path().join("nan.exr");
    let mut px = vec![[1.0f32; 4]; 8 * 4];
    px[5][1] = f32::NAN;
    kiln_bake::io::image::write_exr(&sky, 8, 4, &px).unwrap();
    let o = bake(&p, &out, &["--sky-map", sky.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("nan.exr") && err.contains("NaN"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn degenerate_triangles_are_skipped_with_a_counted_warning() {
    let d = tempfile::tempdir().unwrap();
    let mut s = scene();
    {
        let p: &mut Prim = &mut s.meshes[0].1[0];
        let n = p.positions.len() as u32;
        // A repeated-vertex triangle, a zero-area (collinear) one and a 10⁻⁹ sliver.
        for q in [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.5, 1e-9, 0.0),
        ] {
            p.positions.push(q);
            p.normals.push(Vec3::Y);
            p.uv0.push(glam::Vec2::ZERO);
            p.chart_uv.push(glam::Vec2::ZERO);
            p.chart.push(0);
            p.uv1.as_mut().unwrap().push(glam::Vec2::new(0.5, 0.5));
        }
        p.indices.extend([n, n, n + 1, n, n + 1, n + 2, n, n + 2, n + 3]);
    }
    let p = write_scene(&s, d.path(), "degenerate.gltf");
    let out = d.path().join("out");
    let b = bake_ok(&p, &out, &["--resolution", "16", "--samples", "2"]);
    assert_eq!(b.manifest["stats"]["degenerate_triangles"], 3);
    let w = b.manifest["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .any(|w| w.as_str().unwrap().starts_with("3 degenerate triangles")),
        "{w:?}"
    );
}

#[test]
fn user_files_are_never_overwritten_and_rebakes_replace_their_own_outputs() {
    let d = tempfile::tempdir().unwrap();
    let (p, _, _) = written(d.path());
    let out = d.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("lightmap-0.exr"), b"a user's file").unwrap();
    let o = bake(&p, &out, &["--resolution", "16", "--samples", "1"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("refusing to overwrite"));
    assert_eq!(std::fs::read(out.join("lightmap-0.exr")).unwrap(), b"a user's file");

    // Into an earlier bake's directory: outputs are replaced, other files stay.
    let out = d.path().join("out2");
    bake_ok(&p, &out, &["--resolution", "16", "--samples", "1"]);
    std::fs::write(out.join("README.txt"), b"keep").unwrap();
    let b = bake_ok(&p, &out, &["--resolution", "32", "--samples", "4"]);
    assert_eq!(b.manifest["settings"]["samples"], 4);
    assert_eq!(b.atlases[0].width, 32, "the atlas is the new bake's");
    assert_eq!(std::fs::read(out.join("README.txt")).unwrap(), b"keep");
    // The input scene is untouched by all of this.
    assert!(p.exists());
}

#[test]
fn a_bake_from_an_older_kiln_is_replaced_not_refused() {
    // An earlier Kiln's bake.json may lack fields this one records (file_hashes,
    // new settings): its `files` still say which files a rebake may replace, so the
    // rebake goes through and a user file beside them stays untouched.
    let d = tempfile::tempdir().unwrap();
    let (p, _, _) = written(d.path());
    let out = d.path().join("o");
    bake_ok(&p, &out, &["--resolution", "16", "--samples", "1"]);
    let mpath = out.join("bake.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    let o = m.as_object_mut().unwrap();
    o.remove("file_hashes");
    o["settings"].as_object_mut().unwrap().remove("denoise");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    let b = bake_ok(&p, &out, &["--resolution", "16", "--samples", "2"]);
    assert!(b.atlases[0].texels.iter().any(|t| t[3] == 1.0));
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    assert!(m["file_hashes"].is_object(), "rebaked with this Kiln's manifest");
}

#[test]
fn a_layout_beyond_the_texel_bound_is_refused_before_packing() {
    // At 20000 texels per unit the Cornell box's generated charts would cover
    // about 1.1·10¹⁰ texels (10⁴ atlases of 1024²): refused from the density
    // alone, before uvunwrap packs a page, in well under a second; nothing written.
    let d = tempfile::tempdir().unwrap();
    let obj = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/cornell-box/CornellBox-Original.obj");
    let out = d.path().join("out");
    let t = std::time::Instant::now();
    let o = bake(
        &obj,
        &out,
        &["--texel-density", "20000", "--max-resolution", "1024", "--samples", "1"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("more than the 268435456"), "{err}");
    assert!(t.elapsed().as_secs_f64() < 10.0, "refused only after {:?}", t.elapsed());
    assert!(!out.exists());
}
