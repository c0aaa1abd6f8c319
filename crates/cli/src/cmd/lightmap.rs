//! `kiln bake lightmap`: flags → [`kiln_bake::LightmapSettings`] → bake → write.

use super::{RunArgs, ShardArgs, parse_rgb};
use crate::progress::Bar;
use clap::Args;
use kiln_bake::io::compact::Encoding;
use kiln_bake::lightmap::directional::Directional;
use kiln_bake::lightmap::lights::MixedMode;
use kiln_bake::lightmap::settings::Packing;
use kiln_bake::lightmap::shard::Shard;
use kiln_bake::{Estimator, Indirect, LightmapSettings};
use kiln_scene::LightMode;
use std::path::PathBuf;
use std::time::Instant;

/// Light-map layout flags shared by `bake lightmap` and `unwrap`.
#[derive(Args)]
pub struct LayoutArgs {
    /// Atlas width and height in texels.
    #[arg(long, default_value_t = 512)]
    pub resolution: u32,
    /// Generated light-map UVs: texels per world unit (default: fit into --resolution, or the authored
    /// layouts' density in a scene that has some).
    #[arg(long)]
    pub texel_density: Option<f32>,
    /// Generated light-map UVs at a --texel-density: largest atlas side; more atlases when needed.
    #[arg(long, default_value_t = 4096)]
    pub max_resolution: u32,
    /// Texels between charts of generated layouts and around copied instance layouts.
    #[arg(long, default_value_t = 2)]
    pub padding: u32,
    /// Also repack authored TEXCOORD_1 islands at uniform density.
    #[arg(long)]
    pub repack: bool,
    /// How generated layouts pack their charts: `shape` nests each chart's outline into the others'
    /// (densest); `fast` packs rows (an order of magnitude faster with thousands of charts, about a
    /// tenth less texel density).
    #[arg(long, value_enum, default_value_t = PackingArg::Shape)]
    pub packing: PackingArg,
}

/// `--packing` values (kiln_bake::lightmap::settings::Packing).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PackingArg {
    Shape,
    Fast,
}

impl LayoutArgs {
    pub fn settings(&self) -> LightmapSettings {
        LightmapSettings {
            resolution: self.resolution,
            texel_density: self.texel_density,
            max_resolution: self.max_resolution,
            padding: self.padding,
            repack: self.repack,
            packing: match self.packing {
                PackingArg::Shape => Packing::Shape,
                PackingArg::Fast => Packing::Fast,
            },
            ..Default::default()
        }
    }
}

