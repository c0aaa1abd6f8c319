//! `kiln bake normal`: flags → [`kiln_bake::normal::NormalJob`] → run.

use super::{RunArgs, ShardArgs};
use crate::progress::Bar;
use clap::Args;
use kiln_bake::lightmap::shard::Shard;
use kiln_bake::normal::{
    HeightJob, MeshJob, NormalJob, Outcome, ProceduralJob, Source, encode, height as nh, mesh as nm, procedural,
};
use std::path::PathBuf;

#[derive(Args)]
pub struct NormalArgs {
    /// Height map (.png 8/16-bit grey or RGB(A), or .exr) to turn into a normal map.
    #[arg(long, conflicts_with_all = ["high", "low", "cage"])]
    pub height: Option<PathBuf>,
    /// High-poly scene whose surface detail is baked.
    #[arg(long, requires = "low")]
    pub high: Option<PathBuf>,
    /// Low-poly scene whose TEXCOORD_0 layout receives the map.
    #[arg(long, requires = "high")]
    pub low: Option<PathBuf>,
    /// A tileable height field from a formula, NAME:KEY=VALUE,…: fbm:octaves=5,frequency=4,lacunarity=2,gain=0.5,seed=0
    /// | cells:count=32,seed=0 | bricks:rows=8,columns=4,mortar=0.05,bevel=0.02 | sine:fx=8,fy=8
    /// (docs/CONVENTIONS.md, "Procedural height sources").
    #[arg(
        long,
        value_name = "SPEC",
        value_parser = procedural::parse,
        conflicts_with_all = ["height", "high", "low", "cage", "kernel", "wrap", "channel", "space", "max_distance",
            "ao_out", "miss_mask", "write_mesh"]
    )]
    pub procedural: Option<procedural::Generator>,
    /// Output normal map (.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Height, procedural: world units spanned by the map.
    #[arg(long, default_value_t = 1.0)]
    pub size: f32,
    /// Height, procedural: world units of a height value of 1.0.
    #[arg(long, default_value_t = 1.0)]
    pub height_scale: f32,
    /// Height: derivative kernel.
    #[arg(long, value_enum, default_value = "accurate")]
    pub kernel: KernelArg,
    /// Height: edge handling (repeat = tileable).
    #[arg(long, value_enum, default_value = "repeat")]
    pub wrap: WrapArg,
    /// Height: channel of a colour height map.
    #[arg(long, value_enum, default_value = "r")]
    pub channel: ChannelArg,
    /// Height, procedural: `xy` writes a two-channel map (B = 0), Z reconstructed by the consumer.
    #[arg(long, value_enum, default_value = "xyz")]
    pub format: FormatArg,
    /// Height, procedural: also write renormalised MIP levels as <stem>.mip<k>.png.
    #[arg(long)]
    pub mips: bool,
    /// Write DirectX-style green-down normals (default: OpenGL, as glTF).
    #[arg(long)]
    pub y_down: bool,
    /// Bits per channel of the PNG.
    #[arg(long, default_value_t = 8, value_parser = parse_bits)]
    pub bits: u32,
    /// Mesh, procedural: width and height of the map.
    #[arg(long, default_value_t = 1024)]
    pub resolution: u32,
    /// Mesh: tangent (MikkTSpace) or object space.
    #[arg(long, value_enum, default_value = "tangent")]
    pub space: SpaceArg,
    /// Mesh: search distance along the low-poly normal, world units (default 5 % of the bounds diagonal).
    #[arg(long, conflicts_with = "cage")]
    pub max_distance: Option<f32>,
    /// Mesh: cage scene (the low-poly pushed outwards, same topology); rays go from it to the low-poly.
    #[arg(long)]
    pub cage: Option<PathBuf>,
    /// Mesh: rays per texel (default 4). Procedural: points per texel on a k×k grid, 1, 4, 9, …
    /// (default 1: the texel centre).
    #[arg(long)]
    pub samples: Option<u32>,
    /// Mesh: gutter texels filled around each chart.
    #[arg(long, default_value_t = 16)]
    pub padding: u32,
    /// Mesh: also write the low-poly with its TANGENT attribute as <out stem>.gltf/.bin.
    #[arg(long)]
    pub write_mesh: bool,
    /// Mesh: also write signed displacement along the low-poly normal (world units) as an EXR.
    /// Procedural: also write the height itself, .png (16-bit grey, 65535 = 1.0) or .exr.
    #[arg(long)]
    pub height_out: Option<PathBuf>,
    /// Mesh: also write ambient occlusion of the high-poly as an 8-bit PNG.
    #[arg(long)]
    pub ao_out: Option<PathBuf>,
    /// Mesh: AO rays per sample.
    #[arg(long, default_value_t = 32)]
    pub ao_samples: u32,
    /// Mesh: write the miss mask (255 where no high-poly surface was found) as a PNG.
    #[arg(long)]
    pub miss_mask: Option<PathBuf>,
    /// Bake even when the outputs are up to date with the inputs and settings (<out stem>.bake.json).
    #[arg(long)]
    pub force: bool,
    /// High → low only: bake shard I of N into the directory --out (see `bake lightmap --shard`).
    #[command(flatten)]
    pub shard: ShardArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

