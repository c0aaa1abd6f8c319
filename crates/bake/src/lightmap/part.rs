//! Partial bakes: what one shard ([`super::shard`]) of a light-map or a high →
//! low normal-map bake writes and `kiln merge` reads (docs/CONVENTIONS.md,
//! "Shards and partial bakes").
//!
//! A part is a directory with `texels.bin`, every texel the shard traced as it
//! left the tracing stage (for light maps: before denoising), and `part.json`, a
//! manifest like bake.json's (Kiln version, kind, scene, settings, input hashes,
//! files with their BLAKE3) whose record names the shard and the totals the merge
//! needs. It is written as a bake is, all or nothing, `part.json` last.
//! `texels.bin`: the 8 bytes `KILNPRT1`, the texel count (u64), then per texel
//! its atlas, texel index and denoiser region (u32 each; the region is
//! `u32::MAX` unless the radiance cache built the links) and the bake's
//! [`Record`] bytes; all little-endian, floats as their bits, so a merge sees
//! exactly what the shard traced.
//!
//! A merge takes parts only when together they are one bake: the same Kiln, the
//! same settings, the same inputs (by BLAKE3, and the same as the scene's now),
//! shard indices 0..N each once, and each part exactly the texels the partition
//! gives its shard. Anything else is an error naming the part.

use super::integrate::TexelResult;
use super::links::NO_REGION;
use super::shard::{Partition, Shard};
use super::{LightmapSettings, Traced};
use crate::BakeError;
use crate::io::manifest::{self, Input, Kind, Manifest};
use crate::texel::raster::AtlasRaster;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The manifest of a part.
pub const PART_MANIFEST: &str = "part.json";
/// The texels of a part.
pub const TEXELS: &str = "texels.bin";
const MAGIC: &[u8; 8] = b"KILNPRT1";

/// One traced texel as a part stores it: a fixed number of bytes, read back bit
/// for bit.
pub trait Record: Sized + Copy {
    /// Bytes of one record.
    const BYTES: usize;
    /// The manifest kind of a part holding these records.
    const KIND: Kind;
    fn write(&self, out: &mut Vec<u8>);
    /// None: the bytes are not a record (see each implementation).
    fn read(b: &[u8]) -> Option<Self>;
}

impl Record for TexelResult {
    const BYTES: usize = TexelResult::RECORD_BYTES;
    const KIND: Kind = Kind::LightmapPart;
    fn write(&self, out: &mut Vec<u8>) {
        self.write_record(out)
    }
    fn read(b: &[u8]) -> Option<Self> {
        TexelResult::read_record(b)
    }
}

/// What part.json records besides the common manifest fields.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartRecord {
    pub shard: Shard,
    /// Texels in [`TEXELS`].
    pub texels: u64,
    /// Covered texels of the whole bake.
    pub covered_texels: u64,
    /// Rays traced outside the texels' own loops (every shard traces the same).
    pub extra_rays: u64,
    /// Samples of the radiance cache's passes (the same in every shard).
    pub cache_samples: u64,
    /// Seconds this shard spent tracing, for its own report. Not written: a
    /// rerun of a shard writes the same bytes.
    #[serde(skip)]
    pub trace_s: f64,
}

type PartManifest = Manifest<PartRecord>;

/// One traced texel of a part.
#[derive(Debug, Clone, Copy)]
pub struct PartTexel<T> {
    pub atlas: u32,
    pub index: u32,
    pub region: u32,
    pub result: T,
}

/// A shard's partial bake of texels `T`, with settings `S`.
#[derive(Debug, Clone)]
pub struct Part<T, S = LightmapSettings> {
    /// Where it was read from (empty for a part just baked).
    pub dir: PathBuf,
    /// Kiln's version that wrote it.
    pub kiln_version: String,
    /// The scene, as the shard was given it (a normal bake's: the low-poly).
    pub scene: String,
    pub settings: S,
    pub inputs: Vec<Input>,
    pub record: PartRecord,
    pub texels: Vec<PartTexel<T>>,
}

/// A light-map bake's part.
pub type LightmapPart = Part<TexelResult>;

