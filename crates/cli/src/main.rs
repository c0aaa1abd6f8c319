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
    /// Generate light-map UVs (TEXCOORD_1) and write the scene without baking, with a picture of the charts.
    Unwrap(UnwrapArgs),
    /// Verify a committed light-map bake: complete, up to date with its scene, finite, covering every
    /// lightmapped primitive, under an error threshold. Exit 0 when all hold, 1 when a check fails,
    /// 2 when the bake or scene cannot be read.
    Check(CheckArgs),
    /// Render a picture of a bake with the runtime crate's wgpu pass (headless; software Vulkan or GL without a GPU).
    Preview(PreviewArgs),
}

#[derive(Args)]
struct PreviewArgs {
    /// Lightmapped glTF written by `kiln bake lightmap` (DIR/<stem>.gltf).
    gltf: PathBuf,
    /// Output image: .png (sRGB) or .exr (linear radiance).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 960)]
    width: u32,
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// Camera position (default: the glTF's first camera, else one framing the scene).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    camera_pos: Option<[f32; 3]>,
    /// Point the camera looks at (default: the scene's centre).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    look_at: Option<[f32; 3]>,
    /// Vertical field of view in degrees (default 45, or the glTF camera's).
    #[arg(long, value_name = "DEG")]
    fov_y: Option<f32>,
    /// Multiply the image by E (default: 1, none for EXR).
    #[arg(long, value_name = "E")]
    exposure: Option<f32>,
    /// Realtime directional light: direction it travels (added over the light map).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    light_dir: Option<[f32; 3]>,
    /// Realtime light illuminance, linear RGB.
    #[arg(long, value_parser = parse_rgb, default_value = "3,3,3", requires = "light_dir")]
    light_color: [f32; 3],
    /// Anisotropic filtering of material textures: 1 (off) to 16.
    #[arg(long, default_value_t = 16)]
    anisotropy: u16,
    /// Bilinear within the nearest MIP level instead of trilinear.
    #[arg(long)]
    no_trilinear: bool,
    /// Supersampling: N×N samples per pixel, box-filtered (1 = none).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    supersample: u32,
    #[arg(long, short)]
    quiet: bool,
}
#[derive(Args)]
struct CheckArgs {
    /// Bake output directory (holding bake.json).
    dir: PathBuf,
    /// Scene to compare against (default: the path recorded in bake.json).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Largest acceptable estimated relative RMSE of the bake.
    #[arg(long, value_name = "E")]
    max_error: Option<f64>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Light-map layout flags shared by `bake lightmap` and `unwrap`.
#[derive(Args)]
struct LayoutArgs {
    /// Atlas width and height in texels.
    #[arg(long, default_value_t = 512)]
    resolution: u32,
    /// Generated light-map UVs: texels per world unit (default: fit into --resolution).
    #[arg(long)]
    texel_density: Option<f32>,
    /// Generated light-map UVs at a --texel-density: largest atlas side; more atlases when needed.
    #[arg(long, default_value_t = 4096)]
    max_resolution: u32,
    /// Texels between charts of generated layouts and around copied instance layouts.
    #[arg(long, default_value_t = 2)]
    padding: u32,
    /// Also repack authored TEXCOORD_1 islands at uniform density.
    #[arg(long)]
    repack: bool,
}

#[derive(Args)]
struct UnwrapArgs {
    /// Scene to unwrap (.gltf, .glb or .obj).
    scene: PathBuf,
    /// Output glTF; its .bin and <stem>.atlas-<i>.png pictures go beside it.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Bake {
    /// Path-trace direct and indirect light into HDR light-map atlases.
    Lightmap(LightmapArgs),
    /// Normal maps from a height map (--height) or from a high-poly mesh onto a low-poly's UVs (--high/--low).
    Normal(NormalArgs),
}

#[derive(Args, serde::Serialize)]
struct NormalArgs {
    /// Height map (.png 8/16-bit grey or RGB(A), or .exr) to turn into a normal map.
    #[arg(long, conflicts_with_all = ["high", "low", "cage"])]
    height: Option<PathBuf>,
    /// High-poly scene whose surface detail is baked.
    #[arg(long, requires = "low")]
    high: Option<PathBuf>,
    /// Low-poly scene whose TEXCOORD_0 layout receives the map.
    #[arg(long, requires = "high")]
    low: Option<PathBuf>,
    /// Output normal map (.png).
    #[arg(long)]
    out: PathBuf,
    /// Height: world units spanned by the map.
    #[arg(long, default_value_t = 1.0)]
    size: f32,
    /// Height: world units of a height value of 1.0.
    #[arg(long, default_value_t = 1.0)]
    height_scale: f32,
    /// Height: derivative kernel.
    #[arg(long, value_enum, default_value = "accurate")]
    kernel: KernelArg,
    /// Height: edge handling (repeat = tileable).
    #[arg(long, value_enum, default_value = "repeat")]
    wrap: WrapArg,
    /// Height: channel of a colour height map.
    #[arg(long, value_enum, default_value = "r")]
    channel: ChannelArg,
    /// Height: `xy` writes a two-channel map (B = 0), Z reconstructed by the consumer.
    #[arg(long, value_enum, default_value = "xyz")]
    format: FormatArg,
    /// Height: also write renormalised MIP levels as <stem>.mip<k>.png.
    #[arg(long)]
    mips: bool,
    /// Write DirectX-style green-down normals (default: OpenGL, as glTF).
    #[arg(long)]
    y_down: bool,
    /// Bits per channel of the PNG.
    #[arg(long, default_value_t = 8, value_parser = parse_bits)]
    bits: u32,
    /// Mesh: width and height of the map.
    #[arg(long, default_value_t = 1024)]
    resolution: u32,
    /// Mesh: tangent (MikkTSpace) or object space.
    #[arg(long, value_enum, default_value = "tangent")]
    space: SpaceArg,
    /// Mesh: search distance along the low-poly normal, world units (default 5 % of the bounds diagonal).
    #[arg(long, conflicts_with = "cage")]
    max_distance: Option<f32>,
    /// Mesh: cage scene (the low-poly pushed outwards, same topology); rays go from it to the low-poly.
    #[arg(long)]
    cage: Option<PathBuf>,
    /// Mesh: rays per texel (supersampling).
    #[arg(long, default_value_t = 4)]
    samples: u32,
    /// Mesh: gutter texels filled around each chart.
    #[arg(long, default_value_t = 16)]
    padding: u32,
    /// Mesh: also write the low-poly with its TANGENT attribute as <out stem>.gltf/.bin.
    #[arg(long)]
    write_mesh: bool,
    /// Mesh: also write signed displacement along the low-poly normal (world units) as an EXR.
    #[arg(long)]
    height_out: Option<PathBuf>,
    /// Mesh: also write ambient occlusion of the high-poly as an 8-bit PNG.
    #[arg(long)]
    ao_out: Option<PathBuf>,
    /// Mesh: AO rays per sample.
    #[arg(long, default_value_t = 32)]
    ao_samples: u32,
    /// Mesh: write the miss mask (255 where no high-poly surface was found) as a PNG.
    #[arg(long)]
    miss_mask: Option<PathBuf>,
    /// Bake even when the outputs are up to date with the inputs and settings (<out stem>.bake.json).
    #[arg(long)]
    #[serde(skip)]
    force: bool,
    #[command(flatten)]
    run: RunArgs,
}

/// Flags every baking command shares.
#[derive(Args, serde::Serialize)]
struct RunArgs {
    /// Seed of the sample sequences: same seed, same bits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    #[serde(skip)]
    threads: Option<usize>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    #[serde(skip)]
    quiet: bool,
}

macro_rules! cli_enum {
    ($name:ident => $target:ty { $($variant:ident),* }) => {
        #[derive(Clone, Copy, clap::ValueEnum, serde::Serialize)]
        enum $name { $($variant),* }
        impl From<$name> for $target {
            fn from(v: $name) -> $target {
                match v { $($name::$variant => <$target>::$variant),* }
            }
        }
    };
}
use kiln_bake::normal::{encode, height as nh, mesh as nm};
cli_enum!(KernelArg => nh::Kernel { Accurate, Central, Sobel, Scharr });
cli_enum!(WrapArg => nh::Wrap { Repeat, Clamp });
cli_enum!(ChannelArg => encode::Channel { R, G, B, A });
cli_enum!(FormatArg => encode::Format { Xyz, Xy });
cli_enum!(SpaceArg => nm::Space { Tangent, Object });

#[derive(Args)]
struct LightmapArgs {
    /// Scene to bake (.gltf, .glb or .obj).
    scene: PathBuf,
    /// Output directory (created; replaced atomically when it holds an earlier bake).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
    /// Also write a picture of each atlas's charts (DIR/atlas-<i>.png).
    #[arg(long)]
    atlas_picture: bool,
    /// Bake even when DIR already holds this bake of the unchanged scene and settings.
    #[arg(long)]
    force: bool,
    /// Paths per texel (the cap with --target-error).
    #[arg(long, default_value_t = 256)]
    samples: u32,
    /// Adaptive sampling: stop each texel once its estimated relative standard error is at most E (e.g. 0.02).
    #[arg(long, value_name = "E")]
    target_error: Option<f32>,
    /// Adaptive sampling: paths every texel traces before it may stop.
    #[arg(long, default_value_t = 32, requires = "target_error")]
    min_samples: u32,
    /// Bake light maps only for these nodes (by name); the whole scene still occludes and bounces light.
    #[arg(long, num_args = 1.., value_name = "NAME")]
    only: Vec<String>,
    /// Indirect bounces (0 = direct light only).
    #[arg(long, default_value_t = 3)]
    bounces: u32,
    /// Constant sky radiance, linear RGB.
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0", conflicts_with = "sky_map")]
    sky: [f32; 3],
    /// Equirectangular sky (.exr or .hdr); see docs/CONVENTIONS.md for its orientation.
    #[arg(long)]
    sky_map: Option<PathBuf>,
    #[command(flatten)]
    run: RunArgs,
}

fn parse_bits(s: &str) -> Result<u32, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        _ => Err(format!("'{s}': expected 8 or 16")),
    }
}

fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e} in '{s}'"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("'{s}': expected three finite numbers X,Y,Z")),
    }
}

fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v = parse_vec3(s).map_err(|_| format!("'{s}': expected R,G,B"))?;
    if v.iter().all(|x| *x >= 0.0) {
        Ok(v)
    } else {
        Err(format!("'{s}': components must be finite and non-negative"))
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

fn layout_settings(l: &LayoutArgs) -> kiln_bake::LightmapSettings {
    kiln_bake::LightmapSettings {
        resolution: l.resolution,
        texel_density: l.texel_density,
        max_resolution: l.max_resolution,
        padding: l.padding,
        repack: l.repack,
        ..Default::default()
    }
}

fn print_layout(q: &kiln_bake::quality::LayoutQuality) {
    println!(
        "  layout: {} charts, {:.1} % used, L2 stretch mean {:.3} max {:.3}, density spread {:.2}, padding {} texels, overlaps {}",
        q.charts, q.utilization_percent, q.stretch_mean, q.stretch_max, q.density_spread, q.padding_texels, q.overlaps
    );
}

fn unwrap(a: UnwrapArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let scene = kiln_scene::load(&a.scene)?;
    let plan = kiln_bake::plan_layout(&scene, &layout_settings(&a.layout))?;
    let files = kiln_bake::output::write_unwrapped(plan.scene(&scene), &plan, &a.out)?;
    if !a.quiet {
        println!(
            "unwrapped {} → {} in {:.2}s",
            a.scene.display(),
            a.out.display(),
            t0.elapsed().as_secs_f64()
        );
        print_layout(&plan.quality);
        for f in &files[2..] {
            println!("  atlas picture: {}", f.display());
        }
        for w in &plan.warnings {
            println!("  warning: {w}");
        }
    }
    Ok(())
}

fn bake_lightmap(a: LightmapArgs) -> anyhow::Result<()> {
    let settings = kiln_bake::LightmapSettings {
        atlas_picture: a.atlas_picture,
        ..layout_settings(&a.layout)
    };
    let settings = kiln_bake::LightmapSettings {
        samples: a.samples,
        bounces: a.bounces,
        sky: a.sky,
        sky_map: a.sky_map,
        seed: a.run.seed,
        target_error: a.target_error,
        min_samples: a.min_samples,
        only: a.only,
        ..settings
    };
    let t0 = std::time::Instant::now();
    let scene = kiln_scene::load(&a.scene)?;
    let import_s = t0.elapsed().as_secs_f64();
    if !a.force && kiln_bake::output::up_to_date(&scene, &settings, &a.out) {
        if !a.run.quiet {
            println!(
                "up to date: {} (scene, inputs and settings unchanged; --force rebakes)",
                a.out.display()
            );
        }
        return Ok(());
    }
    let bar = if !a.run.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} texels, {eta} left")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Bar(Some(b))
    } else {
        Bar(None)
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.run.threads.unwrap_or(0))
        .build()
        .context("thread pool")?;
    let bake = pool.install(|| kiln_bake::bake_lightmap(&scene, &settings, &bar))?;
    let written = kiln_bake::output::write(&scene, &bake, &a.out)?;
    if !a.run.quiet {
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
            "  time: import {import_s:.2}s, unwrap {:.2}s, geometry {:.2}s, bvh {:.2}s, layout {:.2}s, raster {:.2}s, trace {:.2}s, dilate {:.2}s, total {:.2}s",
            t.unwrap,
            t.geometry,
            t.bvh,
            t.layout,
            t.raster,
            t.trace,
            t.dilate,
            t0.elapsed().as_secs_f64()
        );
        print_layout(&bake.layout);
        print_skipped(&bake, &settings);
        for w in &written.warnings {
            println!("  warning: {w}");
        }
    }
    Ok(())
}

