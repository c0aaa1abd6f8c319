//! `kiln-fuzz`: mutation fuzzing of Kiln's input entry points on stable Rust.
//!
//! ```text
//! kiln-fuzz TARGET [--iterations N] [--seconds T] [--seed S] [--save DIR]
//! kiln-fuzz replay DIR                                        run saved inputs
//! ```
//!
//! Targets and what each input goes through, in-process:
//! - `gltf`: the demo's glTF JSON (structural and textual mutations) with its
//!   buffer (byte mutations), and as many again with values of the buffer's
//!   accessors changed in place, each within its accessor's layout (floats to
//!   NaN, infinities, extremes, scaled; indices to other indices of the same
//!   accessor: files that still load, see [`mutate_accessors`]) →
//!   `kiln_scene::load` → `kiln_bake::plan_layout`;
//! - `bake`: the same inputs →
//!   `kiln_bake::bake_lightmap` at 16², 2 paths and 1 bounce →
//!   `lightmap::output::write`; a bake that succeeds must hold only finite
//!   numbers (light maps, directional images, its error estimate), else it
//!   counts as a panic;
//! - `normal`: the `bake` target's inputs as both the high- and the low-poly of
//!   `kiln_bake::normal::mesh::bake_from_mesh` at 32², with displacement and
//!   ambient occlusion; a bake that succeeds must hold only finite numbers;
//! - `glb`: the demo packed as GLB, byte mutations → the same;
//! - `obj`: the Cornell box OBJ and its MTL (with texture maps added), textual mutations → the same;
//! - `height`: 8- and 16-bit PNG and EXR height maps → `normal::encode::load_height`;
//! - `sky`: EXR and Radiance HDR environment maps → `kiln_scene::load_float_image`;
//! - `texture`: the demo with a base-colour texture whose PNG or JPEG bytes are
//!   mutated → `kiln_scene::load` (which decodes every texture);
//! - `check`: a real 32² bake of the demo, one of its files mutated (bake.json
//!   structurally or byte-wise, the atlas EXR and PNG, the output glTF and
//!   buffer) or deleted → `kiln_bake::lightmap::check::check`.
//!
//! Each input runs under `catch_unwind` with a quiet panic hook: a panic is
//! counted, its location printed once, and the input saved (with `--save`) as
//! `DIR/<target>-<n>/` holding the files the entry point read. Inputs slower
//! than 2 s twice in a row are counted as hangs. The summary also counts how
//! far the other inputs got: rejected on load, failed after it, or through. Mutations come from a seeded
//! splitmix64, so a run is reproducible. `replay` runs every saved input and
//! exits 1 if any still panics: the regression run `tests/fuzz.rs` drives
//! through `kiln`.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// splitmix64 (Steele, Lea, Flood 2014).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

const NUMBERS: &[&str] = &[
    "-1",
    "0",
    "1",
    "2",
    "3",
    "-0",
    "1e39",
    "-1e39",
    "nan",
    "inf",
    "4294967295",
    "4294967296",
    "2147483648",
    "65535",
    "1e-45",
    "99999999999",
    "0.5",
    "-2147483649",
    "18446744073709551615",
];

/// Byte-level mutations: bit flips, interesting bytes, deletions, duplications, truncation.
fn mutate_bytes(rng: &mut Rng, data: &mut Vec<u8>) {
    for _ in 0..1 + rng.below(4) {
        if data.is_empty() {
            data.push(0);
        }
        let i = rng.below(data.len());
        match rng.below(7) {
            0 => data[i] ^= 1 << rng.below(8),
            1 => data[i] = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, 0x01, 0xfe]),
            2 => {
                let n = 1 + rng.below(16.min(data.len() - i));
                data.drain(i..i + n);
            }
            3 => {
                let n = 1 + rng.below(64.min(data.len() - i));
                let chunk = data[i..i + n].to_vec();
                let at = rng.below(data.len());
                data.splice(at..at, chunk);
            }
            4 => data.truncate(i),
            5 => {
                let v = (rng.next() as u32).to_le_bytes();
                for (k, b) in v.iter().enumerate() {
                    if i + k < data.len() {
                        data[i + k] = *b;
                    }
                }
            }
            _ => {
                let v = *rng.pick(&[0u32, u32::MAX, 0x7fff_ffff, 0x8000_0000, 1 << 20, 1 << 30]);
                for (k, b) in v.to_le_bytes().iter().enumerate() {
                    if i + k < data.len() {
                        data[i + k] = *b;
                    }
                }
            }
        }
    }
}

