//! Normal maps: a [`NormalJob`] (from a height map, [`height`]; from a
//! high-poly mesh onto a low-poly's TEXCOORD_0 layout, [`mesh`]; or from a
//! formula, [`procedural`]) run to its files,
//! encoded as [`encode`] describes, with an incremental-rebake manifest
//! (`<out stem>.bake.json`, [`crate::io::manifest`]) written beside them, all or
//! nothing.

pub mod encode;
pub mod height;
pub mod mesh;
pub mod procedural;

use crate::io::manifest::{self, Kind, Manifest};
use crate::io::{gltf_fresh, image, out_err};
use crate::lightmap::part::{self, Part, PartRecord};
use crate::lightmap::shard::Shard;
use crate::{BakeError, Progress};
use glam::Vec3;
use kiln_scene::Scene;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One normal-map bake: where it writes, what it reads and how. The manifest's
/// `settings` record this struct field for field.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NormalJob {
    /// The normal map (.png); the manifest goes beside it as `<stem>.bake.json`.
    pub out: PathBuf,
    /// Bits per channel of the PNG (8 or 16).
    pub bits: u32,
    pub source: Source,
}

/// Where the detail comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    Height(HeightJob),
    Mesh(MeshJob),
    Procedural(ProceduralJob),
}

/// A procedural height field evaluated at every texel (docs/CONVENTIONS.md,
/// "Procedural height sources").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProceduralJob {
    pub generator: procedural::Generator,
    /// Width and height of the map.
    pub resolution: u32,
    /// Samples per texel on a k×k grid (1, 4, 9, …): the map of the box-filtered height.
    pub samples: u32,
    /// World units spanned by the map's width and height.
    pub size: f32,
    /// World units of a height of 1.0.
    pub height_scale: f32,
    /// Write DirectX-style green-down normals.
    pub y_down: bool,
    pub format: encode::Format,
    /// Also write renormalised MIP levels as `<stem>.mip<k>.png`.
    pub mips: bool,
    /// Also write the height itself: a 16-bit grey PNG (65535 = 1.0) or an EXR (R = G = B = h).
    pub height_out: Option<PathBuf>,
}

impl ProceduralJob {
    fn validate(&self) -> Result<(), BakeError> {
        if self.resolution == 0 || self.resolution > crate::texel::MAX_RESOLUTION {
            return Err(BakeError::setting(
                "resolution",
                format!("must be 1..={}, got {}", crate::texel::MAX_RESOLUTION, self.resolution),
            ));
        }
        let k = self.samples.isqrt();
        if self.samples == 0 || k * k != self.samples || k > 16 {
            return Err(BakeError::setting(
                "samples",
                format!(
                    "must be a square number of samples per texel (a k×k grid: 1, 4, 9, … 256), got {}",
                    self.samples
                ),
            ));
        }
        height::HeightSettings {
            size: self.size,
            height_scale: self.height_scale,
            ..Default::default()
        }
        .validate()?;
        if let Some(p) = &self.height_out {
            let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
            if !matches!(ext.as_deref(), Some("png" | "exr")) {
                return Err(BakeError::setting(
                    "height_out",
                    format!("{}: must end in .png (16-bit grey) or .exr", p.display()),
                ));
            }
        }
        Ok(())
    }
}

/// A height map turned into a normal map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeightJob {
    pub height: PathBuf,
    pub channel: encode::Channel,
    pub settings: height::HeightSettings,
    pub format: encode::Format,
    /// Also write renormalised MIP levels as `<stem>.mip<k>.png`.
    pub mips: bool,
}

/// A high-poly baked onto a low-poly's TEXCOORD_0 layout.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct MeshJob {
    pub high: PathBuf,
    pub low: PathBuf,
    pub cage: Option<PathBuf>,
    pub settings: mesh::MeshSettings,
    /// Write DirectX-style green-down tangent-space normals.
    pub y_down: bool,
    /// Also write signed displacement (world units) as this EXR.
    pub height_out: Option<PathBuf>,
    /// Also write ambient occlusion as this 8-bit PNG.
    pub ao_out: Option<PathBuf>,
    /// Also write the miss mask (255 where no high-poly surface was found) as this PNG.
    pub miss_mask: Option<PathBuf>,
    /// Also write the low-poly with its TANGENTs as `<out stem>.gltf/.bin`.
    pub write_mesh: bool,
}

/// A high → low bake's settings as its parts record them: the job but its
/// `out`, which the merge is given.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct NormalPartSettings {
    pub bits: u32,
    pub mesh: MeshJob,
}

