//! The wgpu pass: pipelines built once ([`Renderer`]), a scene uploaded once
//! ([`GpuScene`]), and draws recorded into a render pass the caller owns.
//!
//! The caller owns the device, queue, surface and frame loop; this module never
//! creates a window. Per frame:
//! 1. [`Renderer::prepare`] writes the camera and light, and fits the shadow
//!    cascades to the scenes the frame draws;
//! 2. [`Renderer::draw_shadows`] records the shadow map's depth passes (its own
//!    passes, into the renderer's shadow map: schedule it before the main pass);
//! 3. [`Renderer::draw`] records every instance into the caller's pass (which
//!    must have a colour attachment of the renderer's format and a depth
//!    attachment of [`DEPTH_FORMAT`]).
//!
//! Moving objects are instances of a [`GpuScene`] moved with
//! [`GpuScene::set_world`]; they cast into the shadow map and receive it.

use crate::camera::Camera;
use crate::mips::{self, Role};
use crate::scene::SceneData;
use crate::shadow::{Cascade, Casters, MAX_CASCADES, ShadowMap, ShadowSettings};
use glam::{Mat4, Vec3};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use wgpu::util::DeviceExt;

/// Depth format of the pass.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A depth attachment for a `width`×`height` pass with the renderer's pipelines.
pub fn depth_view(device: &wgpu::Device, width: u32, height: u32) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("kiln depth"),
            size: wgpu::Extent3d {
                width: width.max(1),
                height: height.max(1),
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&wgpu::TextureViewDescriptor {
            label: Some("kiln depth"),
            ..Default::default()
        })
}

/// Material texture filtering (light maps are always bilinear without MIPs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Filtering {
    /// Trilinear (linear between MIP levels) when true, else nearest level.
    pub trilinear: bool,
    /// Anisotropic filtering: 1 (off) to 16 samples.
    pub anisotropy: u16,
}

impl Default for Filtering {
    fn default() -> Self {
        Filtering {
            trilinear: true,
            anisotropy: 16,
        }
    }
}

/// The realtime directional light, added over the baked term: a bake's mixed or
/// realtime sun ([`SceneData::sun`]), or any light the game draws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionalLight {
    /// Direction the light travels (from the light into the scene).
    pub direction: Vec3,
    /// Illuminance on a surface facing the light, linear RGB (lux for glTF).
    pub illuminance: Vec3,
    /// Shadowed by the renderer's shadow map ([`Renderer::draw_shadows`]).
    pub shadows: bool,
    /// The light's channel (0..4) in the bake's shadow masks: light-mapped
    /// receivers take min(mask, shadow map) (docs/CONVENTIONS.md, "Mixed lighting").
    pub shadowmask: Option<u8>,
}

impl DirectionalLight {
    /// A shadowed light without a shadow-mask channel.
    pub fn new(direction: Vec3, illuminance: Vec3) -> DirectionalLight {
        DirectionalLight {
            direction,
            illuminance,
            shadows: true,
            shadowmask: None,
        }
    }
}

/// The most point and spot lights a frame draws, and of them the most spots
/// with shadow maps.
pub const MAX_PUNCTUAL: usize = 8;
pub const MAX_SPOT_SHADOWS: usize = 4;

/// A realtime point or spot light, in KHR_lights_punctual's units as the baker
/// reads them (docs/CONVENTIONS.md, "Lights"): E = I·cos θ / r², the spec's
/// range window and cone falloff.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PunctualLight {
    pub position: Vec3,
    /// Unit direction a spot points along (unused by a point light).
    pub direction: Vec3,
    /// Intensity × colour, linear RGB, candela.
    pub intensity: Vec3,
    /// Distance beyond which it has no effect (None: infinite).
    pub range: Option<f32>,
    /// A spot's inner and outer cone angles from its axis, radians; None: a
    /// point light.
    pub cone: Option<(f32, f32)>,
    /// Shadowed by a perspective shadow map (spots only; points are drawn
    /// unshadowed: their static shadows come from a shadow mask).
    pub shadows: bool,
    /// The light's channel in the bake's shadow masks.
    pub shadowmask: Option<u8>,
}

/// What changes per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameParams {
    pub camera: Camera,
    /// Width / height of the target.
    pub aspect: f32,
    pub light: Option<DirectionalLight>,
    /// Realtime point and spot lights (the first [`MAX_PUNCTUAL`] are drawn;
    /// the first [`MAX_SPOT_SHADOWS`] shadowed spots get shadow maps).
    pub punctual: Vec<PunctualLight>,
    /// Output = shading × exposure.
    pub exposure: f32,
    /// Evaluate directional light maps with the mapped normal where a bake
    /// has them; false reads L0 alone (`kiln preview --no-directional`).
    pub directional: bool,
}

#[repr(C)]
#[derive(Clone, Copy)]
struct FrameUniform {
    view_proj: [f32; 16],
    light_dir: [f32; 4],
    light_color: [f32; 4],
    params: [f32; 4],
    /// Camera forward (xyz) and −forward·position: view depth = dot(xyz, p) + w.
    view_depth: [f32; 4],
    /// Cascades in use (0: unshadowed), shadow-mask channel (−1: none), depth
    /// and slope bias in texels.
    shadow: [f32; 4],
    /// View depth where each cascade ends.
    cascade_far: [f32; 4],
    /// World size of a texel of each cascade.
    cascade_texel: [f32; 4],
    /// Depth per world unit along the light, of each cascade.
    cascade_depth: [f32; 4],
    /// The light's view axes in world space (+u and +y of its maps).
    light_right: [f32; 4],
    light_up: [f32; 4],
    cascades: [[f32; 16]; MAX_CASCADES],
    /// x: punctual lights drawn.
    counts: [f32; 4],
    punctual: [PunctualUniform; MAX_PUNCTUAL],
    spot_view_proj: [[f32; 16]; MAX_SPOT_SHADOWS],
    /// xyz: the camera's position (specular light's view direction).
    camera: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Default)]
