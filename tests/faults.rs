//! Faults: two bakes into one `--out`, and bakes interrupted by SIGTERM at
//! many moments. The directory is always the earlier complete bake or the new
//! complete one (`kiln check` passes on it), never mixed.

use crate::common::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

fn demo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf")
}

/// `kiln bake lightmap` of the demo into `out` at 128², 64 spp, seed `seed`.
fn demo_bake(out: &Path, seed: &str) -> std::process::Command {
    let mut c = kiln();
    c.args(["bake", "lightmap"]).arg(demo()).arg("--out").arg(out).args([
        "--resolution",
        "128",
        "--samples",
        "64",
        "--seed",
        seed,
        "--quiet",
        "--force",
    ]);
    c
}

fn spawn_bake(out: &Path, seed: &str) -> Child {
    demo_bake(out, seed)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Every file in `dir` with its bytes, sorted; bake.json by its record of the
/// other files' hashes (its timings differ from run to run).
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let bytes = std::fs::read(e.path()).unwrap();
            if name == "bake.json" {
                let m: serde_json::Value = serde_json::from_slice(&bytes).unwrap_or_default();
                (name, m["file_hashes"].to_string().into_bytes())
            } else {
                (name, bytes)
            }
        })
        .collect();
    v.sort();
    v
}

fn check_passes(out: &Path) {
    let o = kiln().arg("check").arg(out).output().unwrap();
    assert!(o.status.success(), "kiln check: {}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn a_second_bake_into_the_same_out_stops_clearly() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let mut first = spawn_bake(&out, "0");
    let lock = d.path().join(".out.kiln-lock");
    let t0 = Instant::now();
    while !lock.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the first bake never took the lock"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let second = kiln()
        .args(["bake", "lightmap"])
        .arg(demo())
        .arg("--out")
        .arg(&out)
        .args(["--resolution", "64", "--samples", "4", "--quiet"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("another kiln (pid {}) is writing here", first.id())),
        "{err}"
    );
    assert!(first.wait().unwrap().success());
    check_passes(&out);
    assert!(!lock.exists(), "the lock is released");
}

#[test]
fn sigterm_at_any_moment_leaves_the_earlier_bake_or_the_new_one() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    assert!(spawn_bake(&out, "0").wait().unwrap().success());
    let before = snapshot(&out);
    // A clean run of the new bake takes about this long; kill at moments across it.
    let t0 = Instant::now();
    assert!(spawn_bake(&d.path().join("timing"), "1").wait().unwrap().success());
    let full = t0.elapsed();
    let mut outcomes = (0, 0);
    for k in 0..12 {
        let at = full.mul_f64(k as f64 / 10.0);
        let mut child = spawn_bake(&out, "1");
        std::thread::sleep(at);
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
        let _ = child.wait();
        let now = snapshot(&out);
        if now == before {
            outcomes.0 += 1;
        } else {
            // Not the earlier bake: then it is the whole new one.
            check_passes(&out);
            outcomes.1 += 1;
            // Put the earlier bake back for the next moment.
            assert!(spawn_bake(&out, "0").wait().unwrap().success());
            assert!(snapshot(&out) == before, "bakes are deterministic");
        }
    }
    eprintln!(
        "killed at 12 moments: {} left the earlier bake, {} the new one",
        outcomes.0, outcomes.1
    );
    assert!(outcomes.0 > 0, "no kill landed before the swap");
    // No lock or temporary directory is left to block or litter the next run.
    assert!(spawn_bake(&out, "1").wait().unwrap().success());
    let litter: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("kiln-tmp") || n.contains("kiln-lock"))
        .collect();
    assert!(litter.is_empty(), "{litter:?}");
}

#[test]
fn sigterm_in_the_middle_of_the_swap_waits_for_it() {
    // The swap of an existing directory moves file after file; a pause after
    // each (a test hook) opens the window, and SIGTERM is sent inside it. The
    // signal waits until the swap is done, so the directory is the whole new
    // bake. Without the deferral it would hold some new files and no bake.json.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    assert!(spawn_bake(&out, "0").wait().unwrap().success());
    let mut child = demo_bake(&out, "1")
        .env("KILN_FAULT_SWAP_PAUSE_MS", "400")
        .spawn()
        .unwrap();
    // The swap has begun when the old bake.json is gone (it is removed first).
    let t0 = Instant::now();
    while out.join("bake.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the swap never began");
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    assert!(!status.success(), "the signal still ends the process, after the swap");
    check_passes(&out);
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("bake.json")).unwrap()).unwrap();
    assert_eq!(m["settings"]["seed"], 1, "the directory is the new bake");
}

