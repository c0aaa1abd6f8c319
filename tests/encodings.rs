//! `--encoding rgbm,ktx2`: compact copies beside the EXR, listed in bake.json
//! and the glTF's root extras, decoded by `kiln check` and held to their
//! documented bounds (docs/CONVENTIONS.md, "Compact encodings").

use crate::common::*;
use kiln_bake::io::compact;
use serde_json::Value;
use std::path::Path;

fn demo() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/demo/demo.gltf")
}

fn json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn compact_copies_decode_within_their_bounds_and_check_holds_them_to_it() {
    let d = tempfile::tempdir().unwrap();
    let (plain, enc) = (d.path().join("plain"), d.path().join("enc"));
    let args = ["--resolution", "64", "--samples", "8"];
    bake_ok(&demo(), &plain, &args);
    bake_ok(&demo(), &enc, &[&args[..], &["--encoding", "rgbm,ktx2,exr"]].concat());
    // Without --encoding nothing changes: no new files, no settings key.
    let m = json(&plain.join("bake.json"));
    assert!(m["settings"].get("encodings").is_none());
    assert!(!plain.join("lightmap-0.rgbm.png").exists() && !plain.join("lightmap-0.ktx2").exists());
    // The EXR is the same bytes either way; the copies are listed.
    assert_eq!(
        std::fs::read(plain.join("lightmap-0.exr")).unwrap(),
        std::fs::read(enc.join("lightmap-0.exr")).unwrap()
    );
    let m = json(&enc.join("bake.json"));
    assert_eq!(m["settings"]["encodings"], serde_json::json!(["rgbm", "ktx2"]));
    let listed = &m["atlases"][0]["encoded"];
    let g = json(&enc.join("demo.gltf"));
    assert_eq!(&g["extras"]["kiln_lightmaps"]["atlases"][0]["encoded"], listed);
    let range = listed[0]["range"].as_f64().unwrap() as f32;
    assert_eq!(listed[0]["uri"], "lightmap-0.rgbm.png");
    assert_eq!(listed[1]["uri"], "lightmap-0.ktx2");
    // Decode both against the EXR, texel by texel.
    let (w, h, exr) = kiln_scene::io::read_exr_rgba(&enc.join("lightmap-0.exr")).unwrap();
    let max = exr.iter().flat_map(|t| [t[0], t[1], t[2]]).fold(0.0f32, f32::max);
    assert!(
        range >= max && range < 2.0 * max.max(0.5),
        "range {range} covers max {max}, a power of two"
    );
    let (rw, rh, rgbm) = compact::read_rgbm_png(&std::fs::read(enc.join("lightmap-0.rgbm.png")).unwrap()).unwrap();
    let (kw, kh, ktx) = compact::read_ktx2_rgba16f(&std::fs::read(enc.join("lightmap-0.ktx2")).unwrap()).unwrap();
    assert_eq!((rw as usize, rh as usize, kw as usize, kh as usize), (w, h, w, h));
    for i in 0..w * h {
        let d = compact::rgbm_decode(rgbm[i], range);
        for k in 0..3 {
            let t = exr[i][k];
            assert!(
                (d[k] - t).abs() <= compact::rgbm_bound(rgbm[i], range),
                "rgbm texel {i}: {} vs {t}",
                d[k]
            );
            assert!((ktx[i][k] - t).abs() <= compact::half_bound(t), "ktx2 texel {i}");
        }
        assert_eq!(ktx[i][3], exr[i][3], "ktx2 keeps validity in A");
    }
    let o = kiln().arg("check").arg(&enc).output().unwrap();
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{report}");
    assert!(
        report.contains("encodings") && report.contains("rgbm: largest error"),
        "{report}"
    );

    // A copy that no longer matches its EXR (a texel brightened by 10 %, its
    // hash in bake.json updated so only the decoding can tell) fails the check.
    let p = enc.join("lightmap-0.rgbm.png");
    let mut px = rgbm.clone();
    let bright = (0..px.len())
        .max_by_key(|&i| px[i][3] as u32 * px[i][0] as u32)
        .unwrap();
    px[bright][3] = (px[bright][3] as f32 * 1.1).min(255.0) as u8;
    let bytes = image_rgba_png(rw, rh, &px);
    std::fs::write(&p, &bytes).unwrap();
    let mut m = json(&enc.join("bake.json"));
    m["file_hashes"]["lightmap-0.rgbm.png"] = Value::String(kiln_bake::io::manifest::hash_bytes(&bytes));
    std::fs::write(enc.join("bake.json"), serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let o = kiln().arg("check").arg(&enc).output().unwrap();
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{report}");
    assert!(
        report
            .lines()
            .any(|l| l.contains("lightmap-0.rgbm.png") && l.contains("more than the rgbm bound")),
        "{report}"
    );
}

fn image_rgba_png(w: u32, h: u32, px: &[[u8; 4]]) -> Vec<u8> {
    let img = image::RgbaImage::from_raw(w, h, px.iter().flatten().copied().collect()).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}