struct PunctualUniform {
    /// xyz position, w range (0: infinite).
    position: [f32; 4],
    /// xyz spot direction, w 1 for a spot.
    direction: [f32; 4],
    /// rgb intensity, w the spot's shadow layer (−1: none).
    intensity: [f32; 4],
    /// x, y: the cone's scale and offset (s, o); z: shadow-mask channel (−1:
    /// none); w: the shadow map's texel at unit distance.
    cone: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct DrawUniform {
    model: [f32; 16],
    normal_matrix: [f32; 16],
    lightmap_scale_offset: [f32; 4],
    base_color: [f32; 4],
    emissive: [f32; 4],
    flags: [u32; 4],
    /// Light probes: grid origin (xyz) and spacing (w).
    probe_grid: [f32; 4],
    /// Probes along x, y, z; w: 1 when this draw is lit by them (it has no
    /// light map and the scene has probes).
    probe_counts: [u32; 4],
    /// x: metallic, y: perceptual roughness (factors); z: 1 with a
    /// metallic-roughness texture.
    material: [f32; 4],
    /// The reflection probe it reads (see [`crate::reflection`]).
    reflection: crate::reflection::ReflectionUniform,
}

/// Probes per row of the probe textures: SH texels (9 per probe, RGBA32F, A of
/// the first = validity) and visibility blocks (16×16 per probe, RG32F).
const PROBES_PER_ROW: usize = 64;

fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is a #[repr(C)] struct of f32/u32 arrays without padding.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// Vertex layout: position, normal, tangent, uv0, uv1 (56 bytes).
pub(crate) const VERTEX_STRIDE: u64 = 56;

/// Pipelines and layouts, built once per colour format.
pub struct Renderer {
    /// Per variant (bit 0: realtime lights, bit 1: light probes, bit 2:
    /// reflection probes), per culling: back faces, none (double-sided), front
    /// faces (single-sided draws of mirroring nodes, whose front faces are
    /// clockwise).
    pipelines: [[wgpu::RenderPipeline; 3]; 8],
    /// The same for glTF BLEND draws, each built when a scene that needs it is
    /// uploaded (most scenes need none).
    blend_pipelines: [[OnceLock<wgpu::RenderPipeline>; 3]; 8],
    /// What the BLEND pipelines are built from.
    shader: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    format: wgpu::TextureFormat,
    /// The last `prepare`'s camera position, which BLEND draws are sorted by.
    eye: Mutex<Vec3>,
    /// The last `prepare` drew realtime lights.
    realtime: std::sync::atomic::AtomicBool,
    draw_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    lightmap_layout: wgpu::BindGroupLayout,
    frame_buffer: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    filtering: Filtering,
    shadow: ShadowMap,
    /// Cascades fitted by the last `prepare` (0: no shadow pass this frame).
    active_cascades: AtomicU32,
    /// Spot shadow maps the last `prepare` set up.
    active_spots: AtomicU32,
}

/// World unit vector along clip axis `k` (0: x, 1: y) of an orthographic
/// view-projection (its row k's direction).
fn axis(m: Mat4, k: usize) -> [f32; 4] {
    let r = m.row(k).truncate().normalize_or_zero();
    [r.x, r.y, r.z, 0.0]
}

/// The frame's point and spot lights as the shader reads them; `spots` gives
/// the shadowed ones' indices in `lights` and their shadow layers by position.
fn punctual_uniforms(
    lights: &[PunctualLight],
    spots: &[(usize, crate::shadow::SpotShadow)],
) -> [PunctualUniform; MAX_PUNCTUAL] {
    std::array::from_fn(|i| {
        let Some(l) = lights.get(i) else {
            return PunctualUniform::default();
        };
        let layer = spots.iter().position(|(k, _)| *k == i);
        // The spec's cone falloff: clamp(c·s + o, 0, 1)², s = 1/max(0.001,
        // cos inner − cos outer), o = −cos outer · s; a point light: s = 0, o = 1.
        let (scale, offset) = match l.cone {
            Some((inner, outer)) => {
                let s = 1.0 / (inner.cos() - outer.cos()).max(0.001);
                (s, -outer.cos() * s)
            }
            None => (0.0, 1.0),
        };
        let d = l.direction.normalize_or(Vec3::NEG_Z);
        PunctualUniform {
            position: [l.position.x, l.position.y, l.position.z, l.range.unwrap_or(0.0)],
            direction: [d.x, d.y, d.z, l.cone.is_some() as u32 as f32],
            intensity: [
                l.intensity.x,
                l.intensity.y,
                l.intensity.z,
                layer.map_or(-1.0, |k| k as f32),
            ],
            cone: [
                scale,
                offset,
                l.shadowmask.map_or(-1.0, |c| c.min(3) as f32),
                layer.map_or(0.0, |k| spots[k].1.texel),
            ],
        }
    })
}

pub(crate) fn texture_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

/// A depth texture array (shadow maps), read by the fragment stage.
fn depth_array_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Depth,
            view_dimension: wgpu::TextureViewDimension::D2Array,
            multisampled: false,
        },
        ..texture_entry(binding)
    }
}

/// A float texture read with textureLoad only (32-bit float is not filterable everywhere).
fn unfiltered_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: false },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        ..texture_entry(binding)
    }
}

fn sampler_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
        count: None,
    }
}

fn uniform_entry(dynamic: bool, size: u64) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: dynamic,
            min_binding_size: wgpu::BufferSize::new(size),
        },
        count: None,
    }
}

/// Group 0 of the scene pass: the frame's uniforms, the cascades' and the spots'
/// shadow maps and their comparison sampler.
fn frame_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("kiln frame layout"),
        entries: &[
            uniform_entry(false, std::mem::size_of::<FrameUniform>() as u64),
            depth_array_entry(1),
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                count: None,
            },
            depth_array_entry(4),
            wgpu::BindGroupLayoutEntry {
                binding: 5,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                count: None,
            },
        ],
    })
}

/// Group 3 of the scene pass: a draw's light map (E/π, L1, shadow mask and
/// their sampler), the light probes, its reflection probe and its sampler.
fn lightmap_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("kiln lightmap layout"),
        entries: &[
            texture_entry(0),
            sampler_entry(1),
            texture_entry(2),
            texture_entry(3),
            unfiltered_entry(4),
            unfiltered_entry(5),
            crate::reflection::cube_entry(6),
            sampler_entry(7),
        ],
    })
}

