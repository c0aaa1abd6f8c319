//! The README documents every command's flags, and the CLI maps library setting
//! errors back to those flags: one source of truth checked against the other.
//! `kiln <command> --help` (clap, from the flag structs) is compared with the
//! README's usage blocks and its `bake lightmap` flag table, so a flag added,
//! renamed or removed on one side fails here until the other follows.

use crate::common::*;
use std::collections::BTreeSet;

const COMMANDS: [&str; 6] = ["bake lightmap", "bake normal", "unwrap", "check", "preview", "merge"];

fn readme() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).expect("README.md")
}

/// Long flags of a command, as its --help lists them (the first long flag of each
/// option line; --help and --version left out).
fn help_flags(command: &str) -> BTreeSet<String> {
    let o = kiln().args(command.split(' ')).arg("--help").output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    text.lines()
        .filter_map(|l| {
            let t = l.trim_start();
            // "-q, --quiet": skip a short flag before the long one.
            let t = match t.as_bytes() {
                [b'-', c, b',', b' ', ..] if c.is_ascii_alphabetic() => &t[4..],
                _ => t,
            };
            let flag: String = t
                .strip_prefix("--")?
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            (!flag.is_empty() && l.starts_with("  ")).then(|| format!("--{flag}"))
        })
        .filter(|f| f != "--help" && f != "--version")
        .collect()
}

/// `--flags` in a piece of text.
fn flags_in(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let b = text.as_bytes();
    let mut i = 0;
    while let Some(k) = text[i..].find("--") {
        let s = i + k + 2;
        let e = s + text[s..]
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or(text.len() - s);
        if e > s && b[s].is_ascii_lowercase() {
            out.insert(format!("--{}", &text[s..e]));
        }
        i = e.max(s);
    }
    out
}

/// Flags of `command` in the README's usage blocks: lines in code fences that
/// begin `kiln <command>`, with their indented continuation lines.
fn readme_usage_flags(readme: &str, command: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let (mut in_fence, mut current) = (false, false);
    for line in readme.lines() {
        if line.starts_with("```") {
            in_fence = !in_fence;
            current = false;
            continue;
        }
        if !in_fence {
            continue;
        }
        if let Some(rest) = line.strip_prefix("kiln ") {
            current = rest.starts_with(command) && rest[command.len()..].starts_with(' ');
        } else if !line.starts_with(' ') {
            current = false;
        }
        if current {
            out.extend(flags_in(line));
        }
    }
    out
}

#[test]
fn readme_usage_blocks_list_exactly_the_flags_of_every_command() {
    let readme = readme();
    for command in COMMANDS {
        let (help, doc) = (help_flags(command), readme_usage_flags(&readme, command));
        assert!(!help.is_empty(), "{command}: no flags parsed from --help");
        let missing: Vec<_> = help.difference(&doc).collect();
        let stale: Vec<_> = doc.difference(&help).collect();
        assert!(
            missing.is_empty() && stale.is_empty(),
            "kiln {command}: README lacks {missing:?}, README has flags the CLI does not: {stale:?}"
        );
    }
}

#[test]
fn readme_flag_table_of_bake_lightmap_matches_its_help() {
    let readme = readme();
    let section = readme
        .split("## `kiln bake lightmap`")
        .nth(1)
        .expect("bake lightmap section");
    let table: BTreeSet<String> = section
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with("| `--"))
        .filter_map(|l| flags_in(l.split('|').nth(1)?).into_iter().next())
        .collect();
    assert_eq!(table, help_flags("bake lightmap"), "README's bake lightmap table");
}

#[test]
fn out_of_range_settings_are_reported_with_their_flag() {
    // The library names settings fields; the CLI must say which flag to change.
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.gltf");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/demo/demo.gltf"),
        &scene,
    )
    .unwrap();
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/demo/demo.bin"),
        d.path().join("demo.bin"),
    )
    .unwrap();
    let out = d.path().join("o");
    let (s, o) = (scene.to_str().unwrap(), out.to_str().unwrap());
    for (args, flag) in [
        (
            vec!["bake", "lightmap", s, "--out", o, "--resolution", "0"],
            "--resolution",
        ),
        (vec!["bake", "lightmap", s, "--out", o, "--samples", "0"], "--samples"),
        (vec!["bake", "lightmap", s, "--out", o, "--bounces", "65"], "--bounces"),
        (
            vec!["bake", "lightmap", s, "--out", o, "--texel-density=-1"],
            "--texel-density",
        ),
        (
            vec!["bake", "lightmap", s, "--out", o, "--target-error", "0"],
            "--target-error",
        ),
        (vec!["bake", "lightmap", s, "--out", o, "--only", "nobody"], "--only"),
        (vec!["unwrap", s, "--out", o, "--resolution", "99999"], "--resolution"),
    ] {
        let r = kiln().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} accepted");
        assert!(
            err.contains(&format!("invalid setting: {flag} ")),
            "{args:?}: stderr does not name {flag}: {err}"
        );
        assert!(!out.exists());
    }
    let png = d.path().join("h.png");
    image::GrayImage::new(4, 4).save(&png).unwrap();
    let n = d.path().join("n.png");
    for (extra, flag) in [
        (["--size", "0"], "--size"),
        (["--height-scale", "inf"], "--height-scale"),
    ] {
        let r = kiln()
            .args([
                "bake",
                "normal",
                "--height",
                png.to_str().unwrap(),
                "--out",
                n.to_str().unwrap(),
            ])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(&format!("invalid setting: {flag} ")), "{extra:?}: {err}");
        assert!(!n.exists());
    }
}
