//! Sharded bakes (`bake lightmap --shard I/N`, `kiln merge`): merged parts equal
//! a single-process bake byte for byte; wrong sets of parts are refused with the
//! output untouched; `--shard auto` reads Slurm's and Kubernetes' variables.

use crate::common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

/// The scheduler variables `--shard auto` reads, removed from every child so a
/// test run under Slurm or Kubernetes sees only what the test sets.
const SCHEDULER_VARS: [&str; 5] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_STEP",
    "JOB_COMPLETION_INDEX",
];

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = kiln();
    for v in SCHEDULER_VARS {
        c.env_remove(v);
    }
    c.args(args).envs(env.iter().copied()).output().expect("kiln runs")
}

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "kiln failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn shard(scene: &Path, out: &Path, spec: &str, args: &[&str]) -> Output {
    let (scene, out) = (scene.to_str().unwrap(), out.to_str().unwrap());
    let mut a = vec!["bake", "lightmap", scene, "--out", out, "--quiet", "--shard", spec];
    a.extend(args);
    run(&a, &[])
}

fn merge(parts: &[PathBuf], out: &Path) -> Output {
    let mut a: Vec<&str> = vec!["merge", "--quiet", "--out", out.to_str().unwrap()];
    a.extend(parts.iter().map(|p| p.to_str().unwrap()));
    run(&a, &[])
}

/// Every file of a bake directory; bake.json as JSON without what a bake
/// measures (seconds per stage and the rays per second they give).
fn bake_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let mut bytes = std::fs::read(e.path()).unwrap();
        if name == "bake.json" {
            let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            let o = v.as_object_mut().unwrap();
            assert!(o.remove("timings_s").is_some());
            assert!(o["stats"].as_object_mut().unwrap().remove("mrays_per_s").is_some());
            bytes = serde_json::to_vec_pretty(&v).unwrap();
        }
        files.insert(name, bytes);
    }
    files
}

fn assert_same_bake(single: &Path, merged: &Path, what: &str) {
    let (a, b) = (bake_files(single), bake_files(merged));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: files"
    );
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{what}: {name} differs from the single-process bake");
    }
}