/// The scene pipeline for a colour target of `format`, culling `cull`; with
/// `blend`, glTF BLEND's: the fragment's alpha composites it over what is
/// drawn (source-over), and it writes no depth.
fn scene_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
    format: wgpu::TextureFormat,
    label: &str,
    (cull, variant, blend): (Option<wgpu::Face>, usize, bool),
) -> wgpu::RenderPipeline {
    let constants = [
        ("REALTIME", (variant & 1) as f64),
        ("PROBES", ((variant >> 1) & 1) as f64),
        ("REFLECT", ((variant >> 2) & 1) as f64),
        ("BLEND", blend as u32 as f64),
    ];
    let attributes = wgpu::vertex_attr_array![
        0 => Float32x3, 1 => Float32x3, 2 => Float32x4, 3 => Float32x2, 4 => Float32x2
    ];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: VERTEX_STRIDE,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: cull,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(!blend),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                ..Default::default()
            },
            targets: &[Some(wgpu::ColorTargetState {
                format,
                blend: blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The three cullings of the scene pipelines, by index: back faces, none
/// (double-sided), front faces (mirroring nodes).
const CULLINGS: [(&str, Option<wgpu::Face>); 3] = [
    ("kiln scene pipeline", Some(wgpu::Face::Back)),
    ("kiln scene pipeline (double-sided)", None),
    ("kiln scene pipeline (mirrored)", Some(wgpu::Face::Front)),
];

impl Renderer {
    /// Build the pipelines for a colour target of `format` (and [`DEPTH_FORMAT`]),
    /// with the default shadow map ([`ShadowSettings::default`]).
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat, filtering: Filtering) -> Renderer {
        Renderer::with_shadows(device, format, filtering, ShadowSettings::default())
    }

    /// [`Renderer::new`] with a shadow map built by `shadows`.
    pub fn with_shadows(
        device: &wgpu::Device,
        format: wgpu::TextureFormat,
        filtering: Filtering,
        shadows: ShadowSettings,
    ) -> Renderer {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("kiln scene shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shaders/scene.wgsl").into()),
        });
        let frame_layout = frame_layout(device);
        let draw_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kiln draw layout"),
            entries: &[uniform_entry(true, std::mem::size_of::<DrawUniform>() as u64)],
        });
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kiln material layout"),
            entries: &[
                texture_entry(0),
                texture_entry(1),
                sampler_entry(2),
                texture_entry(3),
                texture_entry(4),
            ],
        });
        let lightmap_layout = lightmap_layout(device);
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kiln pipeline layout"),
            bind_group_layouts: &[
                Some(&frame_layout),
                Some(&draw_layout),
                Some(&material_layout),
                Some(&lightmap_layout),
            ],
            ..Default::default()
        });
        let make = |variant: usize| {
            CULLINGS
                .map(|(label, cull)| scene_pipeline(device, &layout, &shader, format, label, (cull, variant, false)))
        };
        let frame_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kiln frame uniforms"),
            size: std::mem::size_of::<FrameUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let shadow = ShadowMap::new(device, &shader, &draw_layout, &material_layout, shadows);
        let frame_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kiln frame bind group"),
            layout: &frame_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: frame_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&shadow.array),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&shadow.sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: wgpu::BindingResource::TextureView(&shadow.spot_array),
                },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: wgpu::BindingResource::Sampler(&shadow.point_sampler),
                },
            ],
        });
        Renderer {
            pipelines: std::array::from_fn(make),
            blend_pipelines: Default::default(),
            shader,
            layout,
            format,
            eye: Mutex::new(Vec3::ZERO),
            realtime: std::sync::atomic::AtomicBool::new(true),
            draw_layout,
            material_layout,
            lightmap_layout,
            frame_buffer,
            frame_group,
            filtering,
            shadow,
            active_cascades: AtomicU32::new(0),
            active_spots: AtomicU32::new(0),
        }
    }

    /// The shadow map's settings (clamped to their ranges).
    pub fn shadow_settings(&self) -> ShadowSettings {
        self.shadow.settings
    }

    /// Write this frame's camera, light and exposure, and fit the shadow cascades
    /// to `scenes` (every scene the frame draws: their casters and receivers),
    /// before the passes begin.
    pub fn prepare(&self, queue: &wgpu::Queue, frame: &FrameParams, scenes: &[&GpuScene]) {
        let (dir, color) = match frame.light {
            Some(l) => {
                let to_light = -l.direction.normalize_or(Vec3::NEG_Y);
                (
                    [to_light.x, to_light.y, to_light.z, 1.0],
                    [l.illuminance.x, l.illuminance.y, l.illuminance.z, 0.0],
                )
            }
            None => ([0.0; 4], [0.0; 4]),
        };
        let bounds = scenes
            .iter()
            .filter_map(|s| s.bounds())
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
        let s = &self.shadow.settings;
        let cascades: Vec<Cascade> = match (frame.light.filter(|l| l.shadows), bounds) {
            (Some(l), Some(b)) => crate::shadow::fit_cascades(&frame.camera, frame.aspect, l.direction, b, s),
            _ => Vec::new(),
        };
        // The first MAX_SPOT_SHADOWS shadowed spots: a perspective map each.
        let spots: Vec<(usize, crate::shadow::SpotShadow)> = match bounds {
            Some(b) => frame
                .punctual
                .iter()
                .take(MAX_PUNCTUAL)
                .enumerate()
                .filter(|(_, l)| l.shadows && l.cone.is_some())
                .filter_map(|(i, l)| Some((i, crate::shadow::fit_spot(l, b, self.shadow.spot_size)?)))
                .take(MAX_SPOT_SHADOWS)
                .collect(),
            None => Vec::new(),
        };
        self.shadow.write(queue, &cascades, &spots);
        self.active_cascades.store(cascades.len() as u32, Ordering::Relaxed);
        self.active_spots.store(spots.len() as u32, Ordering::Relaxed);
        let realtime = frame.light.is_some() || !frame.punctual.is_empty();
        self.realtime.store(realtime, Ordering::Relaxed);
        *self.eye.lock().unwrap_or_else(|e| e.into_inner()) = frame.camera.position;
        let at = |i: usize, f: fn(&Cascade) -> f32| cascades.get(i).map_or(0.0, f);
        let (fwd, pos) = (frame.camera.forward, frame.camera.position);
        let channel = frame.light.and_then(|l| l.shadowmask).map_or(-1.0, |c| c.min(3) as f32);
        let u = FrameUniform {
            view_proj: frame.camera.view_proj(frame.aspect).to_cols_array(),
            light_dir: dir,
            light_color: color,
            params: [frame.exposure, frame.directional as u32 as f32, 0.0, 0.0],
            view_depth: [fwd.x, fwd.y, fwd.z, -fwd.dot(pos)],
            shadow: [cascades.len() as f32, channel, s.depth_bias, s.slope_bias],
            cascade_far: std::array::from_fn(|i| at(i, |c| c.far)),
            cascade_texel: std::array::from_fn(|i| at(i, |c| c.texel)),
            cascade_depth: std::array::from_fn(|i| at(i, |c| c.depth_scale)),
            light_right: cascades.first().map_or([0.0; 4], |c| axis(c.view_proj, 0)),
            light_up: cascades.first().map_or([0.0; 4], |c| axis(c.view_proj, 1)),
            cascades: std::array::from_fn(|i| cascades.get(i).map_or([0.0; 16], |c| c.view_proj.to_cols_array())),
            counts: [frame.punctual.len().min(MAX_PUNCTUAL) as f32, 0.0, 0.0, 0.0],
            punctual: punctual_uniforms(&frame.punctual, &spots),
            spot_view_proj: std::array::from_fn(|k| {
                spots.get(k).map_or([0.0; 16], |(_, m)| m.view_proj.to_cols_array())
            }),
            camera: [pos.x, pos.y, pos.z, 1.0],
        };
        queue.write_buffer(&self.frame_buffer, 0, bytes_of(&u));
    }

    /// Record the shadow map's depth passes: every caster of `scenes` into each
    /// cascade `prepare` fitted (nothing when the frame's light casts no
    /// shadows). Its own passes: record it before the pass that calls [`draw`](Self::draw).
    pub fn draw_shadows(&self, encoder: &mut wgpu::CommandEncoder, scenes: &[&GpuScene]) {
        let n = self.active_cascades.load(Ordering::Relaxed) as usize;
        let spots = self.active_spots.load(Ordering::Relaxed) as usize;
        // Cascades use the matrices in slots 0.., spots those from MAX_CASCADES.
        let passes = (self.shadow.layers.iter().enumerate().take(n)).chain(
            self.shadow
                .spot_layers
                .iter()
                .enumerate()
                .take(spots)
                .map(|(k, l)| (MAX_CASCADES + k, l)),
        );
        for (i, layer) in passes {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("kiln shadow pass"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: layer,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_pipeline(&self.shadow.pipeline);
            pass.set_bind_group(0, &self.shadow.cascade_group, &[(i as u64 * self.shadow.stride) as u32]);
            for scene in scenes {
                for d in &scene.draws {
                    if self.shadow.settings.casters == Casters::Dynamic && d.lightmapped {
                        continue;
                    }
                    let m = &scene.meshes[d.mesh];
                    // A MASK material casts only where it is there.
                    if d.masked {
                        pass.set_pipeline(&self.shadow.masked_pipeline);
                        pass.set_bind_group(2, &scene.materials[d.material], &[]);
                    } else {
                        pass.set_pipeline(&self.shadow.pipeline);
                    }
                    pass.set_bind_group(1, &scene.draw_group, &[d.uniform_offset]);
                    pass.set_vertex_buffer(0, m.vertices.slice(..));
                    pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..m.index_count, 0, 0..1);
                }
            }
        }
    }

    /// Record every draw of `scene` into the caller's pass: its opaque and
    /// MASK draws ([`Self::draw_opaque`]), then its BLEND draws
    /// ([`Self::draw_blended`]). A frame of several scenes draws every
    /// scene's opaque draws first, then all their BLEND draws in one call, so
    /// that each composites over all the opaque surfaces behind it.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, scene: &GpuScene) {
        self.draw_opaque(pass, scene);
        self.draw_blended(pass, &[scene]);
    }

    /// Record `scene`'s opaque and MASK draws, in the scene's order.
    pub fn draw_opaque(&self, pass: &mut wgpu::RenderPass<'_>, scene: &GpuScene) {
        pass.set_bind_group(0, &self.frame_group, &[]);
        let realtime = self.realtime.load(Ordering::Relaxed);
        for d in scene.draws.iter().filter(|d| !d.blend) {
            let (variant, cull) = d.pipeline(realtime);
            pass.set_pipeline(&self.pipelines[variant][cull]);
            scene.record(pass, d);
        }
    }

    /// Record the BLEND draws of `scenes`, back to front (by the distance from
    /// the last `prepare`'s camera to their instance's bounds' centre), each
    /// composited over what is drawn before it: after every opaque draw.
    pub fn draw_blended(&self, pass: &mut wgpu::RenderPass<'_>, scenes: &[&GpuScene]) {
        pass.set_bind_group(0, &self.frame_group, &[]);
        let realtime = self.realtime.load(Ordering::Relaxed);
        let eye = *self.eye.lock().unwrap_or_else(|e| e.into_inner());
        let mut blended: Vec<(f32, &GpuScene, &GpuDraw)> = scenes
            .iter()
            .flat_map(|&s| s.draws.iter().filter(|d| d.blend).map(move |d| (s, d)))
            .map(|(s, d)| (s.instance_centre(d.instance).distance_squared(eye), s, d))
            .collect();
        // Farthest first; equal distances in the scenes' order.
        blended.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (_, scene, d) in blended {
            let (variant, cull) = d.pipeline(realtime);
            // Built at upload (see `GpuScene::upload`), except for a target
            // format that cannot blend: drawn opaque there.
            let p = self.blend_pipelines[variant][cull].get();
            pass.set_pipeline(p.unwrap_or(&self.pipelines[variant][cull]));
            scene.record(pass, d);
        }
    }

    /// The BLEND pipeline of `variant` and `cull`, built on first use; none
    /// where the target format cannot blend on `device` (32-bit float without
    /// `FLOAT32_BLENDABLE`).
    fn blend_pipeline(&self, device: &wgpu::Device, (variant, cull): (usize, usize)) {
        let blendable = self
            .format
            .guaranteed_format_features(device.features())
            .flags
            .contains(wgpu::TextureFormatFeatureFlags::BLENDABLE);
        if !blendable {
            return;
        }
        let (label, face) = CULLINGS[cull];
        self.blend_pipelines[variant][cull].get_or_init(|| {
            scene_pipeline(
                device,
                &self.layout,
                &self.shader,
                self.format,
                label,
                (face, variant, true),
            )
        });
    }
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

