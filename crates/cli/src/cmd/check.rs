//! `kiln check`: exit 0 (all checks hold), 1 (a check failed) or 2 (unreadable).

use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct CheckArgs {
    /// Bake output directory (holding bake.json).
    pub dir: PathBuf,
    /// Scene to compare against (default: the path recorded in bake.json).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Largest acceptable estimated relative RMSE of the bake.
    #[arg(long, value_name = "E")]
    pub max_error: Option<f64>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: CheckArgs) -> ExitCode {
    match kiln_bake::lightmap::check::check(&a.dir, a.scene.as_deref(), a.max_error) {
        Err(e) => {
            crate::report::error(&format!("cannot check {}: {e}", a.dir.display()));
            ExitCode::from(2)
        }
        Ok(report) => {
            crate::report::check(&report, a.json);
            if report.ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
    }
}
