//! Shadow maps for the realtime directional light (the lecture's "shadow maps for
//! moving objects over light maps"; docs/CONVENTIONS.md, "Mixed lighting").
//!
//! One step per function:
//! - [`fit_cascades`]: split the view into cascades (the practical split scheme of
//!   Zhang et al., "Parallel-Split Shadow Maps", 2006), bound each slice by a
//!   sphere, and give it an orthographic projection along the light whose centre
//!   is snapped to whole shadow-map texels, so a moving camera does not make the
//!   edges shimmer ("Common Techniques to Improve Shadow Depth Maps", Microsoft
//!   docs). The depth range reaches back to every caster up-light of the slice.
//! - `ShadowMap`: the GPU side: a `Depth32Float` 2D array (a layer per cascade),
//!   a depth-only pipeline that draws the casters into it, and the comparison
//!   sampler the scene pass filters it with.
//!
//! The scene pass (`shaders/scene.wgsl`, `shadow_term`) picks the cascade by view
//! depth and filters with PCF over the 4×4 texels around the receiver, weighted
//! as 3×3 taps one texel apart of a 2×2 bilinear comparison, each texel compared
//! with the depth the receiver's triangle plane (from screen-space derivatives)
//! has at that texel's centre: receiver-plane depth bias (Isidoro, GDC 2006).
//! Exact for flat receivers, it needs only a small constant and slope bias
//! (`depth_bias`, `slope_bias`), so light leaks only within half a texel of an
//! occluder (into a room's corners, say), and nothing moves a shadow edge
//! sideways (a normal offset would: by its length / tan(elevation) on a floor,
//! 5.7× at 10°). Spots keep a plain constant + slope-scaled bias (a perspective
//! map's depth is not linear across the plane).

use crate::camera::Camera;
use glam::{Mat4, Vec3};

/// Depth format of the shadow map.
pub const SHADOW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The most cascades a shadow map has.
pub const MAX_CASCADES: usize = 4;

/// Which instances draw into the shadow map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Casters {
    /// Every instance (baked-indirect; Unity's Distance Shadowmask).
    #[default]
    All,
    /// Only instances without a light map (the dynamic ones): with a shadow
    /// mask, the static shadows come from the mask (Unity's Shadowmask mode).
    Dynamic,
}

/// How the renderer's shadow map is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowSettings {
    /// Side of each cascade's map, texels (16..=8192).
    pub size: u32,
    /// Cascades, 1..=[`MAX_CASCADES`].
    pub cascades: u32,
    /// Shadows end this far from the camera (view depth, scene units); beyond,
    /// only a shadow mask shadows. None: as far as the scene reaches in view.
    pub distance: Option<f32>,
    pub casters: Casters,
    /// Depth bias of the cascades, in texels (world size of one) of each: what
    /// the receiver-plane depth leaves to cover (depth rounding, curved receivers).
    pub depth_bias: f32,
    /// Further bias per unit of tan θ (θ: the angle between the receiver's
    /// normal and the light; tan θ clamped at 10), in texels.
    pub slope_bias: f32,
}

impl Default for ShadowSettings {
    fn default() -> Self {
        ShadowSettings {
            size: 2048,
            cascades: 3,
            distance: None,
            casters: Casters::All,
            // The receiver-plane depth is exact for flat receivers: a little
            // for rounding and curvature (no acne at 10° elevation, and light
            // leaks into corners no wider than this, tests/shadows.rs).
            depth_bias: 0.5,
            slope_bias: 0.2,
        }
    }
}

impl ShadowSettings {
    /// The settings with every field in its range.
    pub fn clamped(self) -> ShadowSettings {
        ShadowSettings {
            size: self.size.clamp(16, 8192),
            cascades: self.cascades.clamp(1, MAX_CASCADES as u32),
            distance: self.distance.filter(|d| d.is_finite() && *d > 0.0),
            depth_bias: non_negative(self.depth_bias),
            slope_bias: non_negative(self.slope_bias),
            ..self
        }
    }
}

/// `v` if it is a finite non-negative number, else 0.
fn non_negative(v: f32) -> f32 {
    if v.is_finite() { v.max(0.0) } else { 0.0 }
}