/// The end-of-bake list of what was skipped and why.
fn print_skipped(bake: &kiln_bake::LightmapBake, settings: &kiln_bake::LightmapSettings) {
    let k = &bake.skipped;
    let s = &bake.stats;
    for n in &k.receivers {
        println!(
            "  skipped: node {} '{}' gets no light map ({})",
            n.node, n.name, n.reason
        );
    }
    for n in &k.non_casters {
        println!(
            "  skipped: node {} '{}' casts no shadows ({})",
            n.node, n.name, n.reason
        );
    }
    for l in &k.lights {
        println!("  skipped: light '{}' ({})", l.name, l.reason);
    }
    let c = &k.light_samples_culled;
    if c.total() > 0 {
        println!(
            "  skipped: {} shadow rays to lights that cannot reach the point ({} out of range, {} outside the cone, {} behind the surface)",
            c.total(),
            c.range,
            c.cone,
            c.behind
        );
    }
    if let Some(e) = settings.target_error {
        let full = s.texels * settings.samples as u64;
        println!(
            "  adaptive: {} of {} texels converged to {e} before {} samples; {} of {} path samples saved ({:.1} %), {:.1} per texel",
            k.converged_texels,
            s.texels,
            settings.samples,
            k.samples_saved,
            full,
            100.0 * k.samples_saved as f64 / full.max(1) as f64,
            s.samples_traced as f64 / s.texels.max(1) as f64
        );
    }
    println!("  estimated error: relative RMSE {:.4}", bake.estimated_rel_rmse);
}