#[test]
fn files_that_change_during_a_bake_are_recorded_as_they_were_read() {
    // The bake reads the scene (glTF and .bin) and the sky map once; they then
    // change on disk before the outputs are written. bake.json must record the
    // BLAKE3 of the bytes the bake used, so `kiln check` sees the change and an
    // incremental rebake does not skip it. (Before the fix the hashes were taken
    // at write time, of the new bytes: the check passed on a stale bake.)
    let d = tempfile::tempdir().unwrap();
    let fixtures = demo().parent().unwrap().to_path_buf();
    let (gltf, bin, sky) = (
        d.path().join("demo.gltf"),
        d.path().join("demo.bin"),
        d.path().join("sky.exr"),
    );
    std::fs::copy(fixtures.join("demo.gltf"), &gltf).unwrap();
    std::fs::copy(fixtures.join("demo.bin"), &bin).unwrap();
    kiln_bake::io::image::write_exr(&sky, 4, 2, &[[0.5, 0.6, 0.7, 1.0]; 8]).unwrap();
    let read = |p: &Path| std::fs::read(p).unwrap();
    let before: Vec<String> = [&gltf, &bin, &sky]
        .iter()
        .map(|p| kiln_bake::io::manifest::hash_bytes(&read(p)))
        .collect();

    let scene = kiln_scene::load(&gltf).unwrap();
    let settings = kiln_bake::LightmapSettings {
        resolution: 32,
        samples: 4,
        sky_map: Some(sky.clone()),
        ..Default::default()
    };
    let bake = kiln_bake::bake_lightmap(&scene, &settings, &kiln_bake::NoProgress).unwrap();
    // Mid-bake edits: the glTF gains trailing whitespace, one byte of the
    // buffer flips, the sky is rewritten brighter.
    let mut g = read(&gltf);
    g.extend(b"\n\n");
    std::fs::write(&gltf, g).unwrap();
    let mut b = read(&bin);
    b[100] ^= 0x40;
    std::fs::write(&bin, b).unwrap();
    kiln_bake::io::image::write_exr(&sky, 4, 2, &[[5.0, 6.0, 7.0, 1.0]; 8]).unwrap();

    let out = d.path().join("out");
    kiln_bake::lightmap::output::write(&scene, &bake, &out).unwrap();
    let m: serde_json::Value = serde_json::from_slice(&read(&out.join("bake.json"))).unwrap();
    let recorded: Vec<&str> = m["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["blake3"].as_str().unwrap())
        .collect();
    assert_eq!(recorded, before, "bake.json records the inputs as the bake read them");

    let o = kiln().arg("check").arg(&out).output().unwrap();
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "kiln check must fail on a stale bake: {report}");
    for name in ["demo.gltf", "demo.bin", "sky.exr"] {
        assert!(
            report
                .lines()
                .any(|l| l.contains(name) && l.contains("changed since the bake")),
            "{name} not reported as changed: {report}"
        );
    }
}

/// Every entry of `dir` (names only, sorted): temporaries and locks show here.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A copy of the demo scene in `d`, and the BLAKE3 of its two files.
fn demo_copy(d: &Path) -> (PathBuf, Vec<String>) {
    let fixtures = demo().parent().unwrap().to_path_buf();
    for f in ["demo.gltf", "demo.bin"] {
        std::fs::copy(fixtures.join(f), d.join(f)).unwrap();
    }
    (d.join("demo.gltf"), input_hashes(d))
}

fn input_hashes(d: &Path) -> Vec<String> {
    ["demo.gltf", "demo.bin"]
        .iter()
        .map(|f| kiln_bake::io::manifest::hash_bytes(&std::fs::read(d.join(f)).unwrap()))
        .collect()
}