impl<T: Copy, S> Part<T, S> {
    /// The part of shard `shard` from its traced texels (`results`, per atlas in
    /// texel order, with their regions if any).
    pub fn from_results(
        shard: Shard,
        scene: &Path,
        settings: S,
        inputs: &[kiln_scene::SourceFile],
        results: &[Vec<Option<T>>],
        regions: Option<&[Vec<u32>]>,
        totals: PartRecord,
    ) -> Self {
        let mut texels = Vec::new();
        for (a, res) in results.iter().enumerate() {
            for (i, r) in res.iter().enumerate() {
                if let Some(result) = r {
                    let region = regions.map_or(NO_REGION, |g| g[a][i]);
                    texels.push(PartTexel {
                        atlas: a as u32,
                        index: i as u32,
                        region,
                        result: *result,
                    });
                }
            }
        }
        Part {
            dir: PathBuf::new(),
            kiln_version: env!("CARGO_PKG_VERSION").into(),
            scene: scene.to_string_lossy().into_owned(),
            settings,
            inputs: inputs.iter().map(Input::from).collect(),
            record: PartRecord {
                shard,
                texels: texels.len() as u64,
                ..totals
            },
            texels,
        }
    }
}

impl LightmapPart {
    /// The part of shard `shard` from its stage-5 results.
    pub fn new(
        shard: Shard,
        scene: &kiln_scene::Scene,
        rasters: &[AtlasRaster],
        settings: &LightmapSettings,
        inputs: &[kiln_scene::SourceFile],
        traced: Traced,
    ) -> LightmapPart {
        let totals = PartRecord {
            shard,
            texels: 0,
            covered_texels: crate::texel::driver::covered_texels(rasters),
            extra_rays: traced.extra_rays,
            cache_samples: traced.cache_samples,
            trace_s: traced.trace_s,
        };
        let regions = traced.regions.as_deref();
        Part::from_results(
            shard,
            &scene.path,
            settings.clone(),
            inputs,
            &traced.results,
            regions,
            totals,
        )
    }
}

impl<T, S> Part<T, S> {
    /// Shown in errors: the part's directory, or its shard.
    fn name(&self) -> String {
        match self.dir.as_os_str().is_empty() {
            true => format!("shard {}", self.record.shard),
            false => format!("part {} (shard {})", self.dir.display(), self.record.shard),
        }
    }
}

/// Write `part` into `dir`, all or nothing (`part.json` last).
pub fn write<T: Record, S: Serialize>(part: &Part<T, S>, dir: &Path) -> Result<(), BakeError> {
    let mut bin = Vec::with_capacity(16 + part.texels.len() * (12 + T::BYTES));
    bin.extend_from_slice(MAGIC);
    bin.extend_from_slice(&(part.texels.len() as u64).to_le_bytes());
    for t in &part.texels {
        for w in [t.atlas, t.index, t.region] {
            bin.extend_from_slice(&w.to_le_bytes());
        }
        t.result.write(&mut bin);
    }
    let settings = serde_json::to_value(&part.settings).map_err(|e| crate::io::out_err(dir, e.to_string()))?;
    let mut m = PartManifest::new(
        T::KIND,
        Some(part.scene.clone()),
        settings,
        part.inputs.clone(),
        part.record.clone(),
    );
    m.list_files([(TEXELS.to_string(), bin.as_slice())], PART_MANIFEST);
    let json = m
        .to_json()
        .map_err(|e| crate::io::out_err(&dir.join(PART_MANIFEST), e))?;
    let files = vec![(TEXELS.to_string(), bin), (PART_MANIFEST.to_string(), json)];
    kiln_scene::io::replace_dir(dir, &files, PART_MANIFEST, || {
        // A part may replace an earlier part, or an earlier bake's files.
        let mut f = manifest::listed_files(&dir.join(PART_MANIFEST));
        f.extend(manifest::listed_files(&dir.join(super::output::MANIFEST)));
        f
    })
    .map_err(|e| crate::io::out_err(&e.path, e.message))
}

/// Largest part.json read (it lists two files and the settings).
const MAX_MANIFEST_BYTES: u64 = 1 << 20;