/// One cascade: where it ends, its light projection and its texel size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cascade {
    /// View depth at which the cascade ends (it starts where the one before ends).
    pub far: f32,
    /// World → the cascade's clip space (x, y in [−1, 1], depth in [0, 1]).
    pub view_proj: Mat4,
    /// World size of one shadow-map texel.
    pub texel: f32,
    /// Depth (0..1) per world unit along the light.
    pub depth_scale: f32,
}

/// The view-space depth of `p` from `camera`.
fn view_depth(camera: &Camera, p: Vec3) -> f32 {
    (p - camera.position).dot(camera.forward)
}

/// The 8 corners of the box (lo, hi).
pub(crate) fn corners((lo, hi): (Vec3, Vec3)) -> [Vec3; 8] {
    std::array::from_fn(|k| {
        Vec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// Cascades for a light travelling along `direction` seen by `camera`: the view
/// from its near plane to the nearest of its far plane, `settings.distance` and
/// the farthest point of `bounds` (every caster and receiver), split by
/// λ = 0.75 of the logarithmic and 0.25 of the uniform scheme. Empty when
/// the scene lies wholly behind the camera or beyond the distance.
pub fn fit_cascades(
    camera: &Camera,
    aspect: f32,
    direction: Vec3,
    bounds: (Vec3, Vec3),
    settings: &ShadowSettings,
) -> Vec<Cascade> {
    let s = settings.clamped();
    let box_corners = corners(bounds);
    let (zmin, zmax) = box_corners
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &p| {
            let z = view_depth(camera, p);
            (a.min(z), b.max(z))
        });
    let near = camera.near.max(zmin);
    let far = camera.far.min(zmax).min(s.distance.unwrap_or(f32::INFINITY));
    if !near.is_finite() || !far.is_finite() || far <= near {
        return Vec::new();
    }
    let l = direction.normalize_or(Vec3::NEG_Y);
    // The light's rotation: looking along l, any up not parallel to it.
    let up = if l.y.abs() > 0.99 { Vec3::Z } else { Vec3::Y };
    let rot = glam::camera::rh::view::look_to_mat4(Vec3::ZERO, l, up);
    let n = s.cascades as usize;
    let tan = (camera.fov_y * 0.5).tan();
    let right = camera.forward.cross(camera.up);
    let slice_corners = |z: f32| {
        let (hy, hx) = (z * tan, z * tan * aspect);
        let c = camera.position + camera.forward * z;
        [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
            .map(|(sx, sy)| c + right * (hx * sx) + camera.up * (hy * sy))
    };
    let split = |i: usize| {
        let t = i as f32 / n as f32;
        0.75 * near * (far / near).powf(t) + 0.25 * (near + (far - near) * t)
    };
    (0..n)
        .map(|i| {
            let (z0, z1) = (
                if i == 0 { near } else { split(i) },
                if i + 1 == n { far } else { split(i + 1) },
            );
            let pts: Vec<Vec3> = slice_corners(z0).into_iter().chain(slice_corners(z1)).collect();
            let centre = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
            let radius = pts.iter().map(|p| p.distance(centre)).fold(0.0f32, f32::max).max(1e-6);
            let texel = 2.0 * radius / s.size as f32;
            // Snap the centre to whole texels in the light's plane (stable edges).
            let mut c = rot.transform_point3(centre);
            c.x = (c.x / texel).floor() * texel;
            c.y = (c.y / texel).floor() * texel;
            let eye = rot.inverse().transform_point3(c);
            let view = glam::camera::rh::view::look_to_mat4(eye, l, up);
            // Depth: from the farthest caster up-light to the slice's far side.
            // View space looks down −z, so a point's distance along l is −z.
            let reach = box_corners
                .iter()
                .map(|&p| -view.transform_point3(p).z)
                .fold(-radius, f32::min);
            let (z_near, z_far) = (reach - texel, radius + texel);
            let proj = glam::camera::rh::proj::directx::orthographic(-radius, radius, -radius, radius, z_near, z_far);
            Cascade {
                far: z1,
                view_proj: proj * view,
                texel,
                depth_scale: 1.0 / (z_far - z_near),
            }
        })
        .collect()
}

/// A spot light's shadow map: its projection, and the world size of a texel
/// at unit distance from the light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotShadow {
    pub view_proj: Mat4,
    pub texel: f32,
}

/// A perspective projection from a spot light along its axis covering its
/// outer cone (plus a texel), from 1/1000 of its reach to its reach: its range,
/// else the farthest corner of `bounds`. None for a point light, or a spot
/// wider than 170° (no single perspective map holds it).
pub fn fit_spot(light: &crate::gpu::PunctualLight, bounds: (Vec3, Vec3), size: u32) -> Option<SpotShadow> {
    let (_, outer) = light.cone?;
    let d = light.direction.normalize_or(Vec3::NEG_Z);
    let reach = corners(bounds)
        .iter()
        .map(|c| c.distance(light.position))
        .fold(0.0f32, f32::max);
    let far = light.range.map_or(reach, |r| r.min(reach)).max(1e-3);
    let half = outer + 2.0 * (outer.tan() / size as f32).atan();
    if !(half.is_finite() && half > 0.0 && half < 85f32.to_radians()) {
        return None;
    }
    let up = if d.y.abs() > 0.99 { Vec3::Z } else { Vec3::Y };
    let view = glam::camera::rh::view::look_to_mat4(light.position, d, up);
    let proj = glam::camera::rh::proj::directx::perspective(2.0 * half, 1.0, far * 1e-3, far);
    Some(SpotShadow {
        view_proj: proj * view,
        texel: 2.0 * half.tan() / size as f32,
    })
}

/// The GPU shadow maps: a depth layer per cascade, one per shadowed spot, the
/// caster pipeline, and the scene pass's comparison sampler.
pub(crate) struct ShadowMap {
    pub settings: ShadowSettings,
    /// One view per cascade, for the caster passes.
    pub layers: Vec<wgpu::TextureView>,
    /// Every layer, for the scene pass.
    pub array: wgpu::TextureView,
    /// Spot shadow maps: a layer per shadowed spot, and all of them.
    pub spot_layers: Vec<wgpu::TextureView>,
    pub spot_array: wgpu::TextureView,
    /// Side of a spot's map: half the cascades' (a spot covers less).
    pub spot_size: u32,
    pub sampler: wgpu::Sampler,
    /// The same comparison at one texel (nearest), for the receiver-plane taps.
    pub point_sampler: wgpu::Sampler,
    pub pipeline: wgpu::RenderPipeline,
    /// The same for glTF MASK casters: their fragments of alpha below the
    /// cutoff are discarded (the material's bind group at group 2).
    pub masked_pipeline: wgpu::RenderPipeline,
    /// Each cascade's view-projection at a stride of `stride` bytes.
    pub cascade_buffer: wgpu::Buffer,
    pub cascade_group: wgpu::BindGroup,
    pub stride: u64,
}

impl ShadowMap {
    pub fn new(
        device: &wgpu::Device,
        shader: &wgpu::ShaderModule,
        draw_layout: &wgpu::BindGroupLayout,
        material_layout: &wgpu::BindGroupLayout,
        settings: ShadowSettings,
    ) -> ShadowMap {
        let settings = settings.clamped();
        let (layers, array) = depth_layers(device, settings.size, settings.cascades, "kiln shadow cascade");
        let spot_size = (settings.size / 2).max(16);
        let (spot_layers, spot_array) = depth_layers(
            device,
            spot_size,
            crate::gpu::MAX_SPOT_SHADOWS as u32,
            "kiln spot shadow",
        );
        // Lit where the receiver's depth ≤ the stored one; bilinear = 2×2 PCF.
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("kiln shadow sampler"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let point_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("kiln shadow point sampler"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Nearest,
            min_filter: wgpu::FilterMode::Nearest,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let align = device.limits().min_uniform_buffer_offset_alignment.max(64) as u64;
        let stride = 64u64.div_ceil(align) * align;
        let cascade_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kiln shadow cascades"),
            size: stride * SLOTS as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let cascade_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kiln shadow cascade layout"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 3,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(64),
                },
                count: None,
            }],
        });
        let cascade_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kiln shadow cascade group"),
            layout: &cascade_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &cascade_buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(64),
                }),
            }],
        });
        let pipeline = caster_pipeline(device, shader, &[&cascade_layout, draw_layout], None);
        let masked_pipeline = caster_pipeline(device, shader, &[&cascade_layout, draw_layout], Some(material_layout));
        ShadowMap {
            masked_pipeline,
            settings,
            layers,
            array,
            spot_layers,
            spot_array,
            spot_size,
            sampler,
            point_sampler,
            pipeline,
            cascade_buffer,
            cascade_group,
            stride,
        }
    }

    /// Write the caster passes' matrices: cascades in slots 0.., spots (by
    /// their order in `spots`) from slot MAX_CASCADES.
    pub fn write(&self, queue: &wgpu::Queue, cascades: &[Cascade], spots: &[(usize, SpotShadow)]) {
        let mut bytes = vec![0u8; (self.stride * SLOTS as u64) as usize];
        let cascades = cascades.iter().take(MAX_CASCADES).map(|c| c.view_proj).enumerate();
        let spots = spots
            .iter()
            .take(crate::gpu::MAX_SPOT_SHADOWS)
            .map(|(_, s)| s.view_proj);
        for (i, m) in cascades.chain(spots.enumerate().map(|(k, m)| (MAX_CASCADES + k, m))) {
            let at = i * self.stride as usize;
            for (k, v) in m.to_cols_array().iter().enumerate() {
                bytes[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        queue.write_buffer(&self.cascade_buffer, 0, &bytes);
    }
}

/// Matrix slots of the caster passes: the cascades', then the spots'.
const SLOTS: usize = MAX_CASCADES + crate::gpu::MAX_SPOT_SHADOWS;

/// A `size`² depth texture of `count` layers: a view per layer (attachments)
/// and one of all (the scene pass).
fn depth_layers(
    device: &wgpu::Device,
    size: u32,
    count: u32,
    label: &str,
) -> (Vec<wgpu::TextureView>, wgpu::TextureView) {
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: size,
            height: size,
            depth_or_array_layers: count,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: SHADOW_FORMAT,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let layers = (0..count)
        .map(|i| {
            texture.create_view(&wgpu::TextureViewDescriptor {
                label: Some(label),
                dimension: Some(wgpu::TextureViewDimension::D2),
                base_array_layer: i,
                array_layer_count: Some(1),
                ..Default::default()
            })
        })
        .collect();
    let array = texture.create_view(&wgpu::TextureViewDescriptor {
        label: Some(label),
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    });
    (layers, array)
}

/// The depth-only pipeline that draws casters from the light (both faces);
/// with a material layout, the one for MASK casters, which reads their
/// TEXCOORD_0 and alpha and discards what is cut out.
fn caster_pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    layouts: &[&wgpu::BindGroupLayout; 2],
    material: Option<&wgpu::BindGroupLayout>,
) -> wgpu::RenderPipeline {
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("kiln shadow pipeline layout"),
        bind_group_layouts: &[Some(layouts[0]), Some(layouts[1]), material],
        ..Default::default()
    });
    // Position, and for MASK casters TEXCOORD_0 (after the normal and the
    // tangent: `gpu::VERTEX_STRIDE`'s layout).
    let position = wgpu::VertexAttribute {
        format: wgpu::VertexFormat::Float32x3,
        offset: 0,
        shader_location: 0,
    };
    let uv0 = wgpu::VertexAttribute {
        format: wgpu::VertexFormat::Float32x2,
        offset: 40,
        shader_location: 3,
    };
    let masked = material.is_some();
    let attributes: &[wgpu::VertexAttribute] = if masked { &[position, uv0] } else { &[position] };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(if masked {
            "kiln shadow caster pipeline (alpha mask)"
        } else {
            "kiln shadow caster pipeline"
        }),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some(if masked { "vs_shadow_masked" } else { "vs_shadow" }),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: crate::gpu::VERTEX_STRIDE,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes,
            })],
        },
        // Both faces cast: thin and open meshes shadow from either side.
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: SHADOW_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        // Depth only: no colour target; MASK casters run a fragment stage
        // for its discard.
        fragment: masked.then_some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_shadow_masked"),
            compilation_options: Default::default(),
            targets: &[],
        }),
        multiview_mask: None,
        cache: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::look_at(Vec3::new(0.0, 3.0, 6.0), Vec3::ZERO, 0.8, 0.1, 100.0)
    }

    #[test]
    fn every_slice_and_every_caster_lies_inside_its_cascade() {
        let bounds = (Vec3::new(-4.0, -0.5, -4.0), Vec3::new(4.0, 2.0, 4.0));
        let l = Vec3::new(0.3, -1.0, 0.2);
        let s = ShadowSettings::default();
        let cs = fit_cascades(&camera(), 1.5, l, bounds, &s);
        assert_eq!(cs.len(), 3);
        // Contiguous, increasing, ending at the scene's farthest view depth.
        let far = corners(bounds)
            .iter()
            .map(|&p| view_depth(&camera(), p))
            .fold(0.0, f32::max);
        assert!((cs[2].far - far).abs() < 1e-4 * far, "{} vs {far}", cs[2].far);
        assert!(cs[0].far < cs[1].far && cs[1].far < cs[2].far);
        let inside = |c: &Cascade, p: Vec3| {
            let q = c.view_proj.project_point3(p);
            q.x.abs() <= 1.0 + 1e-4 && q.y.abs() <= 1.0 + 1e-4 && (-1e-4..=1.0 + 1e-4).contains(&q.z)
        };
        let tan = (0.4f32).tan();
        let cam = camera();
        let right = cam.forward.cross(cam.up);
        for (i, c) in cs.iter().enumerate() {
            let z0 = if i == 0 { cam.near.max(0.1) } else { cs[i - 1].far };
            for z in [z0, c.far] {
                for (sx, sy) in [(-1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0)] {
                    let p = cam.position + cam.forward * z + right * (sx * z * tan * 1.5) + cam.up * (sy * z * tan);
                    assert!(inside(c, p), "cascade {i}: slice corner {p} outside");
                }
            }
            // A caster anywhere up-light of the slice (the scene's top corners,
            // moved back towards the light to the bounds) projects into depth range.
            for p in corners(bounds) {
                let q = c.view_proj.project_point3(p);
                assert!(
                    q.z >= -1e-4,
                    "cascade {i}: caster {p} in front of the near plane ({})",
                    q.z
                );
            }
            // The texel size is the projection's: 2 / (scale × size).
            let scale = c.view_proj.row(0).truncate().length();
            assert!((c.texel - 2.0 / (scale * s.size as f32)).abs() < 1e-4 * c.texel);
        }
    }

    #[test]
    fn a_camera_moving_by_less_than_a_texel_keeps_the_cascade_on_the_texel_grid() {
        // Snapping: translating the camera moves each cascade's projection by
        // whole texels, so a static caster's shadow lands on the same texels.
        let bounds = (Vec3::splat(-50.0), Vec3::splat(50.0));
        let l = Vec3::new(0.2, -1.0, 0.1);
        let s = ShadowSettings::default();
        let a = fit_cascades(&camera(), 1.0, l, bounds, &s);
        let mut moved = camera();
        moved.position += Vec3::new(0.0123, 0.0, -0.0071);
        let b = fit_cascades(&moved, 1.0, l, bounds, &s);
        for (ca, cb) in a.iter().zip(&b) {
            // The same world point, in texels of each projection: offsets are whole.
            let p = Vec3::new(1.0, 0.0, -2.0);
            let (qa, qb) = (ca.view_proj.project_point3(p), cb.view_proj.project_point3(p));
            let texels = |q: Vec3| (q.x * 0.5 * s.size as f32, q.y * 0.5 * s.size as f32);
            let ((ax, ay), (bx, by)) = (texels(qa), texels(qb));
            if (ca.texel - cb.texel).abs() < 1e-6 * ca.texel {
                let (dx, dy) = (ax - bx, ay - by);
                assert!(
                    (dx - dx.round()).abs() < 0.02 && (dy - dy.round()).abs() < 0.02,
                    "offset {dx}, {dy} texels"
                );
            }
        }
    }

    #[test]
    fn a_scene_behind_the_camera_or_past_the_distance_has_no_cascades() {
        let l = Vec3::NEG_Y;
        let behind = (Vec3::new(-1.0, 0.0, 20.0), Vec3::new(1.0, 1.0, 30.0));
        assert!(fit_cascades(&camera(), 1.0, l, behind, &ShadowSettings::default()).is_empty());
        let far_away = (Vec3::new(-1.0, 0.0, -80.0), Vec3::new(1.0, 1.0, -70.0));
        let near_only = ShadowSettings {
            distance: Some(10.0),
            ..Default::default()
        };
        assert!(fit_cascades(&camera(), 1.0, l, far_away, &near_only).is_empty());
    }
}