#[test]
fn a_full_disk_at_any_byte_is_a_clear_error_and_changes_nothing() {
    // KILN_FAULT_WRITE_BUDGET lets the process write N output bytes, then fails
    // every write with ENOSPC, as a full disk does. At each budget (nothing,
    // one byte, a few KB, most of the bake) the command fails naming the output
    // and the cause, the earlier output is byte for byte as it was, no temporary
    // or lock is left beside it, and the inputs are untouched.
    let d = tempfile::tempdir().unwrap();
    let (scene, inputs) = demo_copy(d.path());
    let out = d.path().join("out");
    let args = ["--resolution", "64", "--samples", "4", "--force"];
    let first = bake(&scene, &out, &args);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let before = snapshot(&out);
    let total: usize = before.iter().map(|(_, b)| b.len()).sum();
    let listing = entries(d.path());
    // The normal-map and unwrap writers (files beside each other, not a directory).
    let height = d.path().join("h.png");
    let grey: Vec<u8> = (0..32 * 32).map(|i| (i * 5 % 256) as u8).collect();
    std::fs::write(&height, kiln_bake::io::image::png_bytes(32, 32, 1, grey).unwrap()).unwrap();
    let normal = |budget: Option<usize>| {
        let mut c = kiln();
        c.args(["bake", "normal", "--height"])
            .arg(&height)
            .arg("--out")
            .arg(d.path().join("n.png"))
            .args(["--mips", "--force"]);
        if let Some(b) = budget {
            c.env("KILN_FAULT_WRITE_BUDGET", b.to_string());
        }
        c.output().unwrap()
    };
    let unwrap = |budget: Option<usize>| {
        let mut c = kiln();
        c.arg("unwrap").arg(&scene).arg("--out").arg(d.path().join("u.gltf"));
        if let Some(b) = budget {
            c.env("KILN_FAULT_WRITE_BUDGET", b.to_string());
        }
        c.output().unwrap()
    };
    assert!(normal(None).status.success());
    assert!(unwrap(None).status.success());
    let beside = |prefix: &str| -> Vec<(String, Vec<u8>)> {
        entries(d.path())
            .into_iter()
            .filter(|n| n.starts_with(prefix))
            .map(|n| (n.clone(), std::fs::read(d.path().join(&n)).unwrap()))
            .collect()
    };
    let size = |files: &[(String, Vec<u8>)]| files.iter().map(|(_, b)| b.len()).sum::<usize>();
    let (normal_before, unwrap_before) = (beside("n."), beside("u."));
    let listing = entries(d.path())
        .into_iter()
        .chain(listing)
        .collect::<std::collections::BTreeSet<_>>();
    // Budgets as fractions of each command's own output: none, one byte, a
    // half, nine tenths.
    for (num, den) in [(0, 1), (1, usize::MAX), (1, 2), (9, 10)] {
        let part = |n: usize| (n / den * num).max(if den == usize::MAX { 1 } else { 0 });
        let budget = part(total);
        // Seed 1: every file of the new bake differs from the old one.
        let o = kiln()
            .env("KILN_FAULT_WRITE_BUDGET", budget.to_string())
            .args(["bake", "lightmap"])
            .arg(&scene)
            .arg("--out")
            .arg(&out)
            .args([
                "--resolution",
                "64",
                "--samples",
                "4",
                "--seed",
                "1",
                "--quiet",
                "--force",
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "budget {budget}: the bake must fail");
        assert!(
            err.contains("No space left on device") && err.contains(&*out.to_string_lossy()),
            "budget {budget}: the error names the output and the cause: {err}"
        );
        assert_eq!(snapshot(&out), before, "budget {budget}: the earlier bake is untouched");
        for (what, before, o) in [
            ("n.", &normal_before, normal(Some(part(size(&normal_before))))),
            ("u.", &unwrap_before, unwrap(Some(part(size(&unwrap_before))))),
        ] {
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what}*, {num}/{den}: must fail");
            assert!(err.contains("No space left on device"), "{what}*, {num}/{den}: {err}");
            assert_eq!(&beside(what), before, "{what}*, {num}/{den}: earlier outputs untouched");
        }
        let now: std::collections::BTreeSet<String> = entries(d.path()).into_iter().collect();
        assert_eq!(now, listing, "budget {budget}: no temporary or lock left behind");
        assert_eq!(input_hashes(d.path()), inputs, "inputs untouched");
    }
}

/// A tmpfs of `size` mounted at `at` for the test's life (needs CAP_SYS_ADMIN:
/// root, as CI runs); None where mounting is not allowed.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.to_path_buf()))
    }

    fn remount(&self, opts: &str) {
        let s = std::process::Command::new("mount")
            .args(["-o", &format!("remount,{opts}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(s.success(), "remount {opts}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_real_full_or_read_only_file_system_is_a_clear_error_and_changes_nothing() {
    // The same promise on real file systems: a 400 KB tmpfs holds a 64² bake
    // of the demo (141 KB) but not a 256² one (689 KB); then, remounted read
    // only, it takes nothing at all. Where mounting is not permitted (not root)
    // the read-only half runs on a chmod 555 directory instead, and the full
    // disk is covered by the fault-injection test above.
    let d = tempfile::tempdir().unwrap();
    let (scene, inputs) = demo_copy(d.path());
    let fs = d.path().join("fs");
    let mounted = Tmpfs::mount(&fs, "400k");
    if mounted.is_none() {
        std::fs::create_dir_all(&fs).unwrap();
    }
    let out = fs.join("out");
    let first = bake(&scene, &out, &["--resolution", "64", "--samples", "4", "--force"]);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let before = snapshot(&out);
    let listing = entries(&fs);
    let attempt = |cause: &str| {
        let o = bake(
            &scene,
            &out,
            &["--resolution", "256", "--samples", "4", "--seed", "1", "--force"],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{cause}: the bake must fail");
        assert!(
            err.contains(cause) && err.contains(&*fs.to_string_lossy()),
            "{cause}: the error names the output and the cause: {err}"
        );
        assert_eq!(snapshot(&out), before, "{cause}: the earlier bake is untouched");
        assert_eq!(entries(&fs), listing, "{cause}: no temporary or lock left behind");
        assert_eq!(input_hashes(d.path()), inputs, "{cause}: inputs untouched");
    };
    match &mounted {
        Some(m) => {
            attempt("No space left on device");
            m.remount("ro");
            attempt("Read-only file system");
            m.remount("rw");
        }
        None if !is_root() => {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&fs, std::fs::Permissions::from_mode(0o555)).unwrap();
            attempt("Permission denied");
            std::fs::set_permissions(&fs, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        // Root without CAP_SYS_ADMIN (an unprivileged container): permission
        // bits do not stop root and nothing can be mounted, so only the
        // injected faults above can run here.
        None => eprintln!("faults: root without mount rights; real-file-system faults not exercised here"),
    }
}

fn is_root() -> bool {
    std::process::Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}