struct GpuDraw {
    /// The scene instance that draws it.
    instance: usize,
    mesh: usize,
    material: usize,
    lightmap: usize,
    /// Has a light map (a static receiver); without one it is dynamic.
    lightmapped: bool,
    /// Lit by the scene's probes (dynamic, and the scene has some).
    probe_lit: bool,
    /// The reflection probe it reads, if the scene has any.
    reflection: Option<usize>,
    uniform_offset: u32,
    uniform: DrawUniform,
    double_sided: bool,
    /// Drawn by a mirroring node: its front faces are clockwise on screen.
    mirrored: bool,
    /// Its material is glTF MASK: the shadow pass tests its alpha.
    masked: bool,
    /// Its material is glTF BLEND: drawn last, composited by its alpha.
    blend: bool,
}

impl GpuDraw {
    /// Its scene pipeline: (variant, culling), the variant's realtime bit from
    /// `realtime`.
    fn pipeline(&self, realtime: bool) -> (usize, usize) {
        let variant =
            realtime as usize | ((self.probe_lit as usize) << 1) | ((self.reflection.is_some() as usize) << 2);
        let cull = if self.double_sided {
            1
        } else if self.mirrored {
            2
        } else {
            0
        };
        (variant, cull)
    }
}

/// A scene on the GPU: vertex and index buffers, textures with MIP chains, light
/// maps (`Rgba16Float`, one level), and one uniform block per draw.
pub struct GpuScene {
    meshes: Vec<GpuMesh>,
    /// Bind groups: one per material, then the default material last.
    materials: Vec<wgpu::BindGroup>,
    /// Bind groups: per light map (then a black one for unlit instances), one
    /// per reflection probe and one without: group `lightmap ×
    /// reflection_slots + probe`.
    lightmaps: Vec<wgpu::BindGroup>,
    /// Reflection probes + 1.
    reflection_slots: usize,
    /// The scene's reflection probes' positions and boxes, for moving objects.
    reflections: Vec<kiln_scene::reflection::ReflectionProbe>,
    draw_group: wgpu::BindGroup,
    draw_buffer: wgpu::Buffer,
    draws: Vec<GpuDraw>,
    /// Per instance: its meshes' bounds in its own space, and its transform.
    instances: Vec<(Option<(Vec3, Vec3)>, Mat4)>,
}