#[test]
fn merged_shards_equal_a_single_bake_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    // The demo room without TEXCOORD_1: every chart generated.
    let generated = write_scene(&kiln_fixtures::demo_room(), dir.path(), "generated.gltf");
    let fixed = [
        "--resolution",
        "96",
        "--samples",
        "16",
        "--directional",
        "sh",
        "--encoding",
        "exr,rgbm,ktx2",
    ];
    let adaptive = [
        "--resolution",
        "96",
        "--samples",
        "64",
        "--target-error",
        "0.05",
        "--min-samples",
        "8",
    ];
    let path = [
        "--resolution",
        "64",
        "--samples",
        "16",
        "--estimator",
        "path",
        "--atlas-picture",
    ];
    let path_adaptive = [
        "--resolution",
        "64",
        "--samples",
        "32",
        "--estimator",
        "path",
        "--target-error",
        "0.08",
        "--min-samples",
        "8",
    ];
    let mask = [
        "--resolution",
        "64",
        "--samples",
        "16",
        "--light-mode",
        "sun=mixed",
        "--mixed",
        "shadowmask",
    ];
    let cases: [(&str, &Path, &[&str]); 5] = [
        ("demo, cache, fixed, sh", &demo, &fixed),
        ("demo, mixed sun, shadow mask", &demo, &mask),
        ("demo, cache, adaptive", &demo, &adaptive),
        ("generated, path, fixed", &generated, &path),
        ("generated, path, adaptive", &generated, &path_adaptive),
    ];
    for (k, (what, scene, args)) in cases.into_iter().enumerate() {
        let single = dir.path().join(format!("single-{k}"));
        bake_ok(scene, &single, args);
        for n in [1u32, 2, 3, 7] {
            // Separate processes, last shard first, on 1 or 2 threads.
            let parts: Vec<PathBuf> = (0..n).map(|i| dir.path().join(format!("part-{k}-{n}-{i}"))).collect();
            for i in (0..n).rev() {
                let mut a = args.to_vec();
                a.extend(["--threads", if i % 2 == 0 { "1" } else { "2" }]);
                ok(shard(scene, &parts[i as usize], &format!("{i}/{n}"), &a));
            }
            // Given to the merge in another order.
            let mut given = parts.clone();
            given.rotate_left(n as usize / 2);
            let merged = dir.path().join(format!("merged-{k}-{n}"));
            ok(merge(&given, &merged));
            assert_same_bake(&single, &merged, &format!("{what}, {n} shards"));
        }
        // Re-running a shard writes the same bytes.
        let again = dir.path().join(format!("again-{k}"));
        ok(shard(scene, &again, "1/3", args));
        for f in ["texels.bin", "part.json"] {
            let a = std::fs::read(again.join(f)).unwrap();
            let b = std::fs::read(dir.path().join(format!("part-{k}-3-1")).join(f)).unwrap();
            assert!(a == b, "{what}: a rerun shard's {f} differs");
        }
    }
    // A merged bake is a bake: `kiln check` passes it, and says what a part is.
    let merged = dir.path().join("merged-0-3");
    let o = run(&["check", merged.to_str().unwrap()], &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let o = run(&["check", dir.path().join("part-0-3-1").to_str().unwrap()], &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.code() == Some(2) && err.contains("join all the parts with `kiln merge`"),
        "{err}"
    );
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

#[test]
fn wrong_sets_of_parts_are_refused_and_the_output_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo");
    for f in ["demo.gltf", "demo.bin"] {
        std::fs::copy(src.join(f), d.join(f)).unwrap();
    }
    let scene = d.join("demo.gltf");
    let part = |name: &str, spec: &str, extra: &[&str]| {
        let mut a = vec!["--resolution", "64"];
        a.extend(if extra.is_empty() {
            &["--samples", "8"][..]
        } else {
            extra
        });
        ok(shard(&scene, &d.join(name), spec, &a));
        d.join(name)
    };
    let (p0, p1) = (part("p0", "0/2", &[]), part("p1", "1/2", &[]));
    let samples = part("samples", "1/2", &["--samples", "16"]);
    let third = part("third", "2/3", &[]);
    // The output: an earlier merged bake and a file of the user's.
    let out = d.join("out");
    ok(merge(&[p0.clone(), p1.clone()], &out));
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let before = snapshot(&out);
    let refused = |parts: &[PathBuf], expect: &str, what: &str| {
        let o = merge(parts, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        assert!(err.contains(expect), "{what}: '{err}' does not say '{expect}'");
        assert!(snapshot(&out) == before, "{what}: the output changed");
    };
    refused(std::slice::from_ref(&p0), "missing shard(s) 1/2", "missing shard");
    refused(&[p0.clone(), p0.clone(), p1.clone()], "given twice", "duplicate shard");
    refused(&[p0.clone(), samples.clone()], "other settings", "different --samples");
    refused(&[p0.clone(), samples], "--samples", "the differing flag is named");
    refused(
        &[p0.clone(), p1.clone(), third],
        "another split",
        "a shard of another split",
    );
    refused(
        &[p0.clone(), out.clone()],
        "finished bake, not a shard's part",
        "a bake given as a part",
    );
    // A part whose texels changed after it was written.
    let damaged = d.join("damaged");
    std::fs::create_dir(&damaged).unwrap();
    for f in ["part.json", "texels.bin"] {
        std::fs::copy(p1.join(f), damaged.join(f)).unwrap();
    }
    let mut bytes = std::fs::read(damaged.join("texels.bin")).unwrap();
    bytes[100] ^= 1;
    std::fs::write(damaged.join("texels.bin"), bytes).unwrap();
    refused(&[p0.clone(), damaged], "BLAKE3 differs", "damaged texels");
    // A part.json whose counts overflow any file size.
    let huge = d.join("huge");
    std::fs::create_dir(&huge).unwrap();
    std::fs::copy(p1.join("texels.bin"), huge.join("texels.bin")).unwrap();
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(p1.join("part.json")).unwrap()).unwrap();
    m["texels"] = serde_json::json!(u64::MAX);
    m["covered_texels"] = serde_json::json!(u64::MAX);
    std::fs::write(huge.join("part.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    refused(&[p0.clone(), huge], "cannot be a part", "overflowing counts");
    // The scene edited after the shards ran (one more node name character).
    let text = std::fs::read_to_string(&scene).unwrap();
    let edited = text.replacen("\"name\"", " \"name\"", 1);
    assert_ne!(text, edited);
    std::fs::write(&scene, edited).unwrap();
    refused(
        &[p0.clone(), p1.clone()],
        "another version of the scene",
        "edited scene",
    );
    // A part of the edited scene beside one of the original.
    let p1e = part("p1e", "1/2", &[]);
    refused(&[p0, p1e], "other inputs", "parts of two versions of the scene");
}

#[test]
fn shard_auto_reads_slurm_and_kubernetes_variables() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    let args = |out: &Path| -> Vec<String> {
        [
            "bake",
            "lightmap",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--resolution",
            "64",
            "--samples",
            "8",
        ]
        .map(String::from)
        .to_vec()
    };
    let auto = |out: &Path, extra: &[&str], env: &[(&str, &str)]| {
        let mut a = args(out);
        a.extend(
            ["--shard", "auto"]
                .into_iter()
                .chain(extra.iter().copied())
                .map(String::from),
        );
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        run(&a, env)
    };
    // `sbatch --array=3-5:2`: tasks 3 and 5, shards 0/2 and 1/2.
    let slurm = |id: &'static str| {
        [
            ("SLURM_ARRAY_TASK_ID", id),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
            ("SLURM_ARRAY_TASK_MIN", "3"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ]
    };
    let o = ok(auto(&d.join("s5"), &[], &slurm("5")));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("shard 1/2") && said.contains("Slurm array task 5 of 2"),
        "{said}"
    );
    ok(auto(&d.join("s3"), &[], &slurm("3")));
    // A Kubernetes Indexed Job's pod 0 of --shards 2, merged with Slurm's 1/2.
    ok(auto(
        &d.join("k0"),
        &["--shards", "2"],
        &[("JOB_COMPLETION_INDEX", "0")],
    ));
    let single = d.join("single");
    let a = args(&single);
    ok(run(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>(), &[]));
    ok(merge(&[d.join("k0"), d.join("s5")], &d.join("merged")));
    assert_same_bake(&single, &d.join("merged"), "Kubernetes 0/2 + Slurm 1/2");
    assert_eq!(
        snapshot(&d.join("s3")).get("texels.bin"),
        snapshot(&d.join("k0")).get("texels.bin")
    );
    // What cannot name a shard is an error naming the variable.
    let fails = |extra: &[&str], env: &[(&str, &str)], expect: &str| {
        let o = auto(&d.join("bad"), extra, env);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(expect), "'{err}' does not say '{expect}'");
        assert!(!d.join("bad").exists());
    };
    fails(&[], &[], "neither SLURM_ARRAY_TASK_ID");
    fails(&[], &[("JOB_COMPLETION_INDEX", "1")], "needs --shards N");
    fails(&["--shards", "2"], &[("JOB_COMPLETION_INDEX", "2")], "below the count");
    fails(
        &[],
        &[
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
            ("SLURM_ARRAY_TASK_MIN", "3"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ],
        "not in the array",
    );
    fails(&["--shards", "3"], &slurm("3"), "SLURM_ARRAY_TASK_COUNT=2");
    fails(&[], &[("SLURM_ARRAY_TASK_ID", "x")], "not a whole number");
}