/// Read the part in `dir`: its manifest, then its texels, checked against the
/// manifest (count, BLAKE3) and decoded.
pub fn read<T: Record, S: DeserializeOwned>(dir: &Path) -> Result<Part<T, S>, BakeError> {
    let bad = |file: &str, m: String| BakeError::Input {
        path: dir.join(file),
        message: m,
    };
    let mpath = dir.join(PART_MANIFEST);
    let text = read_bounded(&mpath, MAX_MANIFEST_BYTES).map_err(|m| {
        let hint = match dir.join(super::output::MANIFEST).exists() {
            true => " (this directory holds a finished bake, not a shard's part)",
            false => " (not a partial bake: write one with `kiln bake lightmap --shard I/N`)",
        };
        bad(PART_MANIFEST, format!("{m}{hint}"))
    })?;
    let m: PartManifest =
        serde_json::from_slice(&text).map_err(|e| bad(PART_MANIFEST, format!("not a Kiln part manifest: {e}")))?;
    if m.kind != T::KIND {
        let what = |k: Kind| match k {
            Kind::NormalPart => "a normal-map bake's",
            _ => "a light-map bake's",
        };
        return Err(bad(
            PART_MANIFEST,
            format!("{} part, not {}", what(m.kind), what(T::KIND)),
        ));
    }
    let settings: S =
        serde_json::from_value(m.settings.clone()).map_err(|e| bad(PART_MANIFEST, format!("settings: {e}")))?;
    let n = m.record.texels;
    if n > m.record.covered_texels {
        return Err(bad(
            PART_MANIFEST,
            format!("{n} texels, more than the bake's {}", m.record.covered_texels),
        ));
    }
    // Both counts come from the file: refuse a size that does not fit a u64.
    let want = n
        .checked_mul((12 + T::BYTES) as u64)
        .and_then(|b| b.checked_add(16))
        .ok_or_else(|| bad(PART_MANIFEST, format!("{n} texels cannot be a part")))?;
    let bin = read_bounded(&dir.join(TEXELS), want).map_err(|e| bad(TEXELS, e))?;
    if bin.len() as u64 != want || &bin[..8] != MAGIC || bin[8..16] != n.to_le_bytes() {
        return Err(bad(
            TEXELS,
            format!("expected {n} texel records ({want} bytes), got {} bytes", bin.len()),
        ));
    }
    if m.hash_of(TEXELS) != Some(manifest::hash_bytes(&bin)) {
        return Err(bad(
            TEXELS,
            "its BLAKE3 differs from part.json's: changed since the shard wrote it".into(),
        ));
    }
    let texels = bin[16..]
        .chunks_exact(12 + T::BYTES)
        .enumerate()
        .map(|(k, c)| {
            let w = |i: usize| u32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            let result = T::read(&c[12..]).ok_or_else(|| bad(TEXELS, format!("texel record {k} is damaged")))?;
            Ok(PartTexel {
                atlas: w(0),
                index: w(4),
                region: w(8),
                result,
            })
        })
        .collect::<Result<Vec<_>, BakeError>>()?;
    Ok(Part {
        dir: dir.to_path_buf(),
        kiln_version: m.kiln_version,
        scene: m.scene.unwrap_or_default(),
        settings,
        inputs: m.inputs,
        record: m.record,
        texels,
    })
}

/// The kind of part in `dir` (light map or normal map), from its part.json.
pub fn kind(dir: &Path) -> Result<Kind, BakeError> {
    #[derive(Deserialize)]
    struct Head {
        kind: Kind,
    }
    let path = dir.join(PART_MANIFEST);
    let text = read_bounded(&path, MAX_MANIFEST_BYTES).map_err(|m| BakeError::Input {
        path: path.clone(),
        message: m,
    })?;
    let head: Head = serde_json::from_slice(&text).map_err(|e| BakeError::Input {
        path: path.clone(),
        message: format!("not a Kiln part manifest: {e}"),
    })?;
    Ok(head.kind)
}

/// The bytes of `path`, refused past `max` bytes before any is read.
fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, String> {
    let len = std::fs::metadata(path).map_err(|e| e.to_string())?.len();
    if len > max {
        return Err(format!("{len} bytes, more than the {max} expected"));
    }
    std::fs::read(path).map_err(|e| e.to_string())
}

/// Check that `parts` are one bake's shards: this Kiln's, with the same settings
/// and inputs, indices 0..N each once. Returns their settings.
pub fn check<T, S: PartialEq + Serialize>(parts: &[Part<T, S>]) -> Result<&S, BakeError> {
    let err = |m: String| Err(BakeError::Merge(m));
    let Some(first) = parts.first() else {
        return err("no parts given".into());
    };
    let count = first.record.shard.count;
    let mut seen: Vec<Option<&Part<T, S>>> = vec![None; count as usize];
    for p in parts {
        let ours = env!("CARGO_PKG_VERSION");
        if p.kiln_version != ours {
            return err(format!(
                "{} was written by Kiln {}, this is Kiln {ours}",
                p.name(),
                p.kiln_version
            ));
        }
        if p.settings != first.settings {
            let fields = differing_settings(&first.settings, &p.settings);
            return err(format!(
                "{} was baked with other settings than {} ({fields})",
                p.name(),
                first.name()
            ));
        }
        if !same_hashes(&p.inputs, &first.inputs) || p.record.covered_texels != first.record.covered_texels {
            return err(format!(
                "{} was baked from other inputs than {}",
                p.name(),
                first.name()
            ));
        }
        let s = p.record.shard;
        if s.count != count || s.index >= count {
            return err(format!(
                "{} is shard {s}, of another split than {}",
                p.name(),
                first.name()
            ));
        }
        if let Some(q) = seen[s.index as usize].replace(p) {
            return err(format!("shard {s} is given twice: {} and {}", q.name(), p.name()));
        }
    }
    let missing: Vec<String> = (0..count)
        .filter(|&i| seen[i as usize].is_none())
        .map(|i| format!("{i}/{count}"))
        .collect();
    if !missing.is_empty() {
        return err(format!(
            "missing shard(s) {}: every shard of the split must be merged",
            missing.join(", ")
        ));
    }
    Ok(&first.settings)
}