macro_rules! cli_enum {
    ($name:ident => $target:ty { $($variant:ident),* }) => {
        #[derive(Clone, Copy, clap::ValueEnum)]
        pub enum $name { $($variant),* }
        impl From<$name> for $target {
            fn from(v: $name) -> $target {
                match v { $($name::$variant => <$target>::$variant),* }
            }
        }
    };
}
cli_enum!(KernelArg => nh::Kernel { Accurate, Central, Sobel, Scharr });
cli_enum!(WrapArg => nh::Wrap { Repeat, Clamp });
cli_enum!(ChannelArg => encode::Channel { R, G, B, A });
cli_enum!(FormatArg => encode::Format { Xyz, Xy });
cli_enum!(SpaceArg => nm::Space { Tangent, Object });

fn parse_bits(s: &str) -> Result<u32, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        _ => Err(format!("'{s}': expected 8 or 16")),
    }
}

impl NormalArgs {
    /// The job these flags describe.
    pub fn job(&self) -> anyhow::Result<NormalJob> {
        let source = if let Some(generator) = &self.procedural {
            Source::Procedural(ProceduralJob {
                generator: generator.clone(),
                resolution: self.resolution,
                samples: self.samples.unwrap_or(1),
                size: self.size,
                height_scale: self.height_scale,
                y_down: self.y_down,
                format: self.format.into(),
                mips: self.mips,
                height_out: self.height_out.clone(),
            })
        } else if let Some(height) = &self.height {
            Source::Height(HeightJob {
                height: height.clone(),
                channel: self.channel.into(),
                settings: nh::HeightSettings {
                    size: self.size,
                    height_scale: self.height_scale,
                    kernel: self.kernel.into(),
                    wrap: self.wrap.into(),
                    y_down: self.y_down,
                },
                format: self.format.into(),
                mips: self.mips,
            })
        } else {
            let (Some(high), Some(low)) = (&self.high, &self.low) else {
                anyhow::bail!("give --height H, --procedural SPEC, or --high HIGH and --low LOW");
            };
            Source::Mesh(MeshJob {
                high: high.clone(),
                low: low.clone(),
                cage: self.cage.clone(),
                settings: nm::MeshSettings {
                    resolution: self.resolution,
                    space: self.space.into(),
                    max_distance: self.max_distance,
                    samples: self.samples.unwrap_or(4),
                    padding: self.padding,
                    seed: self.run.seed,
                    displacement: self.height_out.is_some(),
                    ao_samples: self.ao_samples,
                    ao_distance: None,
                },
                y_down: self.y_down,
                height_out: self.height_out.clone(),
                ao_out: self.ao_out.clone(),
                miss_mask: self.miss_mask.clone(),
                write_mesh: self.write_mesh,
            })
        };
        Ok(NormalJob {
            out: self.out.clone(),
            bits: self.bits,
            source,
        })
    }
}

pub struct Ran {
    pub out: PathBuf,
    pub outcome: Done,
    pub seconds: f64,
    pub quiet: bool,
}

/// What a `bake normal` (or a merge of its parts) did.
pub enum Done {
    Job(Outcome),
    /// `--shard`: one shard's part, written to the directory `out`.
    Part {
        shard: Shard,
        source: String,
        texels: usize,
        trace_s: f64,
    },
    /// `kiln merge` of this many parts.
    Merged(usize, Outcome),
}

pub fn run(a: NormalArgs) -> anyhow::Result<Ran> {
    let t0 = std::time::Instant::now();
    let job = a.job()?;
    let bar = Bar::new(a.run.quiet);
    let outcome = match a.shard.resolve()? {
        None => Done::Job(a.run.in_pool(|| job.run(a.force, &bar))?.0?),
        Some((shard, source)) => {
            let _lock = kiln_scene::io::OutputLock::acquire(&a.out)?;
            let part = a.run.in_pool(|| job.bake_shard(shard, &bar))?.0?;
            kiln_bake::lightmap::part::write(&part, &a.out)?;
            Done::Part {
                shard,
                source,
                texels: part.texels.len(),
                trace_s: part.record.trace_s,
            }
        }
    };
    Ok(Ran {
        out: a.out,
        outcome,
        seconds: t0.elapsed().as_secs_f64(),
        quiet: a.run.quiet,
    })
}
