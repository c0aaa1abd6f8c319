//! The fuzz regression run: every input `kiln-fuzz` (tools/fuzz) found that made
//! `kiln` panic inside a dependency or run away with memory, saved under
//! tests/fuzz-corpus/<case>/ (the files, `ENTRY` naming the input, `EXPECT` a
//! piece of what `kiln` must now say), run through the command that read it:
//! `kiln unwrap` for scenes (the import and layout stages), `kiln bake lightmap`
//! for `bake-*` (the whole pipeline), `kiln bake normal --high --low` for
//! `normal-*`, `kiln bake normal --height` for `height-*`, `kiln bake lightmap
//! --sky-map` for `sky-*`, each with kiln-fuzz's settings for its target. Each
//! must end within 30 s (or the `LIMIT_S` a case saved as a hang gives: the
//! fuzzer's 2 s bound) with exit 0 or 1, no panic or abort report, and the
//! expected words.

use crate::common::*;
use std::path::Path;
use std::time::{Duration, Instant};

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn saved_fuzz_inputs_fail_cleanly() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz-corpus");
    let mut cases: Vec<_> = std::fs::read_dir(&corpus)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    cases.sort();
    assert!(cases.len() >= 8, "the corpus is missing: {}", corpus.display());
    for case in cases {
        let name = case.file_name().unwrap().to_string_lossy().into_owned();
        let d = tempfile::tempdir().unwrap();
        copy_dir(&case, d.path());
        let entry = std::fs::read_to_string(case.join("ENTRY")).unwrap();
        let expect = std::fs::read_to_string(case.join("EXPECT")).unwrap();
        let limit = std::fs::read_to_string(case.join("LIMIT_S"))
            .ok()
            .map_or(30.0, |s| s.trim().parse::<f64>().expect("LIMIT_S is seconds"));
        let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf");
        let args: Vec<String> = if name.starts_with("height-") {
            ["bake", "normal", "--height", entry.trim(), "--out", "out.gltf"]
                .map(String::from)
                .to_vec()
        } else if name.starts_with("sky-") {
            let demo = demo.to_string_lossy().into_owned();
            [
                "bake",
                "lightmap",
                &demo,
                "--sky-map",
                entry.trim(),
                "--out",
                "out.gltf",
                "--samples",
                "1",
            ]
            .map(String::from)
            .to_vec()
        } else if name.starts_with("normal-") {
            // The scene as its own high- and low-poly, as kiln-fuzz's `normal` ran it.
            let e = entry.trim();
            [
                "bake",
                "normal",
                "--high",
                e,
                "--low",
                e,
                "--out",
                "out.png",
                "--resolution",
                "32",
                "--samples",
                "1",
                "--padding",
                "2",
                "--height-out",
                "height.exr",
                "--ao-out",
                "ao.png",
                "--ao-samples",
                "2",
            ]
            .map(String::from)
            .to_vec()
        } else if name.starts_with("bake-") {
            // The whole light-map pipeline, as kiln-fuzz's `bake` target ran it.
            [
                "bake",
                "lightmap",
                entry.trim(),
                "--out",
                "out",
                "--resolution",
                "16",
                "--samples",
                "2",
                "--bounces",
                "1",
            ]
            .map(String::from)
            .to_vec()
        } else {
            ["unwrap", entry.trim(), "--out", "out.gltf"].map(String::from).to_vec()
        };
        let mut child = kiln()
            .current_dir(d.path())
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if t0.elapsed() > Duration::from_secs_f64(limit) {
                child.kill().unwrap();
                panic!("{name}: still running after {limit} s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = child.wait_with_output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let code = o.status.code();
        assert!(matches!(code, Some(0 | 1)), "{name}: exit {code:?}: {text}");
        assert!(
            !text.contains("panicked"),
            "{name}: a panic report reached the user: {text}"
        );
        assert!(
            text.contains(expect.trim()),
            "{name}: output lacks {:?}: {text}",
            expect.trim()
        );
        if code == Some(1) {
            assert!(
                ["out.gltf", "out", "out.png"]
                    .iter()
                    .all(|o| !d.path().join(o).exists()),
                "{name}: failed but wrote its output"
            );
        }
    }
}
