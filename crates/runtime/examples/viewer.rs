//! A windowed viewer that embeds Kiln's pass in an application's own frame loop:
//! `cargo run --release -p kiln-runtime --example viewer -- out/demo/demo.gltf`.
//!
//! The application owns the window (winit), the surface and the frame loop; Kiln
//! builds its pipelines once ([`Renderer::new`]) and uploads the scene once
//! ([`GpuScene::upload`]). Each frame:
//! 1. the application moves its own objects ([`GpuScene::set_world`]): here a
//!    box circling over the scene, uploaded as a second, unlit-by-light-map scene;
//! 2. [`Renderer::prepare`] writes the camera and the bake's mixed or realtime
//!    sun ([`SceneData::sun`]) and fits the shadow cascades to both scenes;
//! 3. [`Renderer::draw_shadows`] records the shadow passes: the application
//!    schedules them before its own pass;
//! 4. [`Renderer::draw`] records the draws into the application's render pass.
//!
//! The camera orbits the scene; the arrow keys turn it and zoom.

use kiln_runtime::camera::Camera;
use kiln_runtime::gpu::{Filtering, FrameParams, GpuScene, Renderer, depth_view};
use kiln_runtime::scene::SceneData;
use std::sync::Arc;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, KeyEvent, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{KeyCode, PhysicalKey};
use winit::window::{Window, WindowId};

struct Gpu {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    config: wgpu::SurfaceConfiguration,
    depth: wgpu::TextureView,
    renderer: Renderer,
    scene: GpuScene,
    /// The application's moving box.
    dynamic: GpuScene,
}

struct App {
    data: SceneData,
    instance: wgpu::Instance,
    gpu: Option<Gpu>,
    yaw: f32,
    zoom: f32,
    start: std::time::Instant,
}

/// A box a tenth of the scene's size, as the application's own moving object.
fn moving_box(scene: &SceneData) -> SceneData {
    let (lo, hi) = scene.bounds().unwrap_or((glam::Vec3::splat(-1.0), glam::Vec3::ONE));
    SceneData::box_object(glam::Vec3::splat((hi - lo).length() * 0.05))
}

impl App {
    fn camera(&self, aspect: f32) -> Camera {
        let base = Camera::default_for(&self.data, aspect);
        let (lo, hi) = self.data.bounds().unwrap_or((glam::Vec3::splat(-1.0), glam::Vec3::ONE));
        let centre = (lo + hi) * 0.5;
        let offset = glam::Quat::from_rotation_y(self.yaw) * (base.position - centre) * self.zoom;
        Camera::look_at(
            centre + offset,
            centre,
            base.fov_y,
            base.near * self.zoom,
            base.far * self.zoom.max(1.0),
        )
    }
}