#[derive(Args)]
pub struct LightmapArgs {
    /// Scene to bake (.gltf, .glb or .obj).
    pub scene: PathBuf,
    /// Output directory (created; replaced atomically when it holds an earlier bake).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub layout: LayoutArgs,
    /// Also write a picture of each atlas's charts (DIR/atlas-<i>.png).
    #[arg(long)]
    pub atlas_picture: bool,
    /// Bake even when DIR already holds this bake of the unchanged scene and settings.
    #[arg(long)]
    pub force: bool,
    /// Paths per texel (the cap with --target-error).
    #[arg(long, default_value_t = 256)]
    pub samples: u32,
    /// Adaptive sampling: aim for an estimated relative RMSE of E over the bake (e.g. 0.05),
    /// spending paths where texels are noisy.
    #[arg(long, value_name = "E")]
    pub target_error: Option<f32>,
    /// Adaptive sampling: paths every texel traces first.
    #[arg(long, default_value_t = 32, requires = "target_error")]
    pub min_samples: u32,
    /// Bake light maps only for these nodes (by name); the whole scene still occludes and bounces light.
    #[arg(long, num_args = 1.., value_name = "NAME")]
    pub only: Vec<String>,
    /// Indirect bounces (0 = direct light only).
    #[arg(long, default_value_t = 3)]
    pub bounces: u32,
    /// Constant sky radiance, linear RGB.
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0", conflicts_with = "sky_map")]
    pub sky: [f32; 3],
    /// Equirectangular sky (.exr or .hdr); see docs/CONVENTIONS.md for its orientation.
    #[arg(long)]
    pub sky_map: Option<PathBuf>,
    /// Denoise each atlas within its charts after tracing (edge-avoiding à-trous, guided by
    /// normal, position and each texel's noise); off keeps the estimate as traced.
    #[arg(long, value_enum, default_value = "on")]
    pub denoise: Switch,
    /// How indirect light is estimated: `cache` gathers bounces in passes from the previous
    /// pass's light maps; `path` traces every sample to its end (unbiased: reference bakes).
    #[arg(long, value_enum, default_value = "cache")]
    pub estimator: EstimatorArg,
    /// Where the last pass traces indirect light: `dense` at every texel; `sparse` at
    /// sites --indirect-spacing texels apart (more samples each, refined where checks
    /// between them disagree), interpolated within each chart over a constrained Delaunay
    /// triangulation; direct light and shadows stay per texel (docs/CONVENTIONS.md).
    #[arg(long, value_enum, default_value = "dense")]
    pub indirect: IndirectArg,
    /// Texels between sparse indirect sites (2..=16).
    #[arg(long, value_name = "N", default_value_t = kiln_bake::lightmap::sparse::DEFAULT_SPACING)]
    pub indirect_spacing: u32,
    /// Spread each texel's samples over its square (the part its chart covers, outside
    /// geometry): box-filtered texels, antialiased shadow and contact edges; off samples
    /// every path from the texel's one sample point.
    #[arg(long, value_enum, default_value = "on")]
    pub footprint: Switch,
    /// Stitch light-map seams: where a smooth surface is cut into two charts, the
    /// texels along the cut move (least squares) so that both sides' bilinear lookups
    /// agree; off leaves every texel as traced and dilated (docs/CONVENTIONS.md).
    #[arg(long, value_enum, default_value = "on")]
    pub seams: Switch,
    /// Directional light maps, so normal maps answer to baked light: `mono-sh` adds
    /// lightmap-<i>-dir.exr with one L1 vector of the luminance, `sh` one per colour
    /// channel (three layers); `none` writes the light maps alone; `auto` is mono-sh
    /// when a light-mapped material has a normal map, else none (docs/CONVENTIONS.md).
    #[arg(long, value_enum, default_value = "auto")]
    pub directional: DirectionalArg,
    /// Atlas encodings: the EXR is always written (the source of truth); `rgbm` adds an
    /// 8-bit RGBA PNG (three.js RGBMLoader), `ktx2` a KTX 2.0 RGBA16F copy. Comma-separated.
    #[arg(long = "encoding", value_enum, value_delimiter = ',', default_value = "exr")]
    pub encodings: Vec<EncodingArg>,
    /// A light's bake mode, by its name (repeatable), over its node's extras.kiln.mode:
    /// `baked` (direct and indirect in the light map), `mixed` (indirect only: the runtime
    /// draws its direct light with a shadow map) or `realtime` (not baked).
    #[arg(long = "light-mode", value_name = "NAME=MODE", value_parser = parse_light_mode)]
    pub light_modes: Vec<(String, LightMode)>,
    /// What mixed lights leave in the bake: `baked-indirect` their indirect light;
    /// `shadowmask` also each texel's unoccluded fraction of up to 4 mixed lights in
    /// shadowmask-<i>.png (one channel per light).
    #[arg(long, value_enum, default_value = "baked-indirect")]
    pub mixed: MixedArg,
    /// Also bake light probes (probes.json): SH L2 of the light arriving on a grid
    /// over the scene, for objects without light maps (docs/CONVENTIONS.md).
    #[arg(long)]
    pub probes: bool,
    /// Probe grid spacing in scene units (default: the scene's largest extent / 8).
    #[arg(long, value_name = "S", requires = "probes", allow_hyphen_values = true)]
    pub probe_spacing: Option<f32>,
    /// Directions traced per probe.
    #[arg(long, value_name = "N", default_value_t = 1024)]
    pub probe_samples: u32,
    /// Bake a reflection probe at this point (repeatable): a GGX-prefiltered HDR cube
    /// map in reflection-<i>.ktx2, listed in reflections.json; the face size is
    /// --reflection-size unless given; after @, the world box [min, max] its
    /// reflections are parallax-corrected against. Nodes with extras.kiln.probe =
    /// "reflection" are baked too (docs/CONVENTIONS.md, "Reflection probes").
    #[arg(long = "reflection-probe", value_name = "X,Y,Z[,SIZE][@BOX]", value_parser = parse_reflection_probe, allow_hyphen_values = true)]
    pub reflection_probes: Vec<kiln_bake::lightmap::reflection::ReflectionProbeSpec>,
    /// Face size of reflection probes that give none, in texels [default: 128].
    #[arg(long, value_name = "N")]
    pub reflection_size: Option<u32>,
    /// Rays per reflection-probe texel, spread over its square [default: 4].
    #[arg(long, value_name = "N")]
    pub reflection_samples: Option<u32>,
    #[command(flatten)]
    pub shard: ShardArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

impl LightmapArgs {
    pub fn settings(&self) -> LightmapSettings {
        LightmapSettings {
            atlas_picture: self.atlas_picture,
            samples: self.samples,
            bounces: self.bounces,
            sky: self.sky,
            sky_map: self.sky_map.clone(),
            seed: self.run.seed,
            target_error: self.target_error,
            min_samples: self.min_samples,
            only: self.only.clone(),
            denoise: self.denoise == Switch::On,
            footprint: self.footprint == Switch::On,
            seams: self.seams == Switch::On,
            directional: match self.directional {
                DirectionalArg::Auto => Directional::Auto,
                DirectionalArg::None => Directional::None,
                DirectionalArg::MonoSh => Directional::MonoSh,
                DirectionalArg::Sh => Directional::Sh,
            },
            estimator: match self.estimator {
                EstimatorArg::Path => Estimator::Path,
                EstimatorArg::Cache => Estimator::Cache,
            },
            indirect: match self.indirect {
                IndirectArg::Dense => Indirect::Dense,
                IndirectArg::Sparse => Indirect::Sparse {
                    spacing: self.indirect_spacing,
                },
            },
            encodings: {
                let mut e: Vec<Encoding> = self
                    .encodings
                    .iter()
                    .filter_map(|e| match e {
                        EncodingArg::Exr => None,
                        EncodingArg::Rgbm => Some(Encoding::Rgbm),
                        EncodingArg::Ktx2 => Some(Encoding::Ktx2),
                    })
                    .collect();
                e.sort();
                e.dedup();
                e
            },
            light_modes: self.light_modes.clone(),
            mixed: match self.mixed {
                MixedArg::BakedIndirect => MixedMode::BakedIndirect,
                MixedArg::Shadowmask => MixedMode::Shadowmask,
            },
            probes: self.probes.then_some(kiln_bake::lightmap::probes::ProbeSettings {
                spacing: self.probe_spacing,
                samples: self.probe_samples,
            }),
            reflections: self.reflections(),
            ..self.layout.settings()
        }
    }
}

impl LightmapArgs {
    /// The reflection-probe settings when any flag names them; None leaves the
    /// scene's probe nodes to the defaults.
    fn reflections(&self) -> Option<kiln_bake::lightmap::reflection::ReflectionSettings> {
        let any =
            !self.reflection_probes.is_empty() || self.reflection_size.is_some() || self.reflection_samples.is_some();
        let d = kiln_bake::lightmap::reflection::ReflectionSettings::default();
        any.then(|| kiln_bake::lightmap::reflection::ReflectionSettings {
            probes: self.reflection_probes.clone(),
            size: self.reflection_size.unwrap_or(d.size),
            samples: self.reflection_samples.unwrap_or(d.samples),
        })
    }
}

/// `--reflection-probe X,Y,Z[,SIZE][@MINX,MINY,MINZ,MAXX,MAXY,MAXZ]`.
fn parse_reflection_probe(s: &str) -> Result<kiln_bake::lightmap::reflection::ReflectionProbeSpec, String> {
    let numbers = |t: &str, n: usize| -> Result<Vec<f32>, String> {
        let v: Vec<&str> = t.split(',').map(str::trim).collect();
        if v.len() != n {
            return Err(format!("'{t}': expected {n} comma-separated numbers"));
        }
        v.iter()
            .map(|x| {
                x.parse::<f32>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("'{x}': expected a finite number"))
            })
            .collect()
    };
    let (point, bounds) = match s.split_once('@') {
        Some((p, b)) => (p, Some(b)),
        None => (s, None),
    };
    let parts: Vec<&str> = point.split(',').map(str::trim).collect();
    if parts.len() != 3 && parts.len() != 4 {
        return Err(format!(
            "'{s}': expected X,Y,Z or X,Y,Z,SIZE, then optionally @MINX,MINY,MINZ,MAXX,MAXY,MAXZ"
        ));
    }
    let p = numbers(&parts[..3].join(","), 3)?;
    let size = match parts.get(3) {
        Some(v) => Some(
            v.parse::<u32>()
                .map_err(|_| format!("'{v}': expected a face size in texels"))?,
        ),
        None => None,
    };
    let parallax_box = match bounds {
        Some(b) => {
            let v = numbers(b, 6)?;
            Some([[v[0], v[1], v[2]], [v[3], v[4], v[5]]])
        }
        None => None,
    };
    Ok(kiln_bake::lightmap::reflection::ReflectionProbeSpec {
        position: [p[0], p[1], p[2]],
        size,
        parallax_box,
    })
}

