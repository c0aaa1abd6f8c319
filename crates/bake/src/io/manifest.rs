//! The bake manifest: one typed record, written beside every bake, that says
//! what was baked from what (docs/CONVENTIONS.md, "bake.json").
//!
//! Light-map bakes write `DIR/bake.json`, normal-map bakes `<out stem>.bake.json`.
//! Both hold the Kiln version and output format, the bake kind, the settings (the
//! library's settings struct, field for field), every input file with its BLAKE3,
//! every output file with its BLAKE3, and, flattened in between, what the bake kind
//! reports (`R`). [`Manifest::is_current`] decides an incremental rebake for both
//! kinds, and `kiln check` reads the same type.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the files' layout; bumped on incompatible changes.
pub const FORMAT_VERSION: u32 = 1;

/// Which bake wrote a manifest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Lightmap,
    Normal,
    /// One shard's partial light-map bake (`part.json`, see
    /// [`crate::lightmap::part`]).
    #[serde(rename = "lightmap-part")]
    LightmapPart,
    /// One shard's partial high → low normal-map bake.
    #[serde(rename = "normal-part")]
    NormalPart,
}

/// An input file and its BLAKE3 when the bake read it (None: unreadable).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Input {
    pub path: String,
    pub blake3: Option<String>,
}

/// A bake manifest; `R` is what the bake kind records besides (flattened).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest<R> {
    pub kiln_version: String,
    pub format: u32,
    pub kind: Kind,
    /// The scene a light-map bake was baked from, as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<String>,
    pub settings: serde_json::Value,
    pub inputs: Vec<Input>,
    #[serde(flatten)]
    pub record: R,
    /// Every file the bake wrote, the manifest included: relative to the
    /// manifest's directory, or absolute where the file lies outside it.
    pub files: Vec<String>,
    /// BLAKE3 of every file in `files` but the manifest itself (a JSON object
    /// in `files` order).
    #[serde(with = "ordered_map")]
    pub file_hashes: Vec<(String, Option<String>)>,
}

/// BLAKE3 of a file's bytes, hex (None when it cannot be read).
pub fn hash_file(p: &Path) -> Option<String> {
    let bytes = std::fs::read(p).ok()?;
    Some(hash_bytes(&bytes))
}

/// BLAKE3 of bytes, hex.
pub fn hash_bytes(bytes: &[u8]) -> String {
    blake3::hash(bytes).to_hex().to_string()
}

impl From<&kiln_scene::SourceFile> for Input {
    /// The record of a file as an import read it.
    fn from(f: &kiln_scene::SourceFile) -> Input {
        Input {
            path: f.path.to_string_lossy().into_owned(),
            blake3: Some(f.blake3.clone()),
        }
    }
}

/// The records of files as they are on disk now (for a file not read yet).
pub fn inputs_now(paths: &[PathBuf]) -> Vec<Input> {
    paths
        .iter()
        .map(|p| Input {
            path: p.to_string_lossy().into_owned(),
            blake3: hash_file(p),
        })
        .collect()
}

/// How `path` is named in a manifest that lives in `dir`: its file name when it
/// lies in `dir`, else the path made absolute.
pub fn file_entry(dir: &Path, path: &Path) -> String {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let same = parent == dir || std::path::absolute(parent).ok() == std::path::absolute(dir).ok();
    match path.file_name() {
        Some(name) if same => name.to_string_lossy().into_owned(),
        _ => std::path::absolute(path)
            .unwrap_or_else(|_| path.to_path_buf())
            .to_string_lossy()
            .into_owned(),
    }
}

impl<R> Manifest<R> {
    /// A manifest of this Kiln, `files` and their hashes still empty.
    pub fn new(kind: Kind, scene: Option<String>, settings: serde_json::Value, inputs: Vec<Input>, record: R) -> Self {
        Manifest {
            kiln_version: env!("CARGO_PKG_VERSION").into(),
            format: FORMAT_VERSION,
            kind,
            scene,
            settings,
            inputs,
            record,
            files: Vec::new(),
            file_hashes: Vec::new(),
        }
    }

