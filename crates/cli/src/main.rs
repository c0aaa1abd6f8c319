//! `kiln`: thin glue from flags to the library's params structs.

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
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
}

#[derive(Subcommand)]
enum Bake {
    /// Path-trace direct and indirect light into HDR light-map atlases.
    Lightmap(LightmapArgs),
}

#[derive(Args)]
struct LightmapArgs {
    /// Scene to bake (.gltf, .glb or .obj).
    scene: PathBuf,
    /// Output directory (created; replaced atomically when it holds an earlier bake).
    #[arg(long)]
    out: PathBuf,
    /// Atlas width and height in texels.
    #[arg(long, default_value_t = 512)]
    resolution: u32,
    /// Paths per texel.
    #[arg(long, default_value_t = 256)]
    samples: u32,
    /// Indirect bounces (0 = direct light only).
    #[arg(long, default_value_t = 3)]
    bounces: u32,
    /// Constant sky radiance, linear RGB.
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0", conflicts_with = "sky_map")]
    sky: [f32; 3],
    /// Equirectangular sky (.exr or .hdr); see docs/CONVENTIONS.md for its orientation.
    #[arg(long)]
    sky_map: Option<PathBuf>,
    /// Seed of the sample sequences: same seed, same bits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    quiet: bool,
}

fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e} in '{s}'"))?;
    match v.as_slice() {
        [r, g, b] if v.iter().all(|x| x.is_finite() && *x >= 0.0) => Ok([*r, *g, *b]),
        [_, _, _] => Err(format!("'{s}': components must be finite and non-negative")),
        _ => Err(format!("'{s}': expected R,G,B")),
    }
}

/// indicatif bar for the tracing stage, shown only on a terminal.
struct Bar(Option<indicatif::ProgressBar>);

impl kiln_bake::Progress for Bar {
    fn stage(&self, name: &str, total: u64) {
        if let Some(b) = &self.0 {
            b.set_length(total);
            b.set_position(0);
            b.set_message(name.to_string());
        }
    }
    fn advance(&self, n: u64) {
        if let Some(b) = &self.0 {
            b.inc(n);
        }
    }
    fn finish_stage(&self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}

fn bake_lightmap(a: LightmapArgs) -> anyhow::Result<()> {
    let settings = kiln_bake::LightmapSettings {
        resolution: a.resolution,
        samples: a.samples,
        bounces: a.bounces,
        sky: a.sky,
        sky_map: a.sky_map,
        seed: a.seed,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let scene = kiln_scene::load(&a.scene)?;
    let import_s = t0.elapsed().as_secs_f64();
    let bar = if !a.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:>8} [{bar:40}] {pos}/{len} texels, {eta} left",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        Bar(Some(b))
    } else {
        Bar(None)
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .context("thread pool")?;
    let bake = pool.install(|| kiln_bake::bake_lightmap(&scene, &settings, &bar))?;
    let written = kiln_bake::output::write(&scene, &bake, &a.out)?;
    if !a.quiet {
        let s = &bake.stats;
        let t = &bake.timings;
        println!("baked {} → {}", a.scene.display(), written.dir.display());
        println!(
            "  {} atlases of {r}×{r}, {} texels, {} triangles ({} degenerate skipped)",
            bake.atlases.len(),
            s.texels,
            s.triangles,
            s.degenerate_triangles,
            r = settings.resolution
        );
        println!(
            "  {} rays, {:.2} Mrays/s on {} threads",
            s.rays,
            s.mrays_per_s,
            pool.current_num_threads()
        );
        println!(
            "  time: import {import_s:.2}s, geometry {:.2}s, bvh {:.2}s, layout {:.2}s, raster {:.2}s, trace {:.2}s, dilate {:.2}s, total {:.2}s",
            t.geometry,
            t.bvh,
            t.layout,
            t.raster,
            t.trace,
            t.dilate,
            t0.elapsed().as_secs_f64()
        );
        for w in &written.warnings {
            println!("  warning: {w}");
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bake(Bake::Lightmap(a)) => bake_lightmap(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kiln: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