/// One float changed: a special or extreme value, or the value scaled or nudged.
fn mutate_float(rng: &mut Rng, v: f32) -> f32 {
    match rng.below(4) {
        0 => *rng.pick(&[
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN_POSITIVE / 4.0,
        ]),
        1 => *rng.pick(&[0.0, -0.0, 1e30, -1e30, 1e-30, 1e6]),
        2 => v * *rng.pick(&[1e6f32, 1e-6, -1.0, 1e20]),
        _ => v + *rng.pick(&[1e-7f32, -1e-7, 1e-3, 0.5]),
    }
}

/// Where one accessor's elements lie in buffer 0: byte offset of the first,
/// stride, count, components, component type.
struct Span {
    start: usize,
    stride: usize,
    count: usize,
    components: usize,
    /// Bytes per component.
    size: usize,
    kind: u64,
}

/// The accessors of a glTF document that read buffer 0 through a buffer view
/// (sparse ones aside), with their layout.
fn spans(json: &serde_json::Value) -> Vec<Span> {
    let views = json["bufferViews"].as_array().cloned().unwrap_or_default();
    let mut out = Vec::new();
    for a in json["accessors"].as_array().into_iter().flatten() {
        let Some(v) = a["bufferView"].as_u64().and_then(|v| views.get(v as usize)) else {
            continue;
        };
        if v["buffer"].as_u64().unwrap_or(0) != 0 || a.get("sparse").is_some() {
            continue;
        }
        let kind = a["componentType"].as_u64().unwrap_or(0);
        let size = match kind {
            5126 | 5125 => 4,
            5123 | 5122 => 2,
            _ => 1,
        };
        let components = match a["type"].as_str().unwrap_or("") {
            "VEC2" => 2,
            "VEC3" => 3,
            "VEC4" | "MAT2" => 4,
            "MAT3" => 9,
            "MAT4" => 16,
            _ => 1,
        };
        out.push(Span {
            start: (v["byteOffset"].as_u64().unwrap_or(0) + a["byteOffset"].as_u64().unwrap_or(0)) as usize,
            stride: v["byteStride"].as_u64().map_or(components * size, |s| s as usize),
            count: a["count"].as_u64().unwrap_or(0) as usize,
            components,
            size,
            kind,
        });
    }
    out
}

/// In-place mutations that keep a glTF file loadable: 1 to 8 values of its
/// accessors changed within their own layout. A float component (a position,
/// normal, uv, tangent, weight) takes [`mutate_float`]'s values; an index
/// takes another index of the same accessor (in range, so the file still
/// loads: degenerate triangles, vertices shared across the mesh). Words
/// mutated blindly as floats mostly hit index data, which then points outside
/// its vertices, so seven in eight such files failed to load.
fn mutate_accessors(rng: &mut Rng, json: &serde_json::Value, data: &mut [u8]) {
    let spans: Vec<Span> = spans(json).into_iter().filter(|s| s.count > 0).collect();
    if spans.is_empty() {
        return;
    }
    for _ in 0..1 + rng.below(8) {
        let s = rng.pick(&spans);
        let at = |e: usize, c: usize| s.start + e * s.stride + c * s.size;
        let (e, c) = (rng.below(s.count), rng.below(s.components));
        match s.kind {
            5126 => {
                let i = at(e, c);
                let Some(w) = data.get_mut(i..i + 4) else { continue };
                let v = mutate_float(rng, f32::from_le_bytes([w[0], w[1], w[2], w[3]]));
                w.copy_from_slice(&v.to_le_bytes());
            }
            5125 | 5123 | 5121 if s.components == 1 => {
                let (to, from) = (at(e, 0), at(rng.below(s.count), 0));
                if to.max(from) + s.size <= data.len() {
                    data.copy_within(from..from + s.size, to);
                }
            }
            _ => {}
        }
    }
}