    /// List the outputs (`entry`, bytes) and the manifest's own `name` last.
    pub fn list_files<'a>(&mut self, outputs: impl IntoIterator<Item = (String, &'a [u8])>, name: &str) {
        for (entry, bytes) in outputs {
            self.files.push(entry.clone());
            self.file_hashes.push((entry, Some(hash_bytes(bytes))));
        }
        self.files.push(name.into());
    }
}

impl<R> Manifest<R> {
    /// The recorded BLAKE3 of output `file`.
    pub fn hash_of(&self, file: &str) -> Option<String> {
        self.file_hashes
            .iter()
            .find(|(f, _)| f == file)
            .and_then(|(_, h)| h.clone())
    }
}

impl<R: Serialize> Manifest<R> {
    /// Pretty JSON. Values go through `serde_json::Value` first, so every float
    /// is printed as the f64 it widens to (the format bake.json has always had).
    pub fn to_json(&self) -> Result<Vec<u8>, serde_json::Error> {
        serde_json::to_vec_pretty(&serde_json::to_value(self)?)
    }
}

/// A manifest read back, with the kind-specific record kept as JSON.
pub type AnyManifest = Manifest<serde_json::Map<String, serde_json::Value>>;

/// Read a manifest (None when missing or not a manifest).
pub fn read(path: &Path) -> Option<AnyManifest> {
    let text = std::fs::read(path).ok()?;
    serde_json::from_slice(&text).ok()
}

/// The `files` an earlier manifest lists, read leniently (any Kiln version's
/// manifest, even one this Kiln would not take as current): the files a rebake may
/// replace. Empty when there is no readable manifest.
pub fn listed_files(path: &Path) -> Vec<String> {
    let Some(v) = std::fs::read(path)
        .ok()
        .and_then(|t| serde_json::from_slice::<serde_json::Value>(&t).ok())
    else {
        return Vec::new();
    };
    v["files"]
        .as_array()
        .map(|f| f.iter().filter_map(|f| f.as_str().map(str::to_string)).collect())
        .unwrap_or_default()
}

impl AnyManifest {
    /// True when this manifest (read from `path`) records a bake that re-running
    /// would reproduce bit for bit: this Kiln version and format, the same kind,
    /// scene and settings, these inputs with unchanged hashes, and every output
    /// still there with the hash it was written with. `inputs` are the files a
    /// bake now would read, hashed as read (or as on disk, for one not read yet).
    pub fn is_current(
        &self,
        path: &Path,
        kind: Kind,
        scene: Option<&str>,
        settings: &serde_json::Value,
        inputs: &[Input],
    ) -> bool {
        let dir = path.parent().unwrap_or(Path::new("."));
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.kind == kind
            && self.format == FORMAT_VERSION
            && self.kiln_version == env!("CARGO_PKG_VERSION")
            && self.scene.as_deref() == scene
            && self.settings == *settings
            && self.inputs.len() == inputs.len()
            && self
                .inputs
                .iter()
                .zip(inputs)
                .all(|(r, now)| r.path == now.path && r.blake3.is_some() && r.blake3 == now.blake3)
            && self.files.iter().filter(|f| **f != name).all(|f| {
                let recorded = self.hash_of(f);
                recorded.is_some() && recorded == hash_file(&dir.join(f))
            })
    }
}

/// A list of (name, value) pairs as a JSON object, keeping its order.
mod ordered_map {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[(String, Option<String>)], s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(v.iter().map(|(k, v)| (k, v)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(String, Option<String>)>, D::Error> {
        // serde_json's map keeps insertion order (the `preserve_order` feature).
        let m = serde_json::Map::<String, serde_json::Value>::deserialize(d)?;
        m.into_iter()
            .map(|(k, v)| match v {
                serde_json::Value::Null => Ok((k, None)),
                serde_json::Value::String(h) => Ok((k, Some(h))),
                other => Err(serde::de::Error::custom(format!(
                    "file_hashes.{k}: expected a string, got {other}"
                ))),
            })
            .collect()
    }
}