fn upload_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    format: wgpu::TextureFormat,
    levels: &[(u32, u32, Vec<u8>)],
    bytes_per_texel: u32,
) -> wgpu::TextureView {
    let (w, h, _) = levels[0];
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (level, (lw, lh, data)) in levels.iter().enumerate() {
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: level as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            data,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(lw * bytes_per_texel),
                rows_per_image: Some(*lh),
            },
            wgpu::Extent3d {
                width: *lw,
                height: *lh,
                depth_or_array_layers: 1,
            },
        );
    }
    texture.create_view(&wgpu::TextureViewDescriptor {
        label: Some(label),
        ..Default::default()
    })
}

impl GpuScene {
    /// Upload `scene` for drawing with `renderer`; a scene that fails
    /// [`SceneData::validate`] is refused with its message.
    pub fn upload(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        renderer: &Renderer,
        scene: &SceneData,
    ) -> Result<GpuScene, crate::RuntimeError> {
        scene.validate().map_err(crate::RuntimeError::InvalidScene)?;
        let probes = probe_textures(device, queue, scene)?;
        let cubes = crate::reflection::upload(device, queue, scene.reflections.as_ref())?;
        let (draw_group, draw_buffer, draws) = draw_uniforms(device, renderer, scene);
        // BLEND draws' pipelines, with and without realtime lights (which
        // each frame's `prepare` decides), and a single-sided one's culling
        // also as `set_world` may mirror it.
        for d in draws.iter().filter(|d| d.blend) {
            for realtime in [false, true] {
                let (variant, cull) = d.pipeline(realtime);
                let culls: &[usize] = if cull == 1 { &[1] } else { &[0, 2] };
                for &cull in culls {
                    renderer.blend_pipeline(device, (variant, cull));
                }
            }
        }
        let instances = scene
            .instances
            .iter()
            .map(|inst| {
                let local = inst
                    .meshes
                    .iter()
                    .flat_map(|&m| &scene.meshes[m].positions)
                    .fold(None, |b: Option<(Vec3, Vec3)>, &p| {
                        Some(b.map_or((p, p), |(lo, hi)| (lo.min(p), hi.max(p))))
                    });
                (local, inst.world)
            })
            .collect();
        Ok(GpuScene {
            meshes: upload_meshes(device, scene),
            materials: material_groups(device, queue, renderer, scene),
            lightmaps: lightmap_groups(device, queue, renderer, scene, &probes, &cubes),
            reflection_slots: cubes.len(),
            reflections: scene.reflections.as_ref().map_or(Vec::new(), |r| r.file.probes.clone()),
            draw_group,
            draw_buffer,
            draws,
            instances,
        })
    }

