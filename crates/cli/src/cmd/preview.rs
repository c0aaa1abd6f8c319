//! `kiln preview`: render a bake with the runtime crate's wgpu pass, headless.

use super::{parse_rgb, parse_vec3};
use clap::Args;
use glam::Vec3;
use kiln_runtime::shadow::{Casters, ShadowSettings};
use kiln_runtime::{camera::Camera, gpu, offscreen, scene::SceneData};
use std::path::PathBuf;

/// Largest image side (after supersampling).
const MAX_SIDE: u32 = 16384;

#[derive(Args)]
pub struct PreviewArgs {
    /// Lightmapped glTF written by `kiln bake lightmap` (DIR/<stem>.gltf).
    pub gltf: PathBuf,
    /// Output image: .png (sRGB) or .exr (linear radiance).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 960)]
    pub width: u32,
    #[arg(long, default_value_t = 720)]
    pub height: u32,
    /// Camera position (default: the glTF's first camera, else one framing the scene).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub camera_pos: Option<[f32; 3]>,
    /// Point the camera looks at (default: the scene's centre).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub look_at: Option<[f32; 3]>,
    /// Vertical field of view in degrees (default 45, or the glTF camera's).
    #[arg(long, value_name = "DEG")]
    pub fov_y: Option<f32>,
    /// Multiply the image by E (default: 1, none for EXR).
    #[arg(long, value_name = "E")]
    pub exposure: Option<f32>,
    /// Realtime directional light: direction it travels (added over the light
    /// map, shadowed). Replaces the bake's mixed or realtime sun.
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub light_dir: Option<[f32; 3]>,
    /// Draw none of the lights the bake left to the runtime (its mixed and
    /// realtime lights, drawn by default): the light map alone.
    #[arg(long, conflicts_with = "light_dir")]
    pub no_lights: bool,
    /// Draw without the bake's reflection probes: no specular light, every
    /// surface its base colour × light (as bakes without probes draw).
    #[arg(long)]
    pub no_reflections: bool,
    /// Draw the realtime lights without shadow maps (shadow masks still apply).
    #[arg(long)]
    pub no_shadows: bool,
    /// Side of each shadow cascade's map, texels.
    #[arg(long, value_name = "N", default_value_t = 2048, value_parser = clap::value_parser!(u32).range(16..=8192))]
    pub shadow_map: u32,
    /// Shadow cascades (1 to 4).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=4))]
    pub cascades: u32,
    /// Realtime shadows end this far from the camera (default: as far as the scene reaches).
    #[arg(long, value_name = "D")]
    pub shadow_distance: Option<f32>,
    /// What casts into the shadow map: all (default) or dynamic (only objects
    /// without a light map; static shadows then come from a shadow mask).
    #[arg(long, value_parser = parse_casters, default_value = "all")]
    pub casters: Casters,
    /// A moving object: a glTF or OBJ drawn as a dynamic object (no light map,
    /// casts and receives the realtime shadow), translated by X,Y,Z. Repeatable.
    #[arg(long, value_name = "FILE[@X,Y,Z]")]
    pub dynamic: Vec<String>,
    /// Realtime light illuminance, linear RGB.
    #[arg(long, value_parser = parse_rgb, default_value = "3,3,3", requires = "light_dir")]
    pub light_color: [f32; 3],
    /// Anisotropic filtering of material textures: 1 (off) to 16.
    #[arg(long, default_value_t = 16)]
    pub anisotropy: u16,
    /// Bilinear within the nearest MIP level instead of trilinear.
    #[arg(long)]
    pub no_trilinear: bool,
    /// Supersampling: N×N samples per pixel, box-filtered (1 = none).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub supersample: u32,
    /// Read directional light maps as plain light maps (L0 only), to compare.
    #[arg(long)]
    pub no_directional: bool,
    #[arg(long, short)]
    pub quiet: bool,
}

pub struct Rendered {
    pub args: PreviewArgs,
    pub adapter: String,
    pub seconds: f64,
    /// The realtime lights drawn: name (kind, mode).
    pub drawn: Vec<String>,
    /// Mixed or realtime lights of the bake this pass leaves out or draws
    /// without a shadow map, with why.
    pub undrawn: Vec<String>,
}

fn parse_casters(s: &str) -> Result<Casters, String> {
    match s {
        "all" => Ok(Casters::All),
        "dynamic" => Ok(Casters::Dynamic),
        _ => Err(format!("'{s}': expected all or dynamic")),
    }
}

/// `FILE[@X,Y,Z]` of `--dynamic`.
fn parse_dynamic(s: &str) -> anyhow::Result<(PathBuf, Vec3)> {
    match s.rsplit_once('@') {
        Some((file, at)) => {
            let v = parse_vec3(at).map_err(|e| anyhow::anyhow!("--dynamic {s}: {e}"))?;
            Ok((PathBuf::from(file), Vec3::from_array(v)))
        }
        None => Ok((PathBuf::from(s), Vec3::ZERO)),
    }
}