/// Text mutations for line-based formats (OBJ, MTL): numbers swapped for
/// interesting ones, tokens and lines dropped or repeated.
fn mutate_text(rng: &mut Rng, text: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        lines.push(String::new());
    }
    for _ in 0..1 + rng.below(3) {
        let i = rng.below(lines.len());
        let mut words: Vec<String> = lines[i].split_whitespace().map(str::to_string).collect();
        match rng.below(6) {
            0 if !words.is_empty() => {
                let w = rng.below(words.len());
                words[w] = rng.pick(NUMBERS).to_string();
            }
            1 if words.len() > 1 => {
                let w = 1 + rng.below(words.len() - 1);
                words.truncate(w);
            }
            2 => {
                let l = lines[i].clone();
                lines.insert(rng.below(lines.len()), l);
                continue;
            }
            3 => {
                lines.remove(i);
                if lines.is_empty() {
                    lines.push(String::new());
                }
                continue;
            }
            4 if !words.is_empty() => {
                let w = rng.below(words.len());
                let extra = rng.pick(NUMBERS).to_string();
                words.insert(w, extra);
            }
            _ => {
                let mut b = lines[i].clone().into_bytes();
                mutate_bytes(rng, &mut b);
                lines[i] = String::from_utf8_lossy(&b).into_owned();
                continue;
            }
        }
        lines[i] = words.join(" ");
    }
    lines.join("\n") + "\n"
}

/// Structural JSON mutations: a random value replaced by an interesting one, or removed.
fn mutate_json(rng: &mut Rng, v: &mut serde_json::Value) {
    use serde_json::{Value, json};
    // Collect paths to every value, then change one.
    fn paths(v: &Value, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        out.push(at.clone());
        match v {
            Value::Object(m) => {
                for (k, c) in m {
                    at.push(k.clone());
                    paths(c, at, out);
                    at.pop();
                }
            }
            Value::Array(a) => {
                for (i, c) in a.iter().enumerate() {
                    at.push(format!("#{i}"));
                    paths(c, at, out);
                    at.pop();
                }
            }
            _ => {}
        }
    }
    let mut all = Vec::new();
    paths(v, &mut Vec::new(), &mut all);
    for _ in 0..1 + rng.below(3) {
        let path = rng.pick(&all).clone();
        let replacement = match rng.below(12) {
            0 => json!(-1),
            1 => json!(0),
            2 => json!(1_000_000_000u64),
            3 => json!(4294967295u64),
            4 => json!(""),
            5 => json!([]),
            6 => json!({}),
            7 => Value::Null,
            8 => json!(1e39),
            9 => json!(3),
            10 => json!(rng.below(40)),
            _ => json!("data:application/octet-stream;base64,AAAA"),
        };
        let remove = rng.below(4) == 0;
        let mut cur = &mut *v;
        for (k, key) in path.iter().enumerate() {
            let last = k + 1 == path.len();
            let next = match (key.strip_prefix('#'), &mut *cur) {
                (Some(i), Value::Array(a)) => {
                    let i: usize = i.parse().unwrap_or(0);
                    if last && remove && i < a.len() {
                        a.remove(i);
                        break;
                    }
                    a.get_mut(i)
                }
                (None, Value::Object(m)) => {
                    if last && remove {
                        m.remove(key);
                        break;
                    }
                    m.get_mut(key)
                }
                _ => None,
            };
            match next {
                Some(n) => cur = n,
                None => break,
            }
            if last {
                *cur = replacement.clone();
            }
        }
    }
}