    /// Move instance `instance` (an index into the uploaded
    /// [`SceneData::instances`]) to `world`: a moving object's transform, written
    /// before the frame's passes. Its light map, if any, stays where it was baked.
    pub fn set_world(&mut self, queue: &wgpu::Queue, instance: usize, world: Mat4) -> Result<(), crate::RuntimeError> {
        let bad = |m: String| crate::RuntimeError::InvalidScene(m);
        if instance >= self.instances.len() {
            return Err(bad(format!(
                "instance {instance} does not exist ({} uploaded)",
                self.instances.len()
            )));
        }
        if !world.is_finite() || glam::Mat3::from_mat4(world).determinant() == 0.0 {
            return Err(bad(format!(
                "instance {instance}: the transform is singular, NaN or Inf"
            )));
        }
        self.instances[instance].1 = world;
        let (normal_matrix, mirrored) = normal_matrix(world);
        // A moving object reads the probe nearest its new centre.
        let centre = self.instances[instance].0.map_or(world.w_axis.truncate(), |(lo, hi)| {
            world.transform_point3((lo + hi) * 0.5)
        });
        let probe = crate::reflection::nearest(&self.reflections, centre);
        for d in self.draws.iter_mut().filter(|d| d.instance == instance) {
            if let Some(k) = probe {
                d.reflection = Some(k);
                d.uniform.reflection = crate::reflection::ReflectionUniform::of(&self.reflections[k]);
            }
            d.uniform.model = world.to_cols_array();
            d.uniform.normal_matrix = normal_matrix.to_cols_array();
            d.uniform.flags[2] = mirrored as u32;
            d.mirrored = mirrored;
            queue.write_buffer(&self.draw_buffer, d.uniform_offset as u64, bytes_of(&d.uniform));
        }
        Ok(())
    }

    /// Record draw `d`: its bind groups and buffers, the pipeline set.
    fn record(&self, pass: &mut wgpu::RenderPass<'_>, d: &GpuDraw) {
        let m = &self.meshes[d.mesh];
        pass.set_bind_group(1, &self.draw_group, &[d.uniform_offset]);
        pass.set_bind_group(2, &self.materials[d.material], &[]);
        let group = d.lightmap * self.reflection_slots + d.reflection.unwrap_or(self.reflection_slots - 1);
        pass.set_bind_group(3, &self.lightmaps[group], &[]);
        pass.set_vertex_buffer(0, m.vertices.slice(..));
        pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..m.index_count, 0, 0..1);
    }

    /// The world centre of instance `i`'s bounds as placed now (its origin
    /// when it has no vertices), as [`SceneData::instance_centre`].
    fn instance_centre(&self, i: usize) -> Vec3 {
        let (local, world) = &self.instances[i];
        local.map_or(world.w_axis.truncate(), |(lo, hi)| {
            world.transform_point3((lo + hi) * 0.5)
        })
    }

    /// World bounds of every instance as placed now (None for an empty scene).
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        self.instances
            .iter()
            .filter_map(|(local, world)| {
                let pts = crate::shadow::corners((*local)?).map(|c| world.transform_point3(c));
                pts.into_iter().fold(None, |b: Option<(Vec3, Vec3)>, q| {
                    Some(b.map_or((q, q), |(lo, hi)| (lo.min(q), hi.max(q))))
                })
            })
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
    }
}

/// The normal matrix (inverse transpose, in a mat4) of `world`, and whether it
/// mirrors (det < 0 reverses the winding, glTF 2.0 §3.7.2.1).
fn normal_matrix(world: Mat4) -> (Mat4, bool) {
    let m = glam::Mat3::from_mat4(world);
    (Mat4::from_mat3(m.inverse().transpose()), m.determinant() < 0.0)
}

/// Vertex (position, normal, tangent, uv0, uv1: 14 floats) and index buffers of every mesh.
fn upload_meshes(device: &wgpu::Device, scene: &SceneData) -> Vec<GpuMesh> {
    scene
        .meshes
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut v: Vec<f32> = Vec::with_capacity(m.positions.len() * 14);
            for k in 0..m.positions.len() {
                v.extend(m.positions[k].to_array());
                v.extend(m.normals[k].to_array());
                v.extend(m.tangents[k].to_array());
                v.extend(m.uv0[k].to_array());
                v.extend(m.uv1[k].to_array());
            }
            let bytes: Vec<u8> = v.iter().flat_map(|f| f.to_le_bytes()).collect();
            let ibytes: Vec<u8> = m.indices.iter().flat_map(|i| i.to_le_bytes()).collect();
            GpuMesh {
                vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(&format!("kiln mesh {i} vertices")),
                    contents: &bytes,
                    usage: wgpu::BufferUsages::VERTEX,
                }),
                indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(&format!("kiln mesh {i} indices")),
                    contents: &ibytes,
                    usage: wgpu::BufferUsages::INDEX,
                }),
                index_count: m.indices.len() as u32,
            }
        })
        .collect()
}

/// One bind group per material, then the default material's: base colour, normal
/// and emissive textures (each image uploaded once per role, with its MIP chain)
/// and the material sampler (trilinear and anisotropic as configured).
fn material_groups(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    renderer: &Renderer,
    scene: &SceneData,
) -> Vec<wgpu::BindGroup> {
    let f = renderer.filtering;
    let material_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("kiln material sampler"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        address_mode_w: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: if f.trilinear {
            wgpu::MipmapFilterMode::Linear
        } else {
            wgpu::MipmapFilterMode::Nearest
        },
        anisotropy_clamp: f.anisotropy.clamp(1, 16),
        ..Default::default()
    });
    let mut views = std::collections::HashMap::new();
    let mut view_of = |img: Option<usize>, role: Role| -> wgpu::TextureView {
        let key = (img, role as u8);
        views
            .entry(key)
            .or_insert_with(|| {
                let (levels, label) = match img.and_then(|i| scene.images.get(i)) {
                    Some(im) => (mips::chain(im, role), format!("kiln image {img:?} ({role:?})")),
                    None => {
                        let flat = match role {
                            Role::Color | Role::Data => [255u8, 255, 255, 255],
                            Role::Normal => [128u8, 128, 255, 255],
                        };
                        (vec![(1, 1, flat.to_vec())], format!("kiln default {role:?} texture"))
                    }
                };
                let format = match role {
                    Role::Color => wgpu::TextureFormat::Rgba8UnormSrgb,
                    Role::Normal | Role::Data => wgpu::TextureFormat::Rgba8Unorm,
                };
                upload_texture(device, queue, &label, format, &levels, 4)
            })
            .clone()
    };
    let default_material = crate::scene::MaterialData::default();
    scene
        .materials
        .iter()
        .chain(std::iter::once(&default_material))
        .enumerate()
        .map(|(i, m)| {
            let base = view_of(m.base_color_texture, Role::Color);
            let normal = view_of(m.normal_texture, Role::Normal);
            let emissive = view_of(m.emissive_texture, Role::Color);
            let metallic_roughness = view_of(m.metallic_roughness_texture, Role::Data);
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&format!("kiln material {i}")),
                layout: &renderer.material_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&base),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::TextureView(&normal),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: wgpu::BindingResource::Sampler(&material_sampler),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: wgpu::BindingResource::TextureView(&emissive),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: wgpu::BindingResource::TextureView(&metallic_roughness),
                    },
                ],
            })
        })
        .collect()
}

