//! `kiln unwrap`: the layout stage alone, written as a glTF with pictures.

use super::lightmap::LayoutArgs;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct UnwrapArgs {
    /// Scene to unwrap (.gltf, .glb or .obj).
    pub scene: PathBuf,
    /// Output glTF; its .bin and <stem>.atlas-<i>.png pictures go beside it.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub layout: LayoutArgs,
    #[arg(long, short)]
    pub quiet: bool,
}

pub struct Outcome {
    pub args: UnwrapArgs,
    pub plan: kiln_bake::Plan,
    pub files: Vec<PathBuf>,
    pub seconds: f64,
}

pub fn run(a: UnwrapArgs) -> anyhow::Result<Outcome> {
    let t0 = std::time::Instant::now();
    let scene = kiln_scene::load(&a.scene)?;
    let plan = kiln_bake::plan_layout(&scene, &a.layout.settings())?;
    let files = kiln_bake::lightmap::output::write_unwrapped(plan.scene(&scene), &plan, &a.out)?;
    Ok(Outcome {
        args: a,
        plan,
        files,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