/// The files of one input: (name in the input's directory, bytes); the first is the entry point.
type Input = Vec<(String, Vec<u8>)>;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |mut v: Vec<u8>, with: u8| {
        while !v.len().is_multiple_of(4) {
            v.push(with);
        }
        v
    };
    let (j, b) = (pad(json.to_vec(), b' '), pad(bin.to_vec(), 0));
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(((12 + 8 + j.len() + 8 + b.len()) as u32).to_le_bytes());
    out.extend((j.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&j);
    out.extend((b.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&b);
    out
}

/// Seeds per target.
struct Seeds {
    gltf: serde_json::Value,
    bin: Vec<u8>,
    obj: String,
    mtl: String,
    png8: Vec<u8>,
    png16: Vec<u8>,
    exr: Vec<u8>,
    hdr: Vec<u8>,
    jpeg: Vec<u8>,
    /// The files of a bake of the demo: `src/` the scene, `out/` the bake.
    bake: Input,
}

impl Seeds {
    fn load() -> Seeds {
        let r = repo();
        let read = |p: &str| std::fs::read(r.join(p)).unwrap_or_else(|e| panic!("seed {p}: {e}"));
        let gltf = serde_json::from_slice(&read("fixtures/demo/demo.gltf")).expect("demo glTF is JSON");
        let (w, h) = (16u32, 16u32);
        let grey: Vec<u8> = (0..w * h).map(|i| (i * 7 % 256) as u8).collect();
        let png8 = kiln_bake::io::image::png_bytes(w, h, 1, grey).expect("png");
        let png16 =
            kiln_bake::io::image::png16_grey_bytes(w, h, (0..w * h).map(|i| (i * 997 % 65536) as u16).collect())
                .expect("png16");
        let rgba: Vec<[f32; 4]> = (0..w * h).map(|i| [i as f32 / 256.0, 0.5, 0.25, 1.0]).collect();
        let exr = kiln_bake::io::image::exr_bytes(w, h, &rgba).expect("exr");
        // A flat-RGB Radiance HDR: header, then 16×16 RGBE pixels (uncompressed scanlines).
        let mut hdr = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 16 +X 16\n".to_vec();
        for i in 0..w * h {
            hdr.extend([128, (i % 256) as u8, 64, 129]);
        }
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 13 % 256) as u8).collect();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode(&rgb, w, h, image::ExtendedColorType::Rgb8)
            .expect("jpeg");
        Seeds {
            bake: seed_bake(&r),
            jpeg,
            gltf,
            bin: read("fixtures/demo/demo.bin"),
            obj: String::from_utf8_lossy(&read("fixtures/cornell-box/CornellBox-Original.obj")).into_owned(),
            // With texture maps and their options (the box has none), so
            // that mutations reach the map loaders and the dissolve merge.
            mtl: String::from_utf8_lossy(&read("fixtures/cornell-box/CornellBox-Original.mtl")).replacen(
                "newmtl leftWall",
                "newmtl leftWall\n  map_Kd -clamp on base.jpg\n  map_d -imfchan l grey.png\n  norm -bm 0.5 base.jpg",
                1,
            ),
            png8,
            png16,
            exr,
            hdr,
        }
    }

    fn input(&self, target: &str, rng: &mut Rng) -> Input {
        match target {
            "gltf" | "bake" | "normal" => {
                let mut json = self.gltf.clone();
                let mut bin = self.bin.clone();
                // Half the inputs are the demo with some of its accessors' values
                // changed in place: files that load, so the layout or the bake runs.
                if rng.below(2) == 0 {
                    mutate_accessors(rng, &json, &mut bin);
                    return vec![
                        ("scene.gltf".into(), serde_json::to_vec(&json).expect("json")),
                        ("demo.bin".into(), bin),
                    ];
                }
                match rng.below(4) {
                    0 => mutate_bytes(rng, &mut bin),
                    1 => {
                        let mut text = serde_json::to_vec(&json).expect("json");
                        mutate_bytes(rng, &mut text);
                        return vec![("scene.gltf".into(), text), ("demo.bin".into(), bin)];
                    }
                    _ => mutate_json(rng, &mut json),
                }
                vec![
                    ("scene.gltf".into(), serde_json::to_vec(&json).expect("json")),
                    ("demo.bin".into(), bin),
                ]
            }
            "glb" => {
                let mut json = self.gltf.clone();
                json["buffers"][0].as_object_mut().map(|b| b.remove("uri"));
                if rng.below(2) == 0 {
                    mutate_json(rng, &mut json);
                }
                let mut g = glb(&serde_json::to_vec(&json).expect("json"), &self.bin);
                mutate_bytes(rng, &mut g);
                vec![("scene.glb".into(), g)]
            }
            "obj" => {
                let (mut obj, mut mtl) = (self.obj.clone(), self.mtl.clone());
                if rng.below(2) == 0 {
                    obj = mutate_text(rng, &obj);
                } else {
                    mtl = mutate_text(rng, &mtl);
                }
                vec![
                    ("scene.obj".into(), obj.into_bytes()),
                    ("CornellBox-Original.mtl".into(), mtl.into_bytes()),
                    ("base.jpg".into(), self.jpeg.clone()),
                    ("grey.png".into(), self.png8.clone()),
                ]
            }
            "texture" => {
                let (name, mut b) = if rng.below(2) == 0 {
                    ("base.png", self.png8.clone())
                } else {
                    ("base.jpg", self.jpeg.clone())
                };
                mutate_bytes(rng, &mut b);
                let mut json = self.gltf.clone();
                json["images"] = serde_json::json!([{ "uri": name }]);
                json["textures"] = serde_json::json!([{ "source": 0 }]);
                for m in json["materials"].as_array_mut().into_iter().flatten() {
                    m["pbrMetallicRoughness"]["baseColorTexture"] = serde_json::json!({ "index": 0 });
                }
                vec![
                    ("scene.gltf".into(), serde_json::to_vec(&json).expect("json")),
                    ("demo.bin".into(), self.bin.clone()),
                    (name.into(), b),
                ]
            }
            "check" => {
                let mut input = self.bake.clone();
                // Mutate one of the bake's own files (never the source scene).
                let outs: Vec<usize> = (0..input.len()).filter(|&i| input[i].0.starts_with("out/")).collect();
                let k = *rng.pick(&outs);
                match rng.below(8) {
                    0 => {
                        input.remove(k);
                    }
                    1..=3 if input[k].0.ends_with(".json") => {
                        if let Ok(mut v) = serde_json::from_slice::<serde_json::Value>(&input[k].1) {
                            mutate_json(rng, &mut v);
                            input[k].1 = serde_json::to_vec(&v).expect("json");
                        }
                    }
                    _ => mutate_bytes(rng, &mut input[k].1),
                }
                // The entry point reads the directory: name it first.
                input.insert(0, ("out".into(), Vec::new()));
                input
            }
            "height" => {
                let (name, mut b) = match rng.below(3) {
                    0 => ("height.png", self.png8.clone()),
                    1 => ("height.png", self.png16.clone()),
                    _ => ("height.exr", self.exr.clone()),
                };
                mutate_bytes(rng, &mut b);
                vec![(name.into(), b)]
            }
            _ => {
                let (name, mut b) = if rng.below(2) == 0 {
                    ("sky.exr", self.exr.clone())
                } else {
                    ("sky.hdr", self.hdr.clone())
                };
                mutate_bytes(rng, &mut b);
                vec![(name.into(), b)]
            }
        }
    }
}