pub fn run(a: PreviewArgs) -> anyhow::Result<Rendered> {
    let t0 = std::time::Instant::now();
    let n = a.supersample;
    if a.width == 0 || a.height == 0 || a.width > MAX_SIDE || a.height > MAX_SIDE {
        anyhow::bail!("--width and --height must be 1..={MAX_SIDE}");
    }
    if a.width * n > MAX_SIDE || a.height * n > MAX_SIDE {
        anyhow::bail!("--width and --height times --supersample must be at most {MAX_SIDE}");
    }
    let fov = a.fov_y.map(f32::to_radians);
    if fov.is_some_and(|f| !(f > 0.0 && f < std::f32::consts::PI)) {
        anyhow::bail!("--fov-y must be between 0 and 180 degrees");
    }
    if a.shadow_distance.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        anyhow::bail!("--shadow-distance must be a positive number");
    }
    let mut scene = SceneData::load_baked(&a.gltf)?;
    if a.no_reflections {
        scene.reflections = None;
    }
    for d in &a.dynamic {
        let (file, at) = parse_dynamic(d)?;
        let loaded = kiln_scene::load(&file)?;
        let data = SceneData::from_scene(&loaded, &[], Vec::new());
        data.validate()
            .map_err(|e| anyhow::anyhow!("--dynamic {}: {e}", file.display()))?;
        scene.add_dynamic(data, glam::Mat4::from_translation(at));
    }
    let aspect = a.width as f32 / a.height as f32;
    let camera = Camera::framing(
        &scene,
        aspect,
        a.camera_pos.map(Vec3::from_array),
        a.look_at.map(Vec3::from_array),
        fov,
    );
    let (light, punctual, drawn, undrawn) = realtime_lights(&a, &scene);
    let frame = gpu::FrameParams {
        camera,
        aspect,
        light,
        punctual,
        exposure: a.exposure.unwrap_or(1.0),
        directional: !a.no_directional,
    };
    let shadows = ShadowSettings {
        size: a.shadow_map,
        cascades: a.cascades,
        distance: a.shadow_distance,
        casters: a.casters,
        ..Default::default()
    };
    let headless = offscreen::Headless::new()?;
    let filtering = gpu::Filtering {
        trilinear: !a.no_trilinear,
        anisotropy: a.anisotropy.clamp(1, 16),
    };
    let big = headless.render_shadowed(&scene, &frame, (a.width * n, a.height * n), filtering, shadows)?;
    let pixels = offscreen::downsample(&big, a.width, a.height, n);
    offscreen::write_image(&a.out, a.width, a.height, &pixels)?;
    Ok(Rendered {
        adapter: headless.adapter.to_string(),
        args: a,
        seconds: t0.elapsed().as_secs_f64(),
        drawn,
        undrawn,
    })
}

/// The realtime lights of a frame: the bake's mixed or realtime sun (or
/// `--light-dir`'s), its point and spot lights; the names of those drawn, and
/// the ones left out with why.
fn realtime_lights(
    a: &PreviewArgs,
    scene: &SceneData,
) -> (
    Option<gpu::DirectionalLight>,
    Vec<gpu::PunctualLight>,
    Vec<String>,
    Vec<String>,
) {
    let (mut drawn, mut undrawn) = (Vec::new(), Vec::new());
    if a.no_lights {
        return (None, Vec::new(), drawn, undrawn);
    }
    let sun = match a.light_dir {
        Some(d) => {
            drawn.push("--light-dir (directional)".to_string());
            Some(gpu::DirectionalLight::new(
                Vec3::from_array(d),
                Vec3::from_array(a.light_color),
            ))
        }
        None => scene.sun(),
    }
    .map(|l| gpu::DirectionalLight {
        shadows: !a.no_shadows,
        ..l
    });
    let mut punctual = scene.punctual_lights();
    for p in &mut punctual {
        p.shadows &= !a.no_shadows;
    }
    let (mut spots, mut points) = (0, 0);
    for l in scene.lights.iter().filter(|l| l.mode != kiln_scene::LightMode::Baked) {
        let label = format!("{} ({}, {})", l.name, kind_name(l.kind), l.mode.name());
        let spot = matches!(l.kind, kiln_scene::LightKind::Spot { .. });
        if l.kind == kiln_scene::LightKind::Directional {
            if a.light_dir.is_some() {
                undrawn.push(format!("{label}: replaced by --light-dir"));
            } else if scene.sun_name() == Some(&l.name) {
                warn_unmasked(a, l, &label, &mut undrawn);
                drawn.push(label);
            } else {
                undrawn.push(format!("{label}: the pass draws one directional light"));
            }
            continue;
        }
        points += 1;
        if points > gpu::MAX_PUNCTUAL {
            undrawn.push(format!(
                "{label}: the pass draws {} point and spot lights",
                gpu::MAX_PUNCTUAL
            ));
            continue;
        }
        spots += spot as usize;
        if spot && !a.no_shadows && spots > gpu::MAX_SPOT_SHADOWS {
            undrawn.push(format!(
                "{label}: drawn without a shadow map (the pass shadows {} spots)",
                gpu::MAX_SPOT_SHADOWS
            ));
        }
        warn_unmasked(a, l, &label, &mut undrawn);
        drawn.push(label);
    }
    (sun, punctual, drawn, undrawn)
}

/// With `--casters dynamic` a light without a shadow-mask channel gets no
/// static shadows at all: say so.
fn warn_unmasked(a: &PreviewArgs, l: &kiln_runtime::scene::LightData, label: &str, out: &mut Vec<String>) {
    if a.casters == Casters::Dynamic && !a.no_shadows && l.shadowmask.is_none() {
        out.push(format!(
            "{label}: no shadow-mask channel, so with --casters dynamic static objects cast no shadow for it (bake with --mixed shadowmask)"
        ));
    }
}

fn kind_name(k: kiln_scene::LightKind) -> &'static str {
    match k {
        kiln_scene::LightKind::Directional => "directional",
        kiln_scene::LightKind::Point => "point",
        kiln_scene::LightKind::Spot { .. } => "spot",
    }
}
