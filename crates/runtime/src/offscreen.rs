//! Headless rendering with the same [`Renderer`] a game uses: `kiln preview`, the
//! image tests, and CI. Without a GPU, wgpu runs on Mesa's software Vulkan driver
//! (lavapipe) or falls back to GL (llvmpipe).

use crate::RuntimeError;
use crate::gpu::{Filtering, FrameParams, GpuScene, Renderer};
use crate::scene::SceneData;
use crate::shadow::ShadowSettings;
use std::path::Path;

/// A device to render with, and what it is.
pub struct Headless {
    /// Colour format of offscreen frames: 32-bit float where the adapter can
    /// render to it, else 16-bit float (GL).
    pub format: wgpu::TextureFormat,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// Adapter name, device type and backend, for reports.
    pub adapter: String,
}

fn gpu_err(message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Gpu(message.to_string())
}

impl Headless {
    /// A graphics adapter: with `WGPU_BACKEND` set, the first of those backends;
    /// otherwise Vulkan/Metal/DX12 first and GL (llvmpipe on Linux) after them.
    pub fn new() -> Result<Headless, RuntimeError> {
        let request = |desc: wgpu::InstanceDescriptor| {
            let instance = wgpu::Instance::new(desc);
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            }))
        };
        let adapter = if std::env::var_os("WGPU_BACKEND").is_some() {
            request(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
        } else {
            let with = |backends| wgpu::InstanceDescriptor {
                backends,
                ..wgpu::InstanceDescriptor::new_without_display_handle()
            };
            request(with(wgpu::Backends::PRIMARY)).or_else(|_| request(with(wgpu::Backends::GL)))
        }
        .map_err(|e| {
            gpu_err(format!(
                "no graphics adapter ({e}); on Linux install Mesa's mesa-vulkan-drivers"
            ))
        })?;
        let info = adapter.get_info();
        // glTF BLEND draws blend into the target: f32 targets need a feature.
        let blend32 = adapter.features() & wgpu::Features::FLOAT32_BLENDABLE;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("kiln headless device"),
            required_features: blend32,
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| gpu_err(format!("cannot open {}: {e}", info.name)))?;
        let renderable = |f| {
            adapter
                .get_texture_format_features(f)
                .allowed_usages
                .contains(wgpu::TextureUsages::RENDER_ATTACHMENT)
        };
        let format = if renderable(wgpu::TextureFormat::Rgba32Float) && !blend32.is_empty() {
            wgpu::TextureFormat::Rgba32Float
        } else {
            wgpu::TextureFormat::Rgba16Float
        };
        Ok(Headless {
            format,
            device,
            queue,
            adapter: format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend),
        })
    }

    /// Render `scene` at `width`×`height` into linear RGBA f32, top row first,
    /// with the default shadow map.
    pub fn render(
        &self,
        scene: &SceneData,
        frame: &FrameParams,
        width: u32,
        height: u32,
        filtering: Filtering,
    ) -> Result<Vec<[f32; 4]>, RuntimeError> {
        self.render_shadowed(scene, frame, (width, height), filtering, ShadowSettings::default())
    }

    /// [`render`](Self::render) with the shadow map built by `shadows`: the
    /// frame's shadow passes, then its scene pass, as a game schedules them.
    pub fn render_shadowed(
        &self,
        scene: &SceneData,
        frame: &FrameParams,
        (width, height): (u32, u32),
        filtering: Filtering,
        shadows: ShadowSettings,
    ) -> Result<Vec<[f32; 4]>, RuntimeError> {
        let renderer = Renderer::with_shadows(&self.device, self.format, filtering, shadows);
        let gpu = GpuScene::upload(&self.device, &self.queue, &renderer, scene)?;
        self.draw(&renderer, &[&gpu], frame, (width, height))
    }

    /// One frame of `scenes`, already uploaded for `renderer` (a renderer of
    /// this device's [`format`](Self::format)): prepare, the shadow passes, and
    /// one scene pass drawing every scene; linear RGBA f32, top row first.
    pub fn draw(
        &self,
        renderer: &Renderer,
        scenes: &[&GpuScene],
        frame: &FrameParams,
        (width, height): (u32, u32),
    ) -> Result<Vec<[f32; 4]>, RuntimeError> {
        let (device, queue) = (&self.device, &self.queue);
        let format = self.format;
        // Validation errors come back as errors instead of wgpu's default panic.
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let extent = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let target = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("kiln offscreen colour"),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let color_view = target.create_view(&wgpu::TextureViewDescriptor {
            label: Some("kiln offscreen colour"),
            ..Default::default()
        });
        let depth_view = crate::gpu::depth_view(device, width, height);
        renderer.prepare(queue, frame, scenes);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("kiln offscreen frame"),
        });
        renderer.draw_shadows(&mut encoder, scenes);
        record_pass(&mut encoder, &color_view, &depth_view, renderer, scenes);
        let readback = Readback::new(device, format, width, height);
        readback.copy(&mut encoder, &target, extent);
        queue.submit([encoder.finish()]);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err(e));
        }
        readback.read(device)
    }

    /// Draw `frames` frames of `scene` (uploaded once) into a `width`×`height`
    /// target, the shadow passes and the scene pass each submitted and waited
    /// for: the seconds each took, for frame time benchmarks (`kiln-bench preview`).
    pub fn time_frames(
        &self,
        scene: &SceneData,
        frame: &FrameParams,
        (width, height): (u32, u32),
        (filtering, shadows): (Filtering, ShadowSettings),
        frames: u32,
    ) -> Result<FrameTimes, RuntimeError> {
        let (device, queue) = (&self.device, &self.queue);
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let renderer = Renderer::with_shadows(device, self.format, filtering, shadows);
        let gpu = GpuScene::upload(device, queue, &renderer, scene)?;
        let target = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("kiln timed colour"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: self.format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        let color_view = target.create_view(&wgpu::TextureViewDescriptor::default());
        let depth_view = crate::gpu::depth_view(device, width, height);
        renderer.prepare(queue, frame, &[&gpu]);
        let mut times = FrameTimes::default();
        let submit = |record: &dyn Fn(&mut wgpu::CommandEncoder)| -> Result<f64, RuntimeError> {
            let t = std::time::Instant::now();
            let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("kiln timed frame"),
            });
            record(&mut encoder);
            queue.submit([encoder.finish()]);
            device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| gpu_err(format!("waiting for the frame: {e}")))?;
            Ok(t.elapsed().as_secs_f64())
        };
        for _ in 0..frames {
            times.shadow.push(submit(&|e| renderer.draw_shadows(e, &[&gpu]))?);
            times.main.push(submit(&|e| {
                record_pass(e, &color_view, &depth_view, &renderer, &[&gpu])
            })?);
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err(e));
        }
        Ok(times)
    }
}