impl App {
    /// One frame: move the box, then Kiln's shadow passes and the application's
    /// pass with Kiln's draws in it.
    fn redraw(&mut self) {
        let aspect = self
            .gpu
            .as_ref()
            .map_or(1.0, |g| g.config.width as f32 / g.config.height as f32);
        let camera = self.camera(aspect);
        let (lo, hi) = self.data.bounds().unwrap_or((glam::Vec3::splat(-1.0), glam::Vec3::ONE));
        let light = self.data.sun();
        let t = self.start.elapsed().as_secs_f32();
        let Some(g) = self.gpu.as_mut() else { return };
        // The application's object moves: a circle over the scene's centre.
        let (c, r) = ((lo + hi) * 0.5, (hi - lo).length() * 0.25);
        let at = c + glam::Vec3::new(t.cos() * r, (hi.y - c.y) * 0.5, t.sin() * r);
        g.dynamic
            .set_world(&g.queue, 0, glam::Mat4::from_translation(at))
            .expect("instance 0 exists");
        let frame = FrameParams {
            camera,
            aspect,
            light,
            exposure: 1.0,
            directional: true,
            punctual: Vec::new(),
        };
        let wgpu::CurrentSurfaceTexture::Success(output) = g.surface.get_current_texture() else {
            g.surface.configure(&g.device, &g.config);
            return;
        };
        let view = output.texture.create_view(&Default::default());
        // The application's frame: Kiln's shadow passes, then its own pass
        // with Kiln's draws recorded into it.
        let scenes = [&g.scene, &g.dynamic];
        g.renderer.prepare(&g.queue, &frame, &scenes);
        let mut encoder = g.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("viewer frame"),
        });
        g.renderer.draw_shadows(&mut encoder, &scenes);
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("application pass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &g.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            g.renderer.draw_opaque(&mut pass, &g.scene);
            g.renderer.draw_opaque(&mut pass, &g.dynamic);
            g.renderer.draw_blended(&mut pass, &[&g.scene, &g.dynamic]);
        }
        g.queue.submit([encoder.finish()]);
        g.queue.present(output);
        g.window.request_redraw();
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.gpu.is_some() {
            return;
        }
        let window = Arc::new(
            event_loop
                .create_window(Window::default_attributes().with_title("Kiln viewer"))
                .expect("window"),
        );
        let surface = self.instance.create_surface(window.clone()).expect("surface");
        let adapter = pollster::block_on(self.instance.request_adapter(&wgpu::RequestAdapterOptions {
            compatible_surface: Some(&surface),
            ..Default::default()
        }))
        .expect("adapter");
        let (device, queue) = pollster::block_on(adapter.request_device(&Default::default())).expect("device");
        let size = window.inner_size();
        let config = surface
            .get_default_config(&adapter, size.width.max(1), size.height.max(1))
            .expect("surface config");
        surface.configure(&device, &config);
        // Kiln writes linear radiance; an sRGB surface encodes it.
        let renderer = Renderer::new(&device, config.format, Filtering::default());
        let scene = GpuScene::upload(&device, &queue, &renderer, &self.data).expect("scene uploads");
        let dynamic = GpuScene::upload(&device, &queue, &renderer, &moving_box(&self.data)).expect("box uploads");
        let depth = depth_view(&device, config.width, config.height);
        self.gpu = Some(Gpu {
            window,
            surface,
            device,
            queue,
            config,
            depth,
            renderer,
            scene,
            dynamic,
        });
        if let Some(g) = &self.gpu {
            g.window.request_redraw();
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => {
                if let Some(g) = self.gpu.as_mut() {
                    g.config.width = size.width.max(1);
                    g.config.height = size.height.max(1);
                    g.surface.configure(&g.device, &g.config);
                    g.depth = depth_view(&g.device, g.config.width, g.config.height);
                }
            }
            WindowEvent::KeyboardInput {
                event:
                    KeyEvent {
                        physical_key: PhysicalKey::Code(key),
                        state: ElementState::Pressed,
                        ..
                    },
                ..
            } => {
                match key {
                    KeyCode::ArrowLeft => self.yaw -= 0.1,
                    KeyCode::ArrowRight => self.yaw += 0.1,
                    KeyCode::ArrowUp => self.zoom *= 0.9,
                    KeyCode::ArrowDown => self.zoom /= 0.9,
                    KeyCode::Escape => event_loop.exit(),
                    _ => {}
                }
                if let Some(g) = &self.gpu {
                    g.window.request_redraw();
                }
            }
            WindowEvent::RedrawRequested => self.redraw(),
            _ => {}
        }
    }
}

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| "out/demo/demo.gltf".into());
    let data = SceneData::load_baked(path.as_ref()).unwrap_or_else(|e| {
        eprintln!("viewer: {e}");
        std::process::exit(1)
    });
    let event_loop = EventLoop::new().expect("event loop");
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle_from_env(Box::new(
        event_loop.owned_display_handle(),
    )));
    let mut app = App {
        data,
        instance,
        gpu: None,
        yaw: 0.0,
        zoom: 1.0,
        start: std::time::Instant::now(),
    };
    event_loop.run_app(&mut app).expect("event loop");
}