/// Check that the scene read now (`inputs`) is the one the parts were baked from.
pub fn check_inputs<T, S>(parts: &[Part<T, S>], inputs: &[kiln_scene::SourceFile]) -> Result<(), BakeError> {
    let now: Vec<Input> = inputs.iter().map(Input::from).collect();
    match parts.iter().find(|p| !same_hashes(&p.inputs, &now)) {
        None => Ok(()),
        Some(p) => {
            let changed = p
                .inputs
                .iter()
                .zip(&now)
                .find(|(a, b)| a.blake3 != b.blake3)
                .map_or_else(|| "its list of input files".to_string(), |(_, b)| b.path.clone());
            Err(BakeError::Merge(format!(
                "{} was baked from another version of the scene: {changed} differs (BLAKE3) from what the shard read",
                p.name()
            )))
        }
    }
}

fn same_hashes(a: &[Input], b: &[Input]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(a, b)| a.blake3.is_some() && a.blake3 == b.blake3)
}

/// The settings fields in which `a` and `b` differ, by name.
fn differing_settings<S: Serialize>(a: &S, b: &S) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return "unknown fields".into();
    };
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let d: Vec<String> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("--{}", k.replace('_', "-")))
        .collect();
    d.join(", ")
}

/// Per atlas in texel order, each texel's result and region.
pub type Texels<T> = Vec<Vec<Option<(T, u32)>>>;

/// Every texel's result from `parts` (checked by [`check`]), with its region,
/// per atlas in texel order; each part must hold exactly the texels `partition`
/// gives its shard.
pub fn texels<T: Copy, S>(
    parts: &[Part<T, S>],
    rasters: &[AtlasRaster],
    partition: &Partition,
) -> Result<Texels<T>, BakeError> {
    let mut out: Texels<T> = rasters.iter().map(|r| vec![None; r.texels.len()]).collect();
    let covered = crate::texel::driver::covered_texels(rasters);
    for p in parts {
        let s = p.record.shard.index;
        let foreign = |m: String| BakeError::Merge(format!("{} does not match this scene's layout: {m}", p.name()));
        if p.record.covered_texels != covered {
            return Err(foreign(format!(
                "{} covered texels, the scene has {covered}",
                p.record.covered_texels
            )));
        }
        if p.texels.len() as u64 != partition.texels[s as usize] {
            let want = partition.texels[s as usize];
            return Err(foreign(format!("{} texels, shard {s} owns {want}", p.texels.len())));
        }
        for t in &p.texels {
            let (a, i) = (t.atlas as usize, t.index as usize);
            let Some(r) = rasters.get(a).filter(|r| i < r.texels.len() && r.texels[i].is_some()) else {
                return Err(foreign(format!("texel {i} of atlas {a} is not a covered texel")));
            };
            let (x, y) = (t.index % r.width, t.index / r.width);
            if partition.owner(t.atlas, x, y) != s || out[a][i].is_some() {
                return Err(foreign(format!(
                    "texel ({x}, {y}) of atlas {a} is not shard {s}'s, or is given twice"
                )));
            }
            out[a][i] = Some((t.result, t.region));
        }
    }
    Ok(out)
}

/// A light-map bake's stage-5 results from its `parts` (see [`texels`]): what
/// the merge's stages 6 and 7 take.
pub fn assemble(parts: &[LightmapPart], rasters: &[AtlasRaster], partition: &Partition) -> Result<Traced, BakeError> {
    let all = texels(parts, rasters, partition)?;
    let s = &parts[0].settings;
    let cached = s.estimator == super::Estimator::Cache && s.bounces > 0;
    let regions = cached.then(|| {
        all.iter()
            .map(|a| a.iter().map(|t| t.map_or(NO_REGION, |(_, g)| g)).collect())
            .collect()
    });
    let r = &parts[0].record;
    Ok(Traced {
        results: all
            .into_iter()
            .map(|a| a.into_iter().map(|t| t.map(|(r, _)| r)).collect())
            .collect(),
        cache_samples: r.cache_samples,
        regions,
        extra_rays: r.extra_rays,
        trace_s: 0.0,
        // Shards bake dense indirect light.
        sparse: None,
    })
}