/// What a job did.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// The outputs already match the inputs and settings; nothing was written.
    UpToDate,
    Baked {
        /// Every file written, the manifest last.
        files: Vec<PathBuf>,
        /// One line on the result ("512×512 texels", rays, misses).
        summary: String,
        warnings: Vec<String>,
    },
}

/// The bake's files, not yet written.
struct Files {
    files: Vec<(PathBuf, Vec<u8>)>,
    /// The input files the bake read, hashed as read.
    read: Vec<kiln_scene::SourceFile>,
    summary: String,
    warnings: Vec<String>,
}

impl NormalJob {
    /// `<out stem>`, for sibling outputs.
    fn stem(&self) -> String {
        self.out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "normal".into())
    }

    fn sibling(&self, name: String) -> PathBuf {
        self.out.with_file_name(name)
    }

    /// The incremental-rebake manifest, `<out stem>.bake.json` beside the map.
    pub fn manifest_path(&self) -> PathBuf {
        self.sibling(format!("{}.bake.json", self.stem()))
    }

    fn png(&self, w: usize, h: usize, n: &[Vec3], format: encode::Format) -> Result<Vec<u8>, BakeError> {
        encode::png_bytes(w, h, n, self.bits, format).map_err(|e| out_err(&self.out, e))
    }

    /// Run the job: validate, skip when up to date (unless `force`), bake, and
    /// write every output and the manifest all or nothing.
    pub fn run(&self, force: bool, progress: &dyn Progress) -> Result<Outcome, BakeError> {
        self.run_texels(force, None, progress)
    }

    /// Shard `shard` of a high → low bake (see [`crate::lightmap::shard`]): the
    /// texels it owns, as a part for [`NormalJob::merge`] (not written).
    pub fn bake_shard(&self, shard: Shard, progress: &dyn Progress) -> Result<mesh::NormalPart, BakeError> {
        let Source::Mesh(m) = &self.source else {
            return Err(BakeError::setting(
                "shard",
                "splits high → low bakes (--high/--low) only: a height or procedural map is one cheap pass over its pixels",
            ));
        };
        self.check_bits()?;
        let scenes = m.load()?;
        let s = m.bake_settings();
        let which = mesh::Texels::Shard(shard);
        match mesh::bake_scoped(&scenes.high, &scenes.low, scenes.cage.as_ref(), &s, which, progress)? {
            mesh::Scoped::Part {
                texels,
                covered,
                trace_s,
            } => {
                let totals = PartRecord {
                    shard,
                    texels: 0,
                    covered_texels: covered,
                    extra_rays: 0,
                    cache_samples: 0,
                    trace_s,
                };
                let settings = NormalPartSettings {
                    bits: self.bits,
                    mesh: m.clone(),
                };
                Ok(Part::from_results(
                    shard,
                    &m.low,
                    settings,
                    &scenes.inputs(),
                    &[texels],
                    None,
                    totals,
                ))
            }
            mesh::Scoped::Bake(_) => Err(BakeError::Merge("internal error: a shard gave a whole bake".into())),
        }
    }

    /// The bake the shards `parts` add up to, written to `out` (with the
    /// outputs the shards' flags named) byte for byte as one process writes it,
    /// after checking that they are one bake's shards of the scenes as they are.
    pub fn merge(out: PathBuf, parts: &[mesh::NormalPart], progress: &dyn Progress) -> Result<Outcome, BakeError> {
        let s = part::check(parts)?;
        let job = NormalJob {
            out,
            bits: s.bits,
            source: Source::Mesh(s.mesh.clone()),
        };
        job.run_texels(true, Some(parts), progress)
    }

    fn check_bits(&self) -> Result<(), BakeError> {
        match self.bits {
            8 | 16 => Ok(()),
            b => Err(BakeError::setting("bits", format!("must be 8 or 16, got {b}"))),
        }
    }

    /// [`Self::run`], or with `parts` a merge of them.
    fn run_texels(
        &self,
        force: bool,
        parts: Option<&[mesh::NormalPart]>,
        progress: &dyn Progress,
    ) -> Result<Outcome, BakeError> {
        self.check_bits()?;
        let settings = serde_json::to_value(self).map_err(|e| out_err(&self.out, e))?;
        let manifest_path = self.manifest_path();
        let current = |inputs: &[manifest::Input]| {
            !force
                && manifest::read(&manifest_path)
                    .is_some_and(|m| m.is_current(&manifest_path, Kind::Normal, None, &settings, inputs))
        };
        let mut out = match &self.source {
            Source::Height(h) => {
                h.settings.validate()?;
                if current(&manifest::inputs_now(std::slice::from_ref(&h.height))) {
                    return Ok(Outcome::UpToDate);
                }
                self.bake_height(h)?
            }
            Source::Mesh(m) => {
                let scenes = m.load()?;
                let read = scenes.inputs();
                if let Some(parts) = parts {
                    part::check_inputs(parts, &read)?;
                } else if current(&read.iter().map(manifest::Input::from).collect::<Vec<_>>()) {
                    return Ok(Outcome::UpToDate);
                }
                let which = parts.map_or(mesh::Texels::All, mesh::Texels::Merged);
                let mut out = self.bake_mesh(m, &scenes, which, progress)?;
                out.read = read;
                out
            }
            Source::Procedural(p) => {
                p.validate()?;
                if current(&[]) {
                    return Ok(Outcome::UpToDate);
                }
                self.bake_procedural(p)?
            }
        };
        let dir = manifest_path.parent().unwrap_or(Path::new(""));
        let mut record = Manifest::new(
            Kind::Normal,
            None,
            settings,
            out.read.iter().map(manifest::Input::from).collect(),
            Summary {
                summary: out.summary.clone(),
            },
        );
        let name = manifest_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        record.list_files(
            out.files
                .iter()
                .map(|(p, b)| (manifest::file_entry(dir, p), b.as_slice())),
            &name,
        );
        let json = record.to_json().map_err(|e| out_err(&manifest_path, e))?;
        out.files.push((manifest_path, json));
        crate::io::write_all_or_nothing(&out.files)?;
        Ok(Outcome::Baked {
            files: out.files.into_iter().map(|(p, _)| p).collect(),
            summary: out.summary,
            warnings: out.warnings,
        })
    }

    /// Height → normals (and MIP levels).
    fn bake_height(&self, h: &HeightJob) -> Result<Files, BakeError> {
        let (map, _step, source) = encode::load_height(&h.height, h.channel)?;
        let normals = height::height_to_normals(&map, &h.settings);
        Ok(Files {
            files: self.normal_files(map.width, map.height, normals, h.format, h.mips)?,
            summary: format!("{}×{} texels", map.width, map.height),
            warnings: Vec::new(),
            read: vec![source],
        })
    }

    /// The map and, with `mips`, its renormalised MIP levels down to 1×1.
    fn normal_files(
        &self,
        w: usize,
        h: usize,
        normals: Vec<Vec3>,
        format: encode::Format,
        mips: bool,
    ) -> Result<Vec<(PathBuf, Vec<u8>)>, BakeError> {
        let mut files = vec![(self.out.clone(), self.png(w, h, &normals, format)?)];
        if mips {
            let (mut w, mut ht, mut level) = (w, h, normals);
            let mut k = 1;
            while w > 1 || ht > 1 {
                let (w2, h2, next) = encode::downsample(w, ht, &level);
                let path = self.sibling(format!("{}.mip{k}.png", self.stem()));
                files.push((path, self.png(w2, h2, &next, format)?));
                (w, ht, level, k) = (w2, h2, next, k + 1);
            }
        }
        Ok(files)
    }

    /// Formula → heights and exact gradients → normals (and the height, and MIP levels).
    fn bake_procedural(&self, p: &ProceduralJob) -> Result<Files, BakeError> {
        let field = procedural::Field::new(&p.generator);
        let r = p.resolution as usize;
        let baked = procedural::bake(&field, r, p.samples.isqrt() as usize);
        let normals = procedural::normals(&baked.gradients, p.size as f64, p.height_scale as f64, p.y_down);
        let mut files = self.normal_files(r, r, normals, p.format, p.mips)?;
        if let Some(hp) = &p.height_out {
            let is_exr = hp.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr"));
            let bytes = if is_exr {
                let rgba: Vec<[f32; 4]> = baked.heights.iter().map(|&h| [h, h, h, 1.0]).collect();
                image::exr_bytes(p.resolution, p.resolution, &rgba)
            } else {
                let grey: Vec<u16> = baked
                    .heights
                    .iter()
                    .map(|&h| (h.clamp(0.0, 1.0) * 65535.0).round() as u16)
                    .collect();
                image::png16_grey_bytes(p.resolution, p.resolution, grey)
            }
            .map_err(|e| out_err(hp, e))?;
            files.push((hp.clone(), bytes));
        }
        let (lo, hi) = baked
            .heights
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &h| (a.min(h), b.max(h)));
        Ok(Files {
            files,
            summary: format!("{r}×{r} texels, {} samples each, height {lo:.3}..{hi:.3}", p.samples),
            warnings: p
                .generator
                .aliasing(p.resolution, p.samples.isqrt())
                .into_iter()
                .collect(),
            read: Vec::new(),
        })
    }

    /// High → low: the normal map and every extra output asked for.
    fn bake_mesh(
        &self,
        m: &MeshJob,
        scenes: &MeshScenes,
        which: mesh::Texels,
        progress: &dyn Progress,
    ) -> Result<Files, BakeError> {
        let s = m.bake_settings();
        let mut b = match mesh::bake_scoped(&scenes.high, &scenes.low, scenes.cage.as_ref(), &s, which, progress)? {
            mesh::Scoped::Bake(b) => b,
            mesh::Scoped::Part { .. } => return Err(BakeError::Merge("internal error: a bake gave a part".into())),
        };
        if m.y_down && s.space == mesh::Space::Tangent {
            b.normals.iter_mut().for_each(|n| n.y = -n.y);
        }
        let r = b.size as usize;
        let mut files = vec![(self.out.clone(), self.png(r, r, &b.normals, encode::Format::Xyz)?)];
        let grey = |p: &Path, v: Vec<u8>| image::png_bytes(b.size, b.size, 1, v).map_err(|e| out_err(p, e));
        if let Some(p) = &m.miss_mask {
            files.push((
                p.clone(),
                grey(p, b.miss.iter().map(|&m| if m { 255 } else { 0 }).collect())?,
            ));
        }
        if let (Some(p), Some(d)) = (&m.height_out, &b.displacement) {
            let rgba: Vec<[f32; 4]> = d
                .iter()
                .zip(&b.covered)
                .map(|(v, c)| [*v, *v, *v, if *c { 1.0 } else { 0.0 }])
                .collect();
            files.push((
                p.clone(),
                image::exr_bytes(b.size, b.size, &rgba).map_err(|e| out_err(p, e))?,
            ));
        }
        if let (Some(p), Some(ao)) = (&m.ao_out, &b.ao) {
            let bytes: Vec<u8> = ao.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
            files.push((p.clone(), grey(p, bytes)?));
        }
        if m.write_mesh {
            files.extend(self.low_poly_files(&scenes.low, &b, s.space)?);
        }
        Ok(Files {
            files,
            summary: format!(
                "{r}×{r}, {} texels covered, {} missed, {} rays, max distance {:.4}",
                b.covered_count, b.miss_count, b.rays, b.max_distance
            ),
            warnings: b.warnings,
            read: Vec::new(),
        })
    }

    /// `--write-mesh`: the low-poly with the exact TANGENTs the map was baked in.
    fn low_poly_files(
        &self,
        low: &Scene,
        b: &mesh::MeshBake,
        space: mesh::Space,
    ) -> Result<Vec<(PathBuf, Vec<u8>)>, BakeError> {
        let map_name = self
            .out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let extras = gltf_fresh::Extras {
            tangents: Some(&b.tangents),
            normal_map_uri: (space == mesh::Space::Tangent).then_some(map_name.as_str()),
            ..Default::default()
        };
        let stem = self.stem();
        let (json, bin) = gltf_fresh::scene_gltf(low, &extras, &format!("{stem}.bin"))?;
        Ok(vec![
            (self.sibling(format!("{stem}.gltf")), json),
            (self.sibling(format!("{stem}.bin")), bin),
        ])
    }
}

/// The scenes of a high → low bake.
pub struct MeshScenes {
    pub high: Scene,
    pub low: Scene,
    pub cage: Option<Scene>,
}

impl MeshScenes {
    /// Every file the scenes read, high first, hashed as read.
    fn inputs(&self) -> Vec<kiln_scene::SourceFile> {
        [&self.high, &self.low]
            .into_iter()
            .chain(self.cage.as_ref())
            .flat_map(|s| s.files.iter().cloned())
            .collect()
    }
}

impl MeshJob {
    /// The mesh settings the bake runs with: displacement and AO only when
    /// their outputs are asked for.
    fn bake_settings(&self) -> mesh::MeshSettings {
        let mut s = self.settings.clone();
        s.displacement = self.height_out.is_some();
        s.ao_samples = if self.ao_out.is_some() { s.ao_samples.max(1) } else { 0 };
        s
    }

    fn load(&self) -> Result<MeshScenes, BakeError> {
        Ok(MeshScenes {
            high: kiln_scene::load(&self.high)?,
            low: kiln_scene::load(&self.low)?,
            cage: self.cage.as_deref().map(kiln_scene::load).transpose()?,
        })
    }
}

/// What a normal bake records in its manifest besides the common fields.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct Summary {
    pub summary: String,
}