fn bake_normal(a: NormalArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let stem = a
        .out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "normal".into());
    let sibling = |name: String| a.out.with_file_name(name);
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let png = |w: usize, h: usize, n: &[glam::Vec3], format| {
        encode::png_bytes(w, h, n, a.bits, format).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))
    };
    let summary;
    let manifest = sibling(format!("{stem}.bake.json"));
    let settings = serde_json::to_value(&a).context("settings")?;
    let up_to_date =
        |inputs: &[PathBuf]| !a.force && kiln_bake::output::manifest_current(&manifest, "normal", &settings, inputs);
    let say_up_to_date = || {
        if !a.run.quiet {
            println!(
                "up to date: {} (inputs and settings unchanged; --force rebakes)",
                a.out.display()
            );
        }
    };
    let inputs: Vec<PathBuf>;
    if let Some(hpath) = &a.height {
        inputs = vec![hpath.clone()];
        if up_to_date(&inputs) {
            say_up_to_date();
            return Ok(());
        }
        let (map, _step) = encode::load_height(hpath, a.channel.into())?;
        let s = nh::HeightSettings {
            size: a.size,
            height_scale: a.height_scale,
            kernel: a.kernel.into(),
            wrap: a.wrap.into(),
            y_down: a.y_down,
        };
        if !(s.size > 0.0 && s.size.is_finite() && s.height_scale.is_finite()) {
            anyhow::bail!("--size must be positive and --height-scale finite");
        }
        let normals = nh::height_to_normals(&map, &s);
        let format = a.format.into();
        files.push((a.out.clone(), png(map.width, map.height, &normals, format)?));
        if a.mips {
            let (mut w, mut h, mut level) = (map.width, map.height, normals);
            let mut k = 1;
            while w > 1 || h > 1 {
                let (w2, h2, next) = encode::downsample(w, h, &level);
                files.push((sibling(format!("{stem}.mip{k}.png")), png(w2, h2, &next, format)?));
                (w, h, level, k) = (w2, h2, next, k + 1);
            }
        }
        summary = format!("{}×{} texels", map.width, map.height);
    } else {
        let (Some(high), Some(low)) = (&a.high, &a.low) else {
            anyhow::bail!("give --height H, or --high HIGH and --low LOW");
        };
        let high_scene = kiln_scene::load(high)?;
        let low_scene = kiln_scene::load(low)?;
        let cage = a.cage.as_ref().map(|c| kiln_scene::load(c)).transpose()?;
        inputs = [&high_scene, &low_scene]
            .into_iter()
            .chain(cage.as_ref())
            .flat_map(|s| s.files.iter().cloned())
            .collect();
        if up_to_date(&inputs) {
            say_up_to_date();
            return Ok(());
        }
        let s = nm::MeshSettings {
            resolution: a.resolution,
            space: a.space.into(),
            max_distance: a.max_distance,
            samples: a.samples,
            padding: a.padding,
            seed: a.run.seed,
            displacement: a.height_out.is_some(),
            ao_samples: if a.ao_out.is_some() { a.ao_samples.max(1) } else { 0 },
            ao_distance: None,
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(a.run.threads.unwrap_or(0))
            .build()?;
        let mut b = pool.install(|| nm::bake_from_mesh(&high_scene, &low_scene, cage.as_ref(), &s))?;
        if a.y_down && s.space == nm::Space::Tangent {
            b.normals.iter_mut().for_each(|n| n.y = -n.y);
        }
        let r = b.size as usize;
        files.push((a.out.clone(), png(r, r, &b.normals, encode::Format::Xyz)?));
        if let Some(p) = &a.miss_mask {
            let img = image::GrayImage::from_raw(
                b.size,
                b.size,
                b.miss.iter().map(|&m| if m { 255 } else { 0 }).collect(),
            )
            .expect("size");
            let mut out = std::io::Cursor::new(Vec::new());
            img.write_to(&mut out, image::ImageFormat::Png)?;
            files.push((p.clone(), out.into_inner()));
        }
        if let (Some(p), Some(d)) = (&a.height_out, &b.displacement) {
            let rgba: Vec<[f32; 4]> = d
                .iter()
                .zip(&b.covered)
                .map(|(v, c)| [*v, *v, *v, if *c { 1.0 } else { 0.0 }])
                .collect();
            files.push((
                p.clone(),
                kiln_bake::output::exr_bytes(b.size, b.size, &rgba)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
            ));
        }
        if let (Some(p), Some(ao)) = (&a.ao_out, &b.ao) {
            let img = image::GrayImage::from_raw(
                b.size,
                b.size,
                ao.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect(),
            )
            .expect("size");
            let mut out = std::io::Cursor::new(Vec::new());
            img.write_to(&mut out, image::ImageFormat::Png)?;
            files.push((p.clone(), out.into_inner()));
        }
        if a.write_mesh {
            let map_name = a
                .out
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let extras = kiln_bake::gltf_write::Extras {
                tangents: Some(&b.tangents),
                normal_map_uri: (s.space == nm::Space::Tangent).then_some(map_name.as_str()),
                ..Default::default()
            };
            let (json, bin) = kiln_bake::gltf_write::scene_gltf(&low_scene, &extras, &format!("{stem}.bin"))?;
            files.push((sibling(format!("{stem}.gltf")), json));
            files.push((sibling(format!("{stem}.bin")), bin));
        }
        for w in &b.warnings {
            if !a.run.quiet {
                println!("  warning: {w}");
            }
        }
        summary = format!(
            "{r}×{r}, {} texels covered, {} missed, {} rays, max distance {:.4}",
            b.covered_count, b.miss_count, b.rays, b.max_distance
        );
    }
    let record = kiln_bake::output::manifest_json("normal", &settings, &inputs, &files);
    files.push((manifest, serde_json::to_vec_pretty(&record)?));
    encode::write_all_or_nothing(&files)?;
    if !a.run.quiet {
        println!(
            "baked {} ({summary}) in {:.2}s",
            a.out.display(),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// `kiln check`: exit 0 (all checks hold), 1 (a check failed) or 2 (unreadable).
fn check(a: CheckArgs) -> ExitCode {
    let report = match kiln_bake::check::check(&a.dir, a.scene.as_deref(), a.max_error) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("kiln: error: cannot check {}: {e}", a.dir.display());
            return ExitCode::from(2);
        }
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report).expect("report serialises"));
    } else {
        println!("checking {} against {}", report.dir.display(), report.scene.display());
        for c in &report.checks {
            println!("  {:<10} {}  {}", c.name, if c.ok { "ok  " } else { "FAIL" }, c.summary);
            for f in &c.failures {
                println!("      {}: {}", f.file.display(), f.message);
            }
        }
        println!("{}", if report.ok { "bake ok" } else { "bake check failed" });
    }
    if report.ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