/// One bind group per light map, then a black one for unlit instances: E/π as
/// `Rgba16Float`, one level (MIPs would bleed across charts), clamped bilinear;
/// its L1 image and its shadow mask (`Rgba8Unorm`) beside it.
fn lightmap_groups(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    renderer: &Renderer,
    scene: &SceneData,
    (probe_sh, probe_vis): &(wgpu::TextureView, wgpu::TextureView),
    cubes: &[wgpu::TextureView],
) -> Vec<wgpu::BindGroup> {
    let cube_sampler = crate::reflection::sampler(device);
    let lightmap_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("kiln lightmap sampler"),
        address_mode_u: wgpu::AddressMode::ClampToEdge,
        address_mode_v: wgpu::AddressMode::ClampToEdge,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        ..Default::default()
    });
    let black = crate::Lightmap {
        width: 1,
        height: 1,
        texels: vec![[0.0; 4]],
        directional: None,
        shadowmask: None,
    };
    let half = |texels: &[[f32; 4]]| -> Vec<u8> {
        texels
            .iter()
            .flat_map(|t| t.map(|v| half::f16::from_f32(v).to_le_bytes()))
            .flatten()
            .collect()
    };
    scene
        .lightmaps
        .iter()
        .chain(std::iter::once(&black))
        .enumerate()
        .flat_map(|(i, lm)| {
            // E/π as half floats (filterable everywhere, unlike 32-bit float).
            let view = upload_texture(
                device,
                queue,
                &format!("kiln lightmap {i}"),
                wgpu::TextureFormat::Rgba16Float,
                &[(lm.width as u32, lm.height as u32, half(&lm.texels))],
                8,
            );
            // Its L1 layers stacked vertically (a black texel when it has none).
            let (dw, dh, dir) = match &lm.directional {
                Some(d) => (lm.width, lm.height * d.mode.layers(), half(&d.texels)),
                None => (1, 1, half(&[[0.0; 4]])),
            };
            let dir_view = upload_texture(
                device,
                queue,
                &format!("kiln lightmap {i} directional"),
                wgpu::TextureFormat::Rgba16Float,
                &[(dw as u32, dh as u32, dir)],
                8,
            );
            let mask_view = upload_mask(device, queue, i, lm);
            cubes
                .iter()
                .map(|cube| (i, view.clone(), dir_view.clone(), mask_view.clone(), cube))
                .collect::<Vec<_>>()
        })
        .map(|(i, view, dir_view, mask_view, cube)| {
            let views = [&view, &dir_view, &mask_view, probe_sh, probe_vis, cube];
            lightmap_group(
                device,
                &renderer.lightmap_layout,
                i,
                views,
                [&lightmap_sampler, &cube_sampler],
            )
        })
        .collect()
}

/// The group-3 bind group of light map `i`: `views` are its E/π, L1 and
/// shadow mask, the probes' SH and visibility and a reflection cube (bindings
/// 0, 2, 3, 4, 5, 6), `samplers` the light map's (1) and the cube's (7).
fn lightmap_group<'a>(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    i: usize,
    views: [&'a wgpu::TextureView; 6],
    [lightmap_sampler, cube_sampler]: [&'a wgpu::Sampler; 2],
) -> wgpu::BindGroup {
    fn view(binding: u32, v: &wgpu::TextureView) -> wgpu::BindGroupEntry<'_> {
        wgpu::BindGroupEntry {
            binding,
            resource: wgpu::BindingResource::TextureView(v),
        }
    }
    let [lm, dir, mask, sh, vis, cube] = views;
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(&format!("kiln lightmap {i}")),
        layout,
        entries: &[
            view(0, lm),
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::Sampler(lightmap_sampler),
            },
            view(2, dir),
            view(3, mask),
            view(4, sh),
            view(5, vis),
            view(6, cube),
            wgpu::BindGroupEntry {
                binding: 7,
                resource: wgpu::BindingResource::Sampler(cube_sampler),
            },
        ],
    })
}

/// Light map `i`'s shadow mask as `Rgba8Unorm` (white, no shadow, without one).
fn upload_mask(device: &wgpu::Device, queue: &wgpu::Queue, i: usize, lm: &crate::Lightmap) -> wgpu::TextureView {
    let (mw, mh, mask) = match &lm.shadowmask {
        Some(m) => (
            lm.width,
            lm.height,
            m.iter()
                .flat_map(|t| t.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8))
                .collect(),
        ),
        None => (1, 1, vec![255u8; 4]),
    };
    upload_texture(
        device,
        queue,
        &format!("kiln shadowmask {i}"),
        wgpu::TextureFormat::Rgba8Unorm,
        &[(mw as u32, mh as u32, mask)],
        4,
    )
}