/// How far an input got through its target's entry point.
#[derive(Clone, Copy)]
enum Reach {
    /// The file did not load (or decode).
    Rejected,
    /// It loaded, and the stage after the load returned an error.
    Failed,
    /// It ran through.
    Done,
}

/// `Done` for Ok, `Failed` for an error.
fn ran<T, E>(r: Result<T, E>) -> Reach {
    if r.is_ok() { Reach::Done } else { Reach::Failed }
}

/// Run the entry point of `target` on the input at `entry`; errors are fine, panics are not.
fn run(target: &str, entry: &Path) -> Reach {
    match target {
        "gltf" | "glb" | "obj" => {
            let Ok(scene) = kiln_scene::load(entry) else {
                return Reach::Rejected;
            };
            let settings = kiln_bake::LightmapSettings {
                resolution: 64,
                ..Default::default()
            };
            ran(kiln_bake::plan_layout(&scene, &settings))
        }
        "bake" => {
            let Ok(scene) = kiln_scene::load(entry) else {
                return Reach::Rejected;
            };
            let settings = kiln_bake::LightmapSettings {
                resolution: 16,
                samples: 2,
                bounces: 1,
                ..Default::default()
            };
            let Ok(bake) = kiln_bake::bake_lightmap(&scene, &settings, &kiln_bake::NoProgress) else {
                return Reach::Failed;
            };
            // Bad input may fail, never leave a NaN or an infinity in a bake.
            for (i, a) in bake.atlases.iter().enumerate() {
                let finite = |px: &[[f32; 4]]| px.iter().flatten().all(|v| v.is_finite());
                assert!(finite(&a.rgba), "atlas {i}: a light-map texel is not finite");
                assert!(
                    a.dir.as_deref().is_none_or(finite),
                    "atlas {i}: a directional texel is not finite"
                );
            }
            assert!(bake.estimated_rel_rmse.is_finite(), "the error estimate is not finite");
            let out = entry.parent().unwrap_or(Path::new(".")).join("out");
            ran(kiln_bake::lightmap::output::write(&scene, &bake, &out))
        }
        "normal" => {
            let Ok(scene) = kiln_scene::load(entry) else {
                return Reach::Rejected;
            };
            let settings = kiln_bake::normal::mesh::MeshSettings {
                resolution: 32,
                samples: 1,
                padding: 2,
                displacement: true,
                ao_samples: 2,
                ..Default::default()
            };
            let Ok(b) =
                kiln_bake::normal::mesh::bake_from_mesh(&scene, &scene, None, &settings, &kiln_bake::NoProgress)
            else {
                return Reach::Failed;
            };
            assert!(b.normals.iter().all(|n| n.is_finite()), "a normal is not finite");
            assert!(b.max_distance.is_finite(), "the search distance is not finite");
            for (what, v) in [("displacement", &b.displacement), ("ambient occlusion", &b.ao)] {
                assert!(
                    v.iter().flatten().all(|d| d.is_finite()),
                    "a texel's {what} is not finite"
                );
            }
            Reach::Done
        }
        "texture" => match kiln_scene::load(entry) {
            Ok(_) => Reach::Done,
            Err(_) => Reach::Rejected,
        },
        "check" => {
            let src = entry.parent().unwrap_or(Path::new(".")).join("src/demo.gltf");
            ran(kiln_bake::lightmap::check::check(entry, Some(&src), Some(0.5)))
        }
        "height" => match kiln_bake::normal::encode::load_height(entry, kiln_bake::normal::encode::Channel::R) {
            Ok(_) => Reach::Done,
            Err(_) => Reach::Rejected,
        },
        _ => match kiln_scene::load_float_image(entry) {
            Ok(_) => Reach::Done,
            Err(_) => Reach::Rejected,
        },
    }
}