fn preview(a: PreviewArgs) -> anyhow::Result<()> {
    use kiln_runtime::{camera::Camera, gpu, offscreen, scene::SceneData};
    let t0 = std::time::Instant::now();
    if a.width == 0 || a.height == 0 || a.width > 16384 || a.height > 16384 {
        anyhow::bail!("--width and --height must be 1..=16384");
    }
    let scene = SceneData::load_baked(&a.gltf)?;
    let aspect = a.width as f32 / a.height as f32;
    let mut camera = Camera::default_for(&scene, aspect);
    let fov = a.fov_y.map(f32::to_radians);
    if let Some(f) = fov {
        if !(f > 0.0 && f < std::f32::consts::PI) {
            anyhow::bail!("--fov-y must be between 0 and 180 degrees");
        }
    }
    let (lo, hi) = scene.bounds().unwrap_or((glam::Vec3::splat(-1.0), glam::Vec3::ONE));
    if a.camera_pos.is_some() || a.look_at.is_some() {
        let pos = a.camera_pos.map_or(camera.position, glam::Vec3::from_array);
        let at = a.look_at.map_or((lo + hi) * 0.5, glam::Vec3::from_array);
        let far = (0..8)
            .map(|k| {
                let c = glam::Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                c.distance(pos)
            })
            .fold(0.0f32, f32::max);
        camera = Camera::look_at(
            pos,
            at,
            fov.unwrap_or(camera.fov_y),
            (far * 1e-4).max(1e-4),
            far * 1.5 + 1e-3,
        );
    } else if let Some(f) = fov {
        camera.fov_y = f;
    }
    let light = a.light_dir.map(|d| gpu::DirectionalLight {
        direction: glam::Vec3::from_array(d),
        illuminance: glam::Vec3::from_array(a.light_color),
    });
    let frame = gpu::FrameParams {
        camera,
        aspect,
        light,
        exposure: a.exposure.unwrap_or(1.0),
    };
    let headless = offscreen::Headless::new()?;
    let filtering = gpu::Filtering {
        trilinear: !a.no_trilinear,
        anisotropy: a.anisotropy.clamp(1, 16),
    };
    let n = a.supersample;
    if a.width * n > 16384 || a.height * n > 16384 {
        anyhow::bail!("--width and --height times --supersample must be at most 16384");
    }
    let big = headless.render(&scene, &frame, a.width * n, a.height * n, filtering)?;
    let pixels = offscreen::downsample(&big, a.width, a.height, n);
    offscreen::write_image(&a.out, a.width, a.height, &pixels)?;
    if !a.quiet {
        println!(
            "rendered {} → {} ({}×{}) on {} in {:.2}s",
            a.gltf.display(),
            a.out.display(),
            a.width,
            a.height,
            headless.adapter,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bake(Bake::Lightmap(a)) => bake_lightmap(a),
        Command::Bake(Bake::Normal(a)) => bake_normal(a),
        Command::Unwrap(a) => unwrap(a),
        Command::Check(a) => return check(a),
        Command::Preview(a) => preview(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kiln: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