/// Seconds per frame of [`Headless::time_frames`]: its shadow passes and its
/// scene pass, each submitted and waited for on its own.
#[derive(Debug, Clone, Default)]
pub struct FrameTimes {
    pub shadow: Vec<f64>,
    pub main: Vec<f64>,
}

/// The frame's one scene pass: clear colour and depth, draw the scenes.
fn record_pass(
    encoder: &mut wgpu::CommandEncoder,
    color_view: &wgpu::TextureView,
    depth_view: &wgpu::TextureView,
    renderer: &Renderer,
    scenes: &[&GpuScene],
) {
    let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("kiln offscreen pass"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color_view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: depth_view,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Store,
            }),
            stencil_ops: None,
        }),
        ..Default::default()
    });
    for gpu in scenes {
        renderer.draw_opaque(&mut pass, gpu);
    }
    renderer.draw_blended(&mut pass, scenes);
}

/// A buffer the frame is copied into, rows padded to wgpu's copy alignment.
struct Readback {
    buffer: wgpu::Buffer,
    width: u32,
    height: u32,
    /// Bytes per texel: 16 (Rgba32Float) or 8 (Rgba16Float).
    texel: u32,
    padded: u32,
}

impl Readback {
    fn new(device: &wgpu::Device, format: wgpu::TextureFormat, width: u32, height: u32) -> Readback {
        let texel = if format == wgpu::TextureFormat::Rgba32Float {
            16
        } else {
            8
        };
        let padded = (width * texel).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kiln offscreen readback"),
            size: padded as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Readback {
            buffer,
            width,
            height,
            texel,
            padded,
        }
    }

