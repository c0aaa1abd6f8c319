//! `kiln preview`: render a bake with the runtime crate's wgpu pass, headless.

use super::{parse_rgb, parse_vec3};
use clap::Args;
use glam::Vec3;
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
    /// Realtime directional light: direction it travels (added over the light map).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub light_dir: Option<[f32; 3]>,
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
    let scene = SceneData::load_baked(&a.gltf)?;
    let aspect = a.width as f32 / a.height as f32;
    let camera = Camera::framing(
        &scene,
        aspect,
        a.camera_pos.map(Vec3::from_array),
        a.look_at.map(Vec3::from_array),
        fov,
    );
    let frame = gpu::FrameParams {
        camera,
        aspect,
        light: a.light_dir.map(|d| gpu::DirectionalLight {
            direction: Vec3::from_array(d),
            illuminance: Vec3::from_array(a.light_color),
        }),
        exposure: a.exposure.unwrap_or(1.0),
        directional: !a.no_directional,
    };
    let headless = offscreen::Headless::new()?;
    let filtering = gpu::Filtering {
        trilinear: !a.no_trilinear,
        anisotropy: a.anisotropy.clamp(1, 16),
    };
    let big = headless.render(&scene, &frame, a.width * n, a.height * n, filtering)?;
    let pixels = offscreen::downsample(&big, a.width, a.height, n);
    offscreen::write_image(&a.out, a.width, a.height, &pixels)?;
    Ok(Rendered {
        adapter: headless.adapter.to_string(),
        args: a,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
