//! `kiln merge`: shards' partial bakes → the bake one process would have written.

use super::RunArgs;
use super::lightmap::{Baked, Outcome};
use crate::progress::Bar;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct MergeArgs {
    /// Partial bakes written by `kiln bake lightmap --shard I/N --out PART`, one per shard, in any order.
    #[arg(required = true, value_name = "PART")]
    pub parts: Vec<PathBuf>,
    /// Output of the merged bake: the directory of a light-map bake (as `bake lightmap --out`), the normal
    /// map of a high → low bake (as `bake normal --out`); untouched when the parts are refused.
    #[arg(long)]
    pub out: PathBuf,
    /// Light-map parts: the scene, where it is not at the path the shards were given (relative to this
    /// directory).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

impl MergeArgs {
    /// The pool and reporting flags (the seed is the parts').
    fn run_args(&self) -> RunArgs {
        RunArgs {
            seed: 0,
            threads: self.threads,
            quiet: self.quiet,
        }
    }
}

/// What a merge wrote: a light-map bake, or a normal map.
pub enum Merged {
    Lightmap(Outcome),
    Normal(super::normal::Ran),
}

pub fn run(a: MergeArgs) -> anyhow::Result<Merged> {
    // Anything but a normal-map part goes the light-map way, whose reader says
    // what is wrong with it.
    let first = a.parts.first().and_then(|p| kiln_bake::lightmap::part::kind(p).ok());
    if first == Some(kiln_bake::io::manifest::Kind::NormalPart) {
        return merge_normal(a).map(Merged::Normal);
    }
    merge_lightmap(a).map(Merged::Lightmap)
}

/// Normal-map parts: the job they record writes its outputs, the map at --out.
fn merge_normal(a: MergeArgs) -> anyhow::Result<super::normal::Ran> {
    let t0 = Instant::now();
    if a.scene.is_some() {
        anyhow::bail!("--scene: normal-map parts record their --high and --low (and --cage) as the shards read them");
    }
    let parts = a
        .parts
        .iter()
        .map(|p| kiln_bake::lightmap::part::read(p))
        .collect::<Result<Vec<_>, _>>()?;
    let bar = Bar::new(a.quiet);
    let out = a.out.clone();
    let outcome = a
        .run_args()
        .in_pool(|| kiln_bake::normal::NormalJob::merge(out, &parts, &bar))?
        .0?;
    Ok(super::normal::Ran {
        out: a.out,
        outcome: super::normal::Done::Merged(parts.len(), outcome),
        seconds: t0.elapsed().as_secs_f64(),
        quiet: a.quiet,
    })
}

fn merge_lightmap(a: MergeArgs) -> anyhow::Result<Outcome> {
    let t0 = Instant::now();
    let parts = a
        .parts
        .iter()
        .map(|p| kiln_bake::lightmap::part::read(p))
        .collect::<Result<Vec<_>, _>>()?;
    // Settings, versions and shard indices first: a wrong set of parts fails
    // before the scene is read.
    kiln_bake::lightmap::part::check(&parts)?;
    let scene_path = a.scene.clone().unwrap_or_else(|| PathBuf::from(&parts[0].scene));
    let scene = kiln_scene::load(&scene_path)?;
    let import_s = t0.elapsed().as_secs_f64();
    let bar = Bar::new(a.quiet);
    let (bake, threads) = a
        .run_args()
        .in_pool(|| kiln_bake::lightmap::merge_parts(&scene, &parts, &bar))?;
    let bake = bake?;
    let _lock = kiln_scene::io::OutputLock::acquire(&a.out)?;
    let written = kiln_bake::lightmap::output::write(&scene, &bake, &a.out)?;
    Ok(Outcome::Baked(Box::new(Baked {
        scene: scene_path,
        settings: bake.settings.clone(),
        bake,
        written,
        threads,
        import_s,
        total_s: t0.elapsed().as_secs_f64(),
        quiet: a.quiet,
        merged: parts.len(),
    })))
}