    fn copy(&self, encoder: &mut wgpu::CommandEncoder, target: &wgpu::Texture, extent: wgpu::Extent3d) {
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: target,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded),
                    rows_per_image: Some(self.height),
                },
            },
            extent,
        );
    }

    /// Wait for the copy and decode it to linear RGBA f32, top row first.
    fn read(&self, device: &wgpu::Device) -> Result<Vec<[f32; 4]>, RuntimeError> {
        let slice = self.buffer.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_err(format!("waiting for the frame: {e}")))?;
        rx.recv()
            .map_err(gpu_err)?
            .map_err(|e| gpu_err(format!("reading the frame back: {e}")))?;
        let data = slice
            .get_mapped_range()
            .map_err(|e| gpu_err(format!("mapping the frame: {e}")))?;
        let (texel, padded, row) = (
            self.texel as usize,
            self.padded as usize,
            (self.width * self.texel) as usize,
        );
        let mut out = Vec::with_capacity((self.width * self.height) as usize);
        for y in 0..self.height as usize {
            for px in data[y * padded..y * padded + row].chunks_exact(texel) {
                out.push(std::array::from_fn(|c| {
                    if texel == 16 {
                        f32::from_le_bytes(px[c * 4..c * 4 + 4].try_into().expect("4 bytes"))
                    } else {
                        half::f16::from_le_bytes(px[c * 2..c * 2 + 2].try_into().expect("2 bytes")).to_f32()
                    }
                }));
            }
        }
        Ok(out)
    }
}

/// Box-filter an image rendered at `n`× the size down to `width`×`height`
/// (supersampling: n² samples per pixel on a regular grid, averaged in linear light).
pub fn downsample(pixels: &[[f32; 4]], width: u32, height: u32, n: u32) -> Vec<[f32; 4]> {
    let (n, big_w) = (n.max(1) as usize, (width * n.max(1)) as usize);
    let inv = 1.0 / (n * n) as f32;
    (0..height as usize)
        .flat_map(|y| (0..width as usize).map(move |x| (x, y)))
        .map(|(x, y)| {
            let mut s = [0.0f32; 4];
            for dy in 0..n {
                for dx in 0..n {
                    let p = pixels[(y * n + dy) * big_w + x * n + dx];
                    for c in 0..4 {
                        s[c] += p[c] * inv;
                    }
                }
            }
            s
        })
        .collect()
}

/// 8-bit sRGB (IEC 61966-2-1 transfer function) of a linear value, clamped to [0, 1].
pub fn encode_srgb(v: f32) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let s = if v <= 0.003_130_8 {
        v * 12.92
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

/// Write a rendered image: `.exr` as linear RGBA f32 (values as rendered), `.png`
/// as 8-bit sRGB (clamped). Written to a temporary sibling, then renamed, so a
/// failed write leaves no half file.
pub fn write_image(path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), RuntimeError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let bad = |message: String| RuntimeError::Format {
        path: path.to_path_buf(),
        message,
    };
    let bytes = match ext.as_deref() {
        Some("png") => {
            let rgb: Vec<u8> = pixels
                .iter()
                .flat_map(|p| [encode_srgb(p[0]), encode_srgb(p[1]), encode_srgb(p[2])])
                .collect();
            let mut out = std::io::Cursor::new(Vec::new());
            image::RgbImage::from_raw(width, height, rgb)
                .ok_or_else(|| bad("image size".into()))?
                .write_to(&mut out, image::ImageFormat::Png)
                .map_err(|e| bad(e.to_string()))?;
            out.into_inner()
        }
        Some("exr") => {
            use exr::prelude::*;
            let layer = Layer::new(
                (width as usize, height as usize),
                LayerAttributes::named("preview"),
                Encoding::SMALL_LOSSLESS,
                SpecificChannels::rgba(|p: Vec2<usize>| {
                    let v = pixels[p.y() * width as usize + p.x()];
                    (v[0], v[1], v[2], v[3])
                }),
            );
            let mut out = std::io::Cursor::new(Vec::new());
            Image::from_layer(layer)
                .write()
                .to_buffered(&mut out)
                .map_err(|e| bad(e.to_string()))?;
            out.into_inner()
        }
        _ => return Err(bad("the output must end in .png or .exr".into())),
    };
    kiln_scene::io::write_all_or_nothing(&[(path.to_path_buf(), bytes)]).map_err(|e| RuntimeError::Io {
        path: e.path,
        error: std::io::Error::other(e.message),
    })
}
