//! Reflection probes on the GPU (docs/CONVENTIONS.md, "Reflection probes"):
//! each probe's cube map (`Rgba16Float`, its GGX MIP chain) and what a draw
//! reads of the probe it uses. Every draw reads the probe nearest its bounds'
//! centre (re-chosen when [`crate::GpuScene::set_world`] moves it), as Unity's
//! renderers pick theirs; the shader then reads level roughness × (levels − 1)
//! along the reflected direction, parallax-corrected by the probe's box.

use crate::scene::ReflectionData;
use glam::Vec3;
use kiln_scene::reflection::ReflectionProbe;

/// What the shader needs of a draw's probe.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ReflectionUniform {
    /// xyz: the probe's position; w: its MIP levels (0: no probe).
    position: [f32; 4],
    /// xyz: its box's min corner; w: 1 with a box.
    box_min: [f32; 4],
    /// xyz: its box's max corner.
    box_max: [f32; 4],
}

impl ReflectionUniform {
    pub(crate) fn of(p: &ReflectionProbe) -> ReflectionUniform {
        let [x, y, z] = p.position;
        let ([a, b, c], [d, e, f], has) = p
            .parallax_box
            .map_or(([0.0; 3], [0.0; 3], 0.0), |[lo, hi]| (lo, hi, 1.0));
        ReflectionUniform {
            position: [x, y, z, p.levels as f32],
            box_min: [a, b, c, has],
            box_max: [d, e, f, 0.0],
        }
    }
}

/// The probe of `probes` nearest `p` (the first of equals); None without probes.
pub(crate) fn nearest(probes: &[ReflectionProbe], p: Vec3) -> Option<usize> {
    probes
        .iter()
        .enumerate()
        .map(|(i, r)| (i, Vec3::from_array(r.position).distance_squared(p)))
        .fold(None, |best: Option<(usize, f32)>, (i, d)| match best {
            Some((_, bd)) if bd <= d => best,
            _ => Some((i, d)),
        })
        .map(|(i, _)| i)
}

/// A cube texture binding (filterable float), read by the fragment stage.
pub(crate) fn cube_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::Cube,
            multisampled: false,
        },
        ..crate::gpu::texture_entry(binding)
    }
}

/// Trilinear: bilinear within a level (seamless across faces, as cube
/// sampling is on Vulkan, Metal, D3D12 and GL 3.2+), linear between levels.
pub(crate) fn sampler(device: &wgpu::Device) -> wgpu::Sampler {
    device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("kiln reflection sampler"),
        address_mode_u: wgpu::AddressMode::ClampToEdge,
        address_mode_v: wgpu::AddressMode::ClampToEdge,
        address_mode_w: wgpu::AddressMode::ClampToEdge,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: wgpu::MipmapFilterMode::Linear,
        ..Default::default()
    })
}

/// One cube view per probe, then a black 1×1 one for draws without a probe.
pub(crate) fn upload(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    reflections: Option<&ReflectionData>,
) -> Result<Vec<wgpu::TextureView>, crate::RuntimeError> {
    let black = kiln_scene::ktx::Image {
        width: 1,
        height: 1,
        depth: 1,
        faces: 6,
        levels: vec![vec![[0.0; 4]; 6]],
    };
    let max = device.limits().max_texture_dimension_2d;
    let cubes = reflections.map_or(&[][..], |r| &r.cubes[..]);
    let mut views = Vec::with_capacity(cubes.len() + 1);
    for (i, cube) in cubes.iter().chain(std::iter::once(&black)).enumerate() {
        if cube.width > max {
            return Err(crate::RuntimeError::InvalidScene(format!(
                "reflection probe {i}: {}² faces, this device allows {max}",
                cube.width
            )));
        }
        views.push(upload_cube(device, queue, i, cube));
    }
    Ok(views)
}

fn upload_cube(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    i: usize,
    cube: &kiln_scene::ktx::Image,
) -> wgpu::TextureView {
    let label = format!("kiln reflection probe {i}");
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some(&label),
        size: wgpu::Extent3d {
            width: cube.width,
            height: cube.width,
            depth_or_array_layers: 6,
        },
        mip_level_count: cube.levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba16Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (level, texels) in cube.levels.iter().enumerate() {
        let side = (cube.width >> level).max(1);
        let bytes: Vec<u8> = texels
            .iter()
            .flat_map(|t| t.map(|v| half::f16::from_f32(v.clamp(-65504.0, 65504.0)).to_le_bytes()))
            .flatten()
            .collect();
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: level as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &bytes,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(side * 8),
                rows_per_image: Some(side),
            },
            wgpu::Extent3d {
                width: side,
                height: side,
                depth_or_array_layers: 6,
            },
        );
    }
    texture.create_view(&wgpu::TextureViewDescriptor {
        label: Some(&label),
        dimension: Some(wgpu::TextureViewDimension::Cube),
        ..Default::default()
    })
}
