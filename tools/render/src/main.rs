//! `kiln-render BAKE_DIR --out IMG.png [--width W --height H] [--eye x,y,z --at x,y,z --fov-y DEG] [--exposure E]`
//!
//! Without `--eye`/`--at` the camera frames the scene's bounds from the front (+Z).
//!
//! A CPU reference view of a bake: primary rays against the baked glTF, shading
//! `base_color × bilinear(lightmap, TEXCOORD_1 × scale_offset) + emission` — the
//! runtime crate's formula — with 2×2 supersampling, written as an sRGB PNG.

use glam::{DVec3, Vec2, Vec3};
use rayon::prelude::*;

fn parse3(s: &str) -> DVec3 {
    let v: Vec<f64> = s.split(',').map(|t| t.trim().parse().expect("x,y,z")).collect();
    DVec3::new(v[0], v[1], v[2])
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut dir = None;
    let (mut out, mut w, mut h) = ("render.png".to_string(), 640u32, 480u32);
    let (mut eye, mut at, mut fov, mut exposure) = (None, None, 45.0f64, 1.0f32);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut v = || it.next().cloned().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = v(),
            "--width" => w = v().parse().expect("--width"),
            "--height" => h = v().parse().expect("--height"),
            "--eye" => eye = Some(parse3(&v())),
            "--at" => at = Some(parse3(&v())),
            "--fov-y" => fov = v().parse().expect("--fov-y"),
            "--exposure" => exposure = v().parse().expect("--exposure"),
            d => dir = Some(d.to_string()),
        }
    }
    let Some(dir) = dir else {
        eprintln!(
            "usage: kiln-render BAKE_DIR --out IMG.png [--width W --height H] [--eye x,y,z --at x,y,z --fov-y DEG] [--exposure E]"
        );
        std::process::exit(2);
    };
    let bake = kiln_runtime::Bake::load(dir.as_ref()).unwrap_or_else(|e| {
        eprintln!("kiln-render: {e}");
        std::process::exit(1)
    });
    let scene = kiln_scene::load(&bake.gltf).unwrap_or_else(|e| {
        eprintln!("kiln-render: {e}");
        std::process::exit(1)
    });
    let geom = kiln_bake::geometry::Geometry::build(&scene);
    let tracer = kiln_bake::trace::Tracer::build(&geom.positions);
    let per_instance: Vec<Option<&kiln_runtime::NodeLightmap>> = scene
        .instances
        .iter()
        .map(|i| bake.nodes.iter().find(|n| n.node == i.node))
        .collect();

    // Default camera: look at the bounds' centre from the front (+Z), slightly above,
    // far enough for the bounds to fill the view.
    let (lo, hi) = scene.world_bounds().unwrap_or((DVec3::ZERO, DVec3::ONE));
    let (centre, ext) = ((lo + hi) * 0.5, (hi - lo).max_element());
    let at = at.unwrap_or(centre);
    let eye =
        eye.unwrap_or(centre + DVec3::new(0.0, 0.1 * ext, 0.5 * ext + 0.5 * ext / (fov.to_radians() / 2.0).tan()));
    // Camera in the bake frame (the tracer's frame).
    let f = geom.frame;
    let to = |p: DVec3| ((p - f.center) / f.scale).as_vec3();
    let (e, fwd) = (to(eye), (to(at) - to(eye)).normalize());
    let right = fwd.cross(Vec3::Y).normalize();
    let up = right.cross(fwd);
    let th = (fov.to_radians() / 2.0).tan() as f32;
    let aspect = w as f32 / h as f32;
    let shade = |px: f32, py: f32| -> Vec3 {
        let sx = (2.0 * px / w as f32 - 1.0) * th * aspect;
        let sy = (1.0 - 2.0 * py / h as f32) * th;
        let d = (fwd + right * sx + up * sy).normalize();
        let Some(hit) = tracer.closest_hit(e, d, f32::INFINITY) else {
            return Vec3::ZERO;
        };
        let src = geom.source[hit.tri as usize];
        let sh = &geom.shading[hit.tri as usize];
        let m = &geom.materials[sh.material as usize];
        let front = d.dot(sh.ng) < 0.0;
        if !front && !m.double_sided {
            return Vec3::ZERO;
        }
        let uv0 = geom.uv0(hit.tri, hit.b1, hit.b2);
        let tex = |t: Option<usize>| {
            t.and_then(|t| scene.textures.get(t))
                .map_or(Vec3::ONE, |t| t.sample_bilinear(uv0).truncate())
        };
        let albedo = m.albedo * tex(m.albedo_texture);
        let emission = if front || m.double_sided {
            m.emission * tex(m.emission_texture)
        } else {
            Vec3::ZERO
        };
        let lm = match (per_instance[src.instance as usize], geom.uv1[hit.tri as usize]) {
            (Some(n), Some(uv)) => {
                let b0 = 1.0 - hit.b1 - hit.b2;
                let uv1: Vec2 = uv[0] * b0 + uv[1] * hit.b1 + uv[2] * hit.b2;
                let a = n.atlas_uv(uv1.to_array());
                let t = bake.atlases[n.atlas].sample_bilinear(a[0], a[1]);
                Vec3::new(t[0], t[1], t[2])
            }
            _ => Vec3::ZERO,
        };
        Vec3::from(kiln_runtime::shade(
            albedo.to_array(),
            lm.to_array(),
            emission.to_array(),
        ))
    };
    let pixels: Vec<u8> = (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..w).flat_map(move |x| {
                let mut c = Vec3::ZERO;
                for (ox, oy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    c += shade(x as f32 + ox, y as f32 + oy);
                }
                let c = c * 0.25 * exposure;
                // Reinhard on luminance keeps colours; then sRGB.
                let l = 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
                let c = c / (1.0 + l);
                c.to_array()
                    .map(|v| (kiln_scene::texture::linear_to_srgb(v) * 255.0).round() as u8)
            })
        })
        .collect();
    image::RgbImage::from_raw(w, h, pixels)
        .expect("size")
        .save(&out)
        .unwrap_or_else(|e| {
            eprintln!("kiln-render: {out}: {e}");
            std::process::exit(1)
        });
}
