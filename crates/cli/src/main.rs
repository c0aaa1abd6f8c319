//! `kiln`: parse the flags, run one library call per command, report, exit.
//!
//! One file per command's flags in [`cmd`]; everything the CLI prints is in
//! [`report`]. Library errors name settings fields; [`exit_error`] renders them
//! with the flag that sets the field.

mod cmd;
mod progress;
mod report;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "kiln",
    version,
    about = "Kiln: light-map and normal-map baker for real-time 3D"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bake maps for a scene.
    #[command(subcommand)]
    Bake(Bake),
    /// Generate texture coordinates and write the scene without baking: light-map UVs (TEXCOORD_1) with a
    /// picture of the charts, or with --project a planar, box, cylindrical or spherical mapping (TEXCOORD_0 or _1).
    Unwrap(cmd::unwrap::UnwrapArgs),
    /// Verify a committed light-map bake: complete, up to date with its scene, finite, covering every
    /// lightmapped primitive, under an error threshold. Exit 0 when all hold, 1 when a check fails,
    /// 2 when the bake or scene cannot be read.
    Check(cmd::check::CheckArgs),
    /// Join the partial bakes of `bake lightmap --shard I/N` (or `bake normal --high --low --shard I/N`) into
    /// the bake one process would have written (every file byte for byte; bake.json's timings aside), after
    /// checking that they are all the shards of one scene, settings and Kiln version.
    Merge(cmd::merge::MergeArgs),
    /// Render a picture of a bake with the runtime crate's wgpu pass (headless; software Vulkan or GL without a GPU).
    Preview(cmd::preview::PreviewArgs),
}

#[derive(Subcommand)]
enum Bake {
    /// Path-trace direct and indirect light into HDR light-map atlases.
    Lightmap(cmd::lightmap::LightmapArgs),
    /// Normal maps from a height map (--height) or from a high-poly mesh onto a low-poly's UVs (--high/--low).
    Normal(cmd::normal::NormalArgs),
}

/// Print a failed command's error, naming the flag where a setting was out of
/// range, and give the exit code.
fn exit_error(e: anyhow::Error) -> ExitCode {
    match e.downcast_ref::<kiln_bake::BakeError>() {
        Some(kiln_bake::BakeError::Setting { field, message }) => {
            report::error(&format!("invalid setting: {} {message}", cmd::flag(field)))
        }
        _ => report::error(&format!("{e:#}")),
    }
    ExitCode::FAILURE
}

fn main() -> ExitCode {
    // A panic inside a dependency that the libraries isolate becomes an error
    // naming the file; its backtrace is not for the user. Any other panic is a
    // Kiln bug and keeps the default report.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !kiln_scene::in_isolated_call() {
            default_hook(info)
        }
    }));
    let cli = Cli::parse();
    // Ctrl-C or a scheduler's SIGTERM during the swap of an output directory
    // waits for the swap: the directory is left as it was or complete.
    kiln_scene::io::defer_termination_during_writes();
    // Mesa's drivers print "XDG_RUNTIME_DIR is invalid or not set" to stderr when
    // it is missing (CI, containers, ssh): give `kiln preview` a private one, made
    // here before any thread starts and removed when it is done.
    let runtime_dir = match &cli.command {
        Command::Preview(_) => private_runtime_dir(),
        _ => None,
    };
    let result = match cli.command {
        Command::Bake(Bake::Lightmap(a)) => cmd::lightmap::run(a).map(|o| report::lightmap(&o)),
        Command::Bake(Bake::Normal(a)) => cmd::normal::run(a).map(|o| report::normal(&o)),
        Command::Unwrap(a) => cmd::unwrap::run(a).map(|o| report::unwrap(&o)),
        Command::Merge(a) => cmd::merge::run(a).map(|o| match o {
            cmd::merge::Merged::Lightmap(o) => report::lightmap(&o),
            cmd::merge::Merged::Normal(r) => report::normal(&r),
        }),
        Command::Check(a) => return cmd::check::run(a),
        Command::Preview(a) => cmd::preview::run(a).map(|o| report::preview(&o)),
    };
    if let Some(d) = runtime_dir {
        let _ = std::fs::remove_dir(d);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => exit_error(e),
    }
}

/// When XDG_RUNTIME_DIR is unset or not a directory: a new empty 0700 directory
/// under the temp dir, set as XDG_RUNTIME_DIR for this process. Returns it so it
/// can be removed at exit; None when the variable was fine (or nothing could be made).
#[cfg(unix)]
fn private_runtime_dir() -> Option<std::path::PathBuf> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir()) {
        return None;
    }
    let dir = std::env::temp_dir().join(format!("kiln-runtime-{}", std::process::id()));
    std::fs::create_dir(&dir).ok()?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).ok()?;
    // SAFETY: called from main before any other thread exists (clap parsing is
    // single-threaded and no pool has been built yet).
    unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    Some(dir)
}

#[cfg(not(unix))]
fn private_runtime_dir() -> Option<std::path::PathBuf> {
    None
}