/// The last panic's location and message (global: a panic on a rayon worker
/// reaches the caller through `resume_unwind`, without the hook's thread).
static LAST_PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// Run one input in `dir`: how far it got, or the panic's location and message.
fn attempt(target: &str, dir: &Path, input: &Input) -> (Result<Reach, String>, Duration) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).expect("scratch dir");
    write_files(dir, input);
    let entry = dir.join(&input[0].0);
    let t = Instant::now();
    let r = catch_unwind(AssertUnwindSafe(|| run(target, &entry)));
    let took = t.elapsed();
    (
        r.map_err(|_| {
            LAST_PANIC
                .lock()
                .map_or(None, |mut p| p.take())
                .unwrap_or_else(|| "panic".into())
        }),
        took,
    )
}

/// Write an input's files under `d` (names may hold `/`; the entry of a target
/// that reads a directory, such as `check`'s `out`, is that directory).
fn write_files(d: &Path, input: &Input) {
    for (name, bytes) in input {
        let p = d.join(name);
        if Some(name) == input.first().map(|f| &f.0) && bytes.is_empty() && !name.contains('.') {
            std::fs::create_dir_all(&p).expect("input dir");
            continue;
        }
        std::fs::create_dir_all(p.parent().expect("parent")).expect("input dir");
        std::fs::write(p, bytes).expect("write input");
    }
}