#[test]
fn normal_map_shards_merge_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let high = write_scene(&sphere_scene(1.0, 96, 48), d, "high.gltf");
    let low = write_scene(&sphere_scene(1.0, 12, 6), d, "low.glb");
    let maps = d.join("maps");
    let at = |f: &str| maps.join(f).to_str().unwrap().to_string();
    let flags = |out: &str| -> Vec<String> {
        let mut f: Vec<String> = [
            "bake",
            "normal",
            "--quiet",
            "--high",
            high.to_str().unwrap(),
            "--low",
            low.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec();
        f.extend(["--out".into(), out.to_string()]);
        f.extend(
            [
                "--resolution",
                "64",
                "--samples",
                "4",
                "--ao-samples",
                "4",
                "--write-mesh",
            ]
            .map(String::from),
        );
        f.extend([
            "--height-out".into(),
            at("disp.exr"),
            "--ao-out".into(),
            at("ao.png"),
            "--miss-mask".into(),
            at("miss.png"),
        ]);
        f
    };
    let kiln_ok = |args: &[String]| ok(run(&args.iter().map(String::as_str).collect::<Vec<_>>(), &[]));
    std::fs::create_dir(&maps).unwrap();
    kiln_ok(&flags(&at("n.png")));
    let single = d.join("single");
    std::fs::rename(&maps, &single).unwrap();
    let expect = snapshot(&single);
    assert_eq!(
        expect.len(),
        7,
        "map, manifest, three extra maps, glTF and bin: {:?}",
        expect.keys()
    );
    for n in [2u32, 3] {
        let parts: Vec<PathBuf> = (0..n).map(|i| d.join(format!("npart-{n}-{i}"))).collect();
        for i in (0..n).rev() {
            let mut a = flags(parts[i as usize].to_str().unwrap());
            a.extend(["--shard".into(), format!("{i}/{n}")]);
            kiln_ok(&a);
        }
        std::fs::create_dir(&maps).unwrap();
        ok(merge(&parts, &maps.join("n.png")));
        let got = snapshot(&maps);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            expect.keys().collect::<Vec<_>>(),
            "{n} shards: files"
        );
        for (f, bytes) in &expect {
            assert!(got[f] == *bytes, "{n} shards: {f} differs from the single-process bake");
        }
        std::fs::remove_dir_all(&maps).unwrap();
    }
    // A light-map part is not a normal-map part, and a height map has no shards.
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
    ok(shard(
        &scene,
        &d.join("lm"),
        "1/2",
        &["--resolution", "32", "--samples", "4"],
    ));
    let o = merge(&[d.join("npart-2-0"), d.join("lm")], &d.join("mixed.png"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.code() == Some(1) && err.contains("a light-map bake's part, not a normal-map bake's"),
        "{err}"
    );
    let o = run(
        &[
            "bake",
            "normal",
            "--height",
            high.to_str().unwrap(),
            "--out",
            d.join("h.png").to_str().unwrap(),
            "--shard",
            "0/2",
        ],
        &[],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(1) && err.contains("high → low bakes"), "{err}");
}
