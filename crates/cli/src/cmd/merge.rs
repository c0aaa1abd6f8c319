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
    /// Output directory of the merged bake (as `bake lightmap --out`; untouched when the parts are refused).
    #[arg(long)]
    pub out: PathBuf,
    /// The scene, where it is not at the path the shards were given (relative to this directory).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn run(a: MergeArgs) -> anyhow::Result<Outcome> {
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
    let bar = Bar::new(a.run.quiet);
    let (bake, threads) = a
        .run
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
        quiet: a.run.quiet,
        merged: parts.len(),
    })))
}