/// `--light-mode NAME=MODE`.
fn parse_light_mode(s: &str) -> Result<(String, LightMode), String> {
    let (name, mode) = s
        .rsplit_once('=')
        .ok_or_else(|| format!("'{s}': expected NAME=MODE (MODE: baked, mixed or realtime)"))?;
    let mode = LightMode::parse(mode.trim()).ok_or_else(|| format!("'{mode}': expected baked, mixed or realtime"))?;
    Ok((name.to_string(), mode))
}

/// `--mixed` values (kiln_bake::lightmap::lights::MixedMode).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MixedArg {
    BakedIndirect,
    Shadowmask,
}

/// `--estimator` values (kiln_bake::Estimator).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorArg {
    Path,
    Cache,
}

/// `--indirect` values (kiln_bake::Indirect).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IndirectArg {
    Dense,
    Sparse,
}

/// `--directional` values (kiln_bake::lightmap::directional::Directional).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DirectionalArg {
    Auto,
    None,
    MonoSh,
    Sh,
}

/// `--encoding` values (kiln_bake::io::compact::Encoding, and the EXR).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EncodingArg {
    Exr,
    Rgbm,
    Ktx2,
}

/// An on/off flag value.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    On,
    Off,
}

/// What a `bake lightmap` run did.
pub enum Outcome {
    UpToDate { out: PathBuf, quiet: bool },
    Baked(Box<Baked>),
    Part(Box<PartBaked>),
}