/// The scene's light probes as two textures (see [`PROBES_PER_ROW`]); 1×1
/// zeros without probes. A grid too large for the device's textures is an error.
fn probe_textures(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    scene: &SceneData,
) -> Result<(wgpu::TextureView, wgpu::TextureView), crate::RuntimeError> {
    use kiln_scene::probes::VISIBILITY_SIDE as SIDE;
    let Some(p) = &scene.probes else {
        let sh = upload_texture(
            device,
            queue,
            "kiln probes (none)",
            wgpu::TextureFormat::Rgba32Float,
            &[(1, 1, vec![0; 16])],
            16,
        );
        let vis = upload_texture(
            device,
            queue,
            "kiln probe visibility (none)",
            wgpu::TextureFormat::Rg32Float,
            &[(1, 1, vec![0; 8])],
            8,
        );
        return Ok((sh, vis));
    };
    let n = p.file.probes.len();
    let rows = n.div_ceil(PROBES_PER_ROW);
    let max = device.limits().max_texture_dimension_2d as usize;
    if rows * SIDE > max {
        return Err(crate::RuntimeError::InvalidScene(format!(
            "{n} light probes: their visibility texture would be {} texels tall, this device allows {max}",
            rows * SIDE
        )));
    }
    let (w_sh, w_vis) = (PROBES_PER_ROW * 9, PROBES_PER_ROW * SIDE);
    let mut sh = vec![0f32; w_sh * rows * 4];
    let mut vis = vec![0f32; w_vis * rows * SIDE * 2];
    for (i, probe) in p.file.probes.iter().enumerate() {
        let (col, row) = (i % PROBES_PER_ROW, i / PROBES_PER_ROW);
        for (k, c) in probe.sh.iter().enumerate() {
            let at = (row * w_sh + col * 9 + k) * 4;
            sh[at..at + 3].copy_from_slice(c);
            sh[at + 3] = if k == 0 { probe.valid as u32 as f32 } else { 0.0 };
        }
        for (t, m) in p.visibility[i * SIDE * SIDE..(i + 1) * SIDE * SIDE].iter().enumerate() {
            let (x, y) = (col * SIDE + t % SIDE, row * SIDE + t / SIDE);
            let at = (y * w_vis + x) * 2;
            vis[at..at + 2].copy_from_slice(m);
        }
    }
    let bytes = |v: &[f32]| v.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>();
    Ok((
        upload_texture(
            device,
            queue,
            "kiln probes",
            wgpu::TextureFormat::Rgba32Float,
            &[(w_sh as u32, rows as u32, bytes(&sh))],
            16,
        ),
        upload_texture(
            device,
            queue,
            "kiln probe visibility",
            wgpu::TextureFormat::Rg32Float,
            &[(w_vis as u32, (rows * SIDE) as u32, bytes(&vis))],
            8,
        ),
    ))
}

/// One uniform block per (instance, mesh) draw at the device's offset alignment,
/// in one buffer, and the draws that index it.
fn draw_uniforms(
    device: &wgpu::Device,
    renderer: &Renderer,
    scene: &SceneData,
) -> (wgpu::BindGroup, wgpu::Buffer, Vec<GpuDraw>) {
    let default_material = crate::scene::MaterialData::default();
    let align = device.limits().min_uniform_buffer_offset_alignment.max(1) as usize;
    let stride = std::mem::size_of::<DrawUniform>().div_ceil(align) * align;
    let mut blocks = Vec::new();
    let mut draws = Vec::new();
    let probes_list = scene.reflections.as_ref().map_or(&[][..], |r| &r.file.probes[..]);
    for (ii, inst) in scene.instances.iter().enumerate() {
        let (normal_matrix, mirrored) = normal_matrix(inst.world);
        // Each instance reads the reflection probe nearest its bounds' centre.
        let reflection = crate::reflection::nearest(probes_list, scene.instance_centre(ii));
        for &mi in &inst.meshes {
            let mesh = &scene.meshes[mi];
            let mat_index = mesh.material.filter(|&m| m < scene.materials.len());
            let mat = mat_index.map_or(&default_material, |m| &scene.materials[m]);
            let lm = inst.lightmap.filter(|l| l.atlas < scene.lightmaps.len());
            let u = DrawUniform {
                model: inst.world.to_cols_array(),
                normal_matrix: normal_matrix.to_cols_array(),
                lightmap_scale_offset: lm.map_or([1.0, 1.0, 0.0, 0.0], |l| l.scale_offset),
                base_color: mat.base_color.to_array(),
                emissive: [mat.emissive.x, mat.emissive.y, mat.emissive.z, mat.normal_scale],
                flags: [
                    lm.is_some() as u32,
                    mat.normal_texture.is_some() as u32,
                    mirrored as u32,
                    // Layers of the atlas's directional image (0: none).
                    lm.and_then(|l| scene.lightmaps[l.atlas].directional.as_ref())
                        .map_or(0, |d| d.mode.layers() as u32),
                ],
                probe_grid: scene.probes.as_ref().map_or([0.0; 4], |p| {
                    let g = &p.file.grid;
                    [g.origin[0], g.origin[1], g.origin[2], g.spacing]
                }),
                probe_counts: scene.probes.as_ref().map_or([0; 4], |p| {
                    let c = p.file.grid.counts;
                    [c[0], c[1], c[2], lm.is_none() as u32]
                }),
                material: [
                    mat.metallic,
                    mat.roughness,
                    mat.metallic_roughness_texture.is_some() as u32 as f32,
                    // MASK's cutoff; −1: every fragment is kept.
                    mat.alpha_cutoff.map_or(-1.0, |c| c.max(0.0)),
                ],
                reflection: reflection.map_or_else(Default::default, |k| {
                    crate::reflection::ReflectionUniform::of(&probes_list[k])
                }),
            };
            let offset = blocks.len();
            blocks.extend_from_slice(bytes_of(&u));
            blocks.resize(offset + stride, 0);
            draws.push(GpuDraw {
                instance: ii,
                mesh: mi,
                material: mat_index.unwrap_or(scene.materials.len()),
                lightmap: lm.map_or(scene.lightmaps.len(), |l| l.atlas),
                lightmapped: lm.is_some(),
                probe_lit: lm.is_none() && scene.probes.is_some(),
                reflection,
                uniform_offset: offset as u32,
                uniform: u,
                double_sided: mat.double_sided,
                mirrored,
                masked: mat.alpha_cutoff.is_some(),
                blend: mat.blend,
            });
        }
    }
    if blocks.is_empty() {
        blocks.resize(stride, 0);
    }
    let draw_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("kiln draw uniforms"),
        contents: &blocks,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    });
    let draw_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("kiln draw bind group"),
        layout: &renderer.draw_layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &draw_buffer,
                offset: 0,
                size: wgpu::BufferSize::new(std::mem::size_of::<DrawUniform>() as u64),
            }),
        }],
    });
    (draw_group, draw_buffer, draws)
}