/// Every file under `d`, as (path relative to `d` with `/`, bytes), sorted.
fn read_files(d: &Path) -> Input {
    let mut out = Vec::new();
    let mut stack = vec![d.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).expect("input dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(d).expect("under d").to_string_lossy().replace('\\', "/");
                out.push((rel, std::fs::read(&p).expect("read")));
            }
        }
    }
    out.sort();
    out
}

/// A 32² bake of the demo: the source scene under `src/`, the bake under `out/`.
fn seed_bake(repo: &Path) -> Input {
    let d = std::env::temp_dir().join(format!("kiln-fuzz-seed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("src")).expect("seed dir");
    for f in ["demo.gltf", "demo.bin"] {
        std::fs::copy(repo.join("fixtures/demo").join(f), d.join("src").join(f)).expect("seed scene");
    }
    let scene = kiln_scene::load(&d.join("src/demo.gltf")).expect("demo loads");
    let settings = kiln_bake::LightmapSettings {
        resolution: 32,
        samples: 2,
        ..Default::default()
    };
    let bake = kiln_bake::bake_lightmap(&scene, &settings, &kiln_bake::NoProgress).expect("demo bakes");
    kiln_bake::lightmap::output::write(&scene, &bake, &d.join("out")).expect("demo writes");
    let files = read_files(&d);
    let _ = std::fs::remove_dir_all(&d);
    files
}

/// An input's files in `d`, with `ENTRY` naming the one the entry point reads.
fn save_input(d: &Path, input: &Input) {
    std::fs::create_dir_all(d).expect("save dir");
    write_files(d, input);
    std::fs::write(d.join("ENTRY"), &input[0].0).expect("save");
}

const TARGETS: &[&str] = &[
    "gltf", "bake", "normal", "glb", "obj", "texture", "height", "sky", "check",
];

fn target_of(dir_name: &str) -> &str {
    dir_name.split('-').next().unwrap_or("")
}

fn main() {
    std::panic::set_hook(Box::new(|info| {
        let at = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        if let Ok(mut p) = LAST_PANIC.lock() {
            *p = Some(format!("{at}: {msg}"));
        }
    }));
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scratch = std::env::temp_dir().join(format!("kiln-fuzz-{}", std::process::id()));
    if args.first().map(String::as_str) == Some("replay") {
        let dir = PathBuf::from(args.get(1).expect("replay DIR"));
        let mut entries: Vec<_> = std::fs::read_dir(&dir).expect("corpus dir").flatten().collect();
        entries.sort_by_key(|e| e.file_name());
        let mut failed = 0;
        for e in entries {
            let name = e.file_name().to_string_lossy().into_owned();
            let entry_name = std::fs::read_to_string(e.path().join("ENTRY")).expect("ENTRY file");
            let entry_name = entry_name.trim().to_string();
            let mut input: Input = vec![(entry_name.clone(), Vec::new())];
            for (n, bytes) in read_files(&e.path()) {
                if n == entry_name {
                    input[0].1 = bytes;
                } else if !["ENTRY", "EXPECT", "LIMIT_S"].contains(&n.as_str()) {
                    input.push((n, bytes));
                }
            }
            let (p, took) = attempt(target_of(&name), &scratch, &input);
            match p {
                Err(p) => {
                    failed += 1;
                    println!("{name}: PANIC {p}");
                }
                Ok(_) => println!("{name}: ok ({:.0} ms)", took.as_secs_f64() * 1e3),
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
        std::process::exit(if failed > 0 { 1 } else { 0 });
    }
    let target = args.first().cloned().unwrap_or_default();
    if !TARGETS.contains(&target.as_str()) {
        eprintln!(
            "usage: kiln-fuzz {} [--iterations N] [--seconds T] [--seed S] [--save DIR]",
            TARGETS.join("|")
        );
        eprintln!("       kiln-fuzz replay DIR");
        std::process::exit(2);
    }
    let (mut iterations, mut seed, mut save) = (1000usize, 1u64, None::<PathBuf>);
    let mut seconds = f64::INFINITY;
    let mut it = args.iter().skip(1);
    while let Some(a) = it.next() {
        let v = it.next().expect("flag value");
        match a.as_str() {
            "--iterations" => iterations = v.parse().expect("--iterations N"),
            "--seed" => seed = v.parse().expect("--seed S"),
            "--seconds" => seconds = v.parse().expect("--seconds T"),
            "--save" => save = Some(PathBuf::from(v)),
            _ => panic!("unknown flag {a}"),
        }
    }
    let seeds = Seeds::load();
    let mut rng = Rng(seed);
    let (mut panics, mut hangs) = (0usize, 0usize);
    let mut sites: BTreeMap<String, usize> = BTreeMap::new();
    let t0 = Instant::now();
    let mut done = 0usize;
    // Inputs by how far they got: rejected by the loader, failed after it, ran through.
    let mut reached = [0usize; 3];
    for n in 0..iterations {
        if t0.elapsed().as_secs_f64() > seconds {
            break;
        }
        done += 1;
        if n > 0 && n % 100_000 == 0 {
            println!(
                "  {n} inputs, {:.0} s, {panics} panics, {hangs} over 2 s",
                t0.elapsed().as_secs_f64()
            );
        }
        let input = seeds.input(&target, &mut rng);
        let (p, took) = attempt(&target, &scratch, &input);
        if took > Duration::from_secs(2) {
            // A shared machine stalls now and then: an input is a hang only if it
            // is slow again on a second run.
            let (_, again) = attempt(&target, &scratch, &input);
            if again > Duration::from_secs(2) {
                hangs += 1;
                println!(
                    "input {n}: slow, {:.1} s and {:.1} s",
                    took.as_secs_f64(),
                    again.as_secs_f64()
                );
                if let Some(dir) = &save {
                    save_input(&dir.join(format!("{target}-{seed}-{n}-slow")), &input);
                }
            } else {
                println!(
                    "input {n}: {:.1} s once, {:.0} ms on a second run (machine load, not counted)",
                    took.as_secs_f64(),
                    again.as_secs_f64() * 1e3
                );
            }
        }
        let p = match p {
            Ok(r) => {
                reached[r as usize] += 1;
                None
            }
            Err(p) => Some(p),
        };
        if let Some(p) = p {
            panics += 1;
            let site = p.split(": ").next().unwrap_or("").to_string();
            let count = sites.entry(site).or_insert(0);
            *count += 1;
            if *count == 1 {
                println!("input {n}: PANIC {p}");
                if let Some(dir) = &save {
                    save_input(&dir.join(format!("{target}-{seed}-{n}")), &input);
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    println!(
        "{target}: {done} inputs in {:.1} s, {panics} panics at {} sites, {hangs} over 2 s",
        t0.elapsed().as_secs_f64(),
        sites.len()
    );
    let [rejected, failed, through] = reached;
    println!("  {rejected} rejected on load, {failed} loaded and failed later, {through} ran through");
    for (site, count) in &sites {
        println!("  {count:6} × {site}");
    }
}