/// A shard's partial bake, written.
pub struct PartBaked {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub shard: Shard,
    /// Where the shard came from (`--shard I/N`, or the scheduler's variables).
    pub source: String,
    pub texels: usize,
    pub trace_s: f64,
    pub threads: usize,
    pub total_s: f64,
    pub quiet: bool,
}

pub struct Baked {
    pub scene: PathBuf,
    pub settings: LightmapSettings,
    pub bake: kiln_bake::LightmapBake,
    pub written: kiln_bake::lightmap::output::Written,
    pub threads: usize,
    pub import_s: f64,
    pub total_s: f64,
    pub quiet: bool,
    /// Parts a `kiln merge` joined (0: one process baked it all).
    pub merged: usize,
}

pub fn run(a: LightmapArgs) -> anyhow::Result<Outcome> {
    if let Some(shard) = a.shard.resolve()? {
        return run_shard(a, shard);
    }
    let settings = a.settings();
    let t0 = Instant::now();
    // One kiln at a time per output directory: a second one stops here, clearly.
    let _lock = kiln_scene::io::OutputLock::acquire(&a.out)?;
    let scene = kiln_scene::load(&a.scene)?;
    let import_s = t0.elapsed().as_secs_f64();
    if !a.force && kiln_bake::lightmap::output::up_to_date(&scene, &settings, &a.out) {
        return Ok(Outcome::UpToDate {
            out: a.out,
            quiet: a.run.quiet,
        });
    }
    let bar = Bar::new(a.run.quiet);
    let (bake, threads) = a.run.in_pool(|| kiln_bake::bake_lightmap(&scene, &settings, &bar))?;
    let bake = bake?;
    let written = kiln_bake::lightmap::output::write(&scene, &bake, &a.out)?;
    Ok(Outcome::Baked(Box::new(Baked {
        scene: a.scene,
        settings,
        bake,
        written,
        threads,
        import_s,
        total_s: t0.elapsed().as_secs_f64(),
        quiet: a.run.quiet,
        merged: 0,
    })))
}

/// `--shard`: bake one shard's texels and write its partial bake (always: a part
/// is cheap to redo and a rerun writes the same bytes).
fn run_shard(a: LightmapArgs, (shard, source): (Shard, String)) -> anyhow::Result<Outcome> {
    let settings = a.settings();
    let t0 = Instant::now();
    let _lock = kiln_scene::io::OutputLock::acquire(&a.out)?;
    let scene = kiln_scene::load(&a.scene)?;
    let bar = Bar::new(a.run.quiet);
    let (part, threads) = a
        .run
        .in_pool(|| kiln_bake::lightmap::bake_shard(&scene, &settings, shard, &bar))?;
    let part = part?;
    kiln_bake::lightmap::part::write(&part, &a.out)?;
    Ok(Outcome::Part(Box::new(PartBaked {
        scene: a.scene,
        out: a.out,
        shard,
        source,
        texels: part.texels.len(),
        trace_s: part.record.trace_s,
        threads,
        total_s: t0.elapsed().as_secs_f64(),
        quiet: a.run.quiet,
    })))
}
