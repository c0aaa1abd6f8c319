//! The runtime crate's wgpu pass against the CPU definition of the same image,
//! perspective-correct interpolation, seams, and `kiln preview` on the demo. Runs
//! on whatever adapter wgpu finds: Mesa's lavapipe (software Vulkan) in CI, GL
//! (llvmpipe) as its fallback. No test is skipped for lack of a GPU.

use crate::common::*;
use glam::{Mat4, Vec2, Vec3, Vec4};
use kiln_runtime::camera::Camera;
use kiln_runtime::gpu::{DirectionalLight, Filtering, FrameParams};
use kiln_runtime::offscreen::{Headless, encode_srgb, write_image};
use kiln_runtime::scene::{ImageData, InstanceData, LightmapRef, MaterialData, MeshData, SceneData};
use kiln_runtime::{Lightmap, reference};
use std::f32::consts::TAU;
use std::path::PathBuf;

/// A quad in the XZ plane (y = 0) facing +Y, half-size h, TEXCOORD_0 and _1 over [0, 1].
pub(crate) fn plane_mesh(h: f32) -> MeshData {
    MeshData {
        positions: vec![
            Vec3::new(-h, 0.0, -h),
            Vec3::new(-h, 0.0, h),
            Vec3::new(h, 0.0, h),
            Vec3::new(h, 0.0, -h),
        ],
        normals: vec![Vec3::Y; 4],
        // +u along +X, and glTF v runs down the image, along +Z here.
        tangents: vec![Vec4::new(1.0, 0.0, 0.0, 1.0); 4],
        uv0: vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 0.0),
        ],
        uv1: vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 0.0),
        ],
        indices: vec![0, 1, 2, 0, 2, 3],
        material: Some(0),
    }
}

fn image(w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 4]) -> ImageData {
    ImageData::linear(
        w,
        h,
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f(x, y))
            .collect(),
    )
}

/// One mesh with one textured material, lit by a light map of exactly 1 so the
/// image is the base colour.
fn unlit_textured(mesh: MeshData, texture: ImageData, double_sided: bool) -> SceneData {
    SceneData {
        meshes: vec![mesh],
        materials: vec![MaterialData {
            base_color_texture: Some(0),
            double_sided,
            ..Default::default()
        }],
        images: vec![texture],
        lightmaps: vec![Lightmap {
            width: 1,
            height: 1,
            texels: vec![[1.0; 4]],
            directional: None,
            shadowmask: None,
        }],
        instances: vec![InstanceData {
            name: "surface".into(),
            meshes: vec![0],
            world: Mat4::IDENTITY,
            lightmap: Some(LightmapRef {
                atlas: 0,
                scale_offset: [1.0, 1.0, 0.0, 0.0],
            }),
        }],
        cameras: vec![],
        lights: vec![],
        probes: None,
        reflections: None,
    }
}

/// The CPU reference filters isotropically; how many taps anisotropic filtering
/// takes, and where, is up to the implementation (lavapipe takes several even
/// when magnifying), so image comparisons run with it off and
/// `anisotropic_filtering_keeps_detail_at_grazing_angles` tests it on its own.
const ISOTROPIC: Filtering = Filtering {
    trilinear: true,
    anisotropy: 1,
};

/// Pixels covered in both images and away from the silhouette (all 3×3
/// neighbours covered): coverage at edges differs by rasterization rules.
fn interior(a: &[[f32; 4]], b: &[[f32; 4]], w: u32, h: u32) -> Vec<usize> {
    let covered = |i: i64| a[i as usize][3] > 0.0 && b[i as usize][3] > 0.0;
    let (w, h) = (w as i64, h as i64);
    (1..h - 1)
        .flat_map(|y| (1..w - 1).map(move |x| (x, y)))
        .filter(|&(x, y)| (-1..=1).all(|dy| (-1..=1).all(|dx| covered((y + dy) * w + x + dx))))
        .map(|(x, y)| (y * w + x) as usize)
        .collect()
}

/// Compare GPU and CPU images: relative mean absolute error of the linear values
/// (the EXR) ≤ 0.5 % and mean absolute error of the sRGB 8-bit encoding (the PNG)
/// ≤ 1/255, over interior pixels. On failure both images and their difference
/// are written to target/test-output/<name>-{gpu,cpu,diff}.{exr,png}.
fn assert_matches(name: &str, gpu: &[[f32; 4]], cpu: &[[f32; 4]], w: u32, h: u32) {
    let px = interior(gpu, cpu, w, h);
    assert!(
        px.len() > (w * h / 8) as usize,
        "{name}: only {} interior pixels",
        px.len()
    );
    let (mut diff, mut sum, mut d8) = (0.0f64, 0.0f64, 0.0f64);
    for &i in &px {
        for c in 0..3 {
            diff += (gpu[i][c] - cpu[i][c]).abs() as f64;
            sum += cpu[i][c].abs() as f64;
            d8 += (encode_srgb(gpu[i][c]) as f64 - encode_srgb(cpu[i][c]) as f64).abs();
        }
    }
    let rel = diff / sum.max(1e-30);
    let mae8 = d8 / (3 * px.len()) as f64;
    if rel > 0.005 || mae8 > 1.0 {
        let d = test_output_dir();
        let delta: Vec<[f32; 4]> = gpu
            .iter()
            .zip(cpu)
            .map(|(g, c)| {
                [
                    (g[0] - c[0]).abs() * 10.0,
                    (g[1] - c[1]).abs() * 10.0,
                    (g[2] - c[2]).abs() * 10.0,
                    1.0,
                ]
            })
            .collect();
        for (tag, img) in [("gpu", gpu), ("cpu", cpu), ("diff", &delta[..])] {
            write_image(&d.join(format!("{name}-{tag}.exr")), w, h, img).unwrap();
            write_image(&d.join(format!("{name}-{tag}.png")), w, h, img).unwrap();
        }
        panic!(
            "{name}: relative error {rel:.5} (≤ 0.005), 8-bit MAE {mae8:.3} (≤ 1); images in {}",
            d.display()
        );
    }
}

#[test]
fn textured_lightmapped_plane_matches_the_cpu_reference() {
    // base_color (factor × 8×8 sRGB texture, magnified: MIP level 0) × bilinear
    // light map (16×16, smooth plus a per-texel checker, so bilinear weights
    // matter) at TEXCOORD_1 × scale_offset + emission (factor × 4×4 texture),
    // seen obliquely.
    let lm = Lightmap {
        width: 16,
        height: 16,
        texels: (0..256)
            .map(|i| {
                let (x, y) = ((i % 16) as f32, (i / 16) as f32);
                let c = if (i % 16 + i / 16) % 2 == 0 { 0.15 } else { 0.0 };
                [0.2 + 0.05 * x + c, 0.3 + 0.04 * y, 0.5 + c, 1.0]
            })
            .collect(),
        directional: None,
        shadowmask: None,
    };
    let scene = SceneData {
        meshes: vec![plane_mesh(1.0)],
        materials: vec![MaterialData {
            base_color: Vec4::new(0.9, 0.8, 1.0, 1.0),
            base_color_texture: Some(0),
            emissive: Vec3::new(0.3, 0.2, 0.1),
            emissive_texture: Some(1),
            ..Default::default()
        }],
        images: vec![
            image(8, 8, |x, y| [0.2 + 0.1 * x as f32, 0.9 - 0.1 * y as f32, 0.5, 1.0]),
            image(4, 4, |x, y| [0.25 * x as f32, 0.25 * y as f32, 1.0, 1.0]),
        ],
        lightmaps: vec![lm],
        instances: vec![InstanceData {
            name: "plane".into(),
            meshes: vec![0],
            world: Mat4::from_rotation_y(0.4),
            lightmap: Some(LightmapRef {
                atlas: 0,
                scale_offset: [0.8, 0.7, 0.1, 0.2],
            }),
        }],
        cameras: vec![],
        lights: vec![],
        probes: None,
        reflections: None,
    };
    let (w, h) = (256, 192);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(0.3, 1.2, 2.0), Vec3::new(0.0, 0.0, -0.2), 0.9, 0.05, 10.0),
        aspect: w as f32 / h as f32,
        light: None,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let gpu = Headless::new().unwrap();
    eprintln!("adapter: {}", gpu.adapter);
    let c = reference::render(&scene, &frame, w, h);
    let g = gpu.render(&scene, &frame, w, h, ISOTROPIC).unwrap();
    assert_matches("lightmapped-plane", &g, &c, w, h);
}

#[test]
fn directional_light_maps_match_the_cpu_reference() {
    // A normal-mapped plane with a directional light map of either layout,
    // no realtime light: the WGSL's reading (layers sampled bilinearly with
    // the per-layer clamp, the sky + one light fit at the mapped normal) must
    // match the CPU reference pixel for pixel to the usual tolerance. L1 varies
    // per texel in direction and length (|L1| ≤ L0) and differs per channel
    // for `sh`, and the light map is sampled up to its top and bottom rows, so
    // a layer reading the next one would show. The flat-normal image differs
    // by far more than the tolerance: the control.
    use kiln_runtime::{DirectionalMap, DirectionalMode};
    let (lw, lh) = (8usize, 8usize);
    let l0: Vec<[f32; 4]> = (0..lw * lh)
        .map(|i| [0.3 + 0.05 * (i % lw) as f32, 0.4, 0.2 + 0.06 * (i / lw) as f32, 1.0])
        .collect();
    // A unit direction per texel and channel, and a length fraction of L0.
    let l1 = |i: usize, c: usize| {
        let (x, y) = ((i % lw) as f32, (i / lw) as f32);
        let d = Vec3::new(
            (x * 0.7 + c as f32).sin(),
            0.8 + 0.2 * (y * 0.5).cos(),
            (y * 0.9 - c as f32).cos(),
        )
        .normalize();
        d * l0[i][c] * (0.3 + 0.08 * ((i * 7 + c) % 8) as f32)
    };
    let normals = image(16, 16, |x, y| {
        let (u, v) = ((x as f32 + 0.5) / 16.0, (y as f32 + 0.5) / 16.0);
        let n = Vec3::new(0.6 * (TAU * u).sin(), 0.5 * (TAU * v).cos(), 1.0).normalize();
        [n.x * 0.5 + 0.5, n.y * 0.5 + 0.5, n.z * 0.5 + 0.5, 1.0]
    });
    for mode in [DirectionalMode::Sh, DirectionalMode::MonoSh] {
        let texels: Vec<[f32; 4]> = match mode {
            DirectionalMode::Sh => (0..3)
                .flat_map(|k| (0..lw * lh).map(move |i| (k, i)))
                .map(|(k, i)| {
                    let v: [f32; 3] = std::array::from_fn(|c| l1(i, c)[k]);
                    [v[0], v[1], v[2], 1.0]
                })
                .collect(),
            DirectionalMode::MonoSh => (0..lw * lh)
                .map(|i| {
                    let y = (0..3).map(|c| l1(i, c) * kiln_runtime::LUMINANCE[c]).sum::<Vec3>();
                    [y.x, y.y, y.z, 1.0]
                })
                .collect(),
        };
        let scene = SceneData {
            meshes: vec![plane_mesh(1.0)],
            materials: vec![MaterialData {
                base_color: Vec4::new(0.9, 0.8, 1.0, 1.0),
                normal_texture: Some(0),
                normal_scale: 1.0,
                ..Default::default()
            }],
            images: vec![normals.clone()],
            lightmaps: vec![Lightmap {
                width: lw,
                height: lh,
                texels: l0.clone(),
                directional: Some(DirectionalMap { mode, texels }),
                shadowmask: None,
            }],
            instances: vec![InstanceData {
                name: "plane".into(),
                meshes: vec![0],
                world: Mat4::from_rotation_y(0.3),
                lightmap: Some(LightmapRef {
                    atlas: 0,
                    scale_offset: [1.0, 1.0, 0.0, 0.0],
                }),
            }],
            cameras: vec![],
            lights: vec![],
            probes: None,
            reflections: None,
        };
        let (w, h) = (256, 192);
        let frame = |directional| FrameParams {
            camera: Camera::look_at(Vec3::new(0.2, 1.6, 1.3), Vec3::new(0.0, 0.0, 0.0), 1.2, 0.05, 10.0),
            aspect: w as f32 / h as f32,
            light: None,
            exposure: 1.0,
            directional,
            punctual: Vec::new(),
        };
        let g = Headless::new()
            .unwrap()
            .render(&scene, &frame(true), w, h, ISOTROPIC)
            .unwrap();
        let c = reference::render(&scene, &frame(true), w, h);
        assert_matches(&format!("directional-{mode:?}"), &g, &c, w, h);
        let f = reference::render(&scene, &frame(false), w, h);
        let px = interior(&g, &f, w, h);
        let d: f64 = px.iter().map(|&i| (g[i][0] - f[i][0]).abs() as f64).sum::<f64>() / px.len() as f64;
        assert!(d > 0.02, "{mode:?}: L1 changes the shading by {d}");
    }
}

#[test]
fn normal_mapped_plane_under_the_realtime_light_matches_the_cpu_reference() {
    // No light map: only the realtime light, N·L with the MikkTSpace-mapped normal
    // (b = w·cross(n, t), normalTexture.scale 0.8), on a rotated, scaled node.
    let normals = image(16, 16, |x, y| {
        let (u, v) = ((x as f32 + 0.5) / 16.0, (y as f32 + 0.5) / 16.0);
        let n = Vec3::new(0.5 * (TAU * u).sin(), 0.4 * (TAU * v).cos(), 1.0).normalize();
        [n.x * 0.5 + 0.5, n.y * 0.5 + 0.5, n.z * 0.5 + 0.5, 1.0]
    });
    let scene = SceneData {
        meshes: vec![plane_mesh(1.0)],
        materials: vec![MaterialData {
            base_color: Vec4::new(0.8, 0.7, 0.6, 1.0),
            normal_texture: Some(0),
            normal_scale: 0.8,
            ..Default::default()
        }],
        images: vec![normals],
        lightmaps: vec![],
        instances: vec![InstanceData {
            name: "plane".into(),
            meshes: vec![0],
            world: Mat4::from_scale_rotation_translation(
                Vec3::new(1.2, 1.0, 0.9),
                glam::Quat::from_rotation_y(-0.5),
                Vec3::ZERO,
            ),
            lightmap: None,
        }],
        cameras: vec![],
        lights: vec![],
        probes: None,
        reflections: None,
    };
    let (w, h) = (256, 192);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(-0.4, 1.5, 1.6), Vec3::ZERO, 0.9, 0.05, 10.0),
        aspect: w as f32 / h as f32,
        light: Some(DirectionalLight::new(
            Vec3::new(0.6, -1.0, 0.3),
            Vec3::new(3.0, 2.5, 2.0),
        )),
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let g = Headless::new()
        .unwrap()
        .render(&scene, &frame, w, h, Filtering::default())
        .unwrap();
    let c = reference::render(&scene, &frame, w, h);
    assert_matches("normal-mapped-plane", &g, &c, w, h);
    // The map does something: the flat-normal image differs by far more than the tolerance.
    let mut flat = scene.clone();
    flat.materials[0].normal_texture = None;
    let f = reference::render(&flat, &frame, w, h);
    let px = interior(&g, &f, w, h);
    let d: f64 = px.iter().map(|&i| (g[i][0] - f[i][0]).abs() as f64).sum::<f64>() / px.len() as f64;
    assert!(d > 0.02, "normal map changes the shading by {d}");
}

#[test]
fn interpolation_is_perspective_correct() {
    // The lecture's example: a floor segment from depth 3 (u = 0) to depth 5
    // (u = 1). At the screen midpoint of its projection, 1/z is the mean of 1/3
    // and 1/5, so z = 3.75 and u = 3/8 — not the 1/2 of screen-space (affine)
    // interpolation. The floor carries an 8-texel black/white checker along u,
    // whose bilinear value crosses 1/2 exactly at u = k/8; the crossing of
    // u = 3/8 is found in the centre column to a fraction of a pixel.
    let checker = image(8, 1, |x, _| if x % 2 == 0 { [1.0; 4] } else { [0.0, 0.0, 0.0, 1.0] });
    let mesh = MeshData {
        positions: vec![
            Vec3::new(-1.0, -1.0, -3.0),
            Vec3::new(1.0, -1.0, -3.0),
            Vec3::new(1.0, -1.0, -5.0),
            Vec3::new(-1.0, -1.0, -5.0),
        ],
        normals: vec![Vec3::Y; 4],
        tangents: vec![Vec4::new(1.0, 0.0, 0.0, 1.0); 4],
        uv0: vec![
            Vec2::new(0.0, 0.5),
            Vec2::new(0.0, 0.5),
            Vec2::new(1.0, 0.5),
            Vec2::new(1.0, 0.5),
        ],
        uv1: vec![Vec2::splat(0.5); 4],
        indices: vec![0, 1, 2, 0, 2, 3],
        material: Some(0),
    };
    let scene = unlit_textured(mesh, checker, true);
    let (w, h) = (64, 512);
    let camera = Camera::look_at(Vec3::ZERO, Vec3::NEG_Z, 60f32.to_radians(), 0.1, 20.0);
    let frame = FrameParams {
        camera,
        aspect: w as f32 / h as f32,
        light: None,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let img = Headless::new()
        .unwrap()
        .render(&scene, &frame, w, h, Filtering::default())
        .unwrap();
    // Screen rows (pixel units, y down) of depth z on the floor.
    let vp = camera.view_proj(frame.aspect);
    let row = |z: f32| (1.0 - vp.project_point3(Vec3::new(0.0, -1.0, z)).y) * 0.5 * h as f32;
    let (r3, r5) = (row(-3.0), row(-5.0));
    let midpoint = 0.5 * (r3 + r5);
    let affine = r3 + 0.375 * (r5 - r3);
    assert!((midpoint - affine).abs() > 5.0, "the test separates the two answers");
    // Pixel centres sit at row + 0.5; find where the centre column crosses 1/2
    // between u = 2/8 (white texel 2) and u = 4/8 (black texel 3), near the midpoint.
    let x = w / 2;
    let value = |y: u32| img[(y * w + x) as usize][0];
    let mut crossing = None;
    for y in (r5.ceil() as u32)..(r3.floor() as u32) {
        let (a, b) = (value(y), value(y + 1));
        // Rows run from far (u → 1) to near (u → 0); texel 3 (black) is above texel 2 (white).
        if a < 0.5 && b >= 0.5 && ((y as f32 + 1.0) - midpoint).abs() < 3.0 {
            crossing = Some(y as f32 + 0.5 + (0.5 - a) / (b - a));
        }
    }
    let crossing = crossing.expect("a black-to-white crossing near the midpoint");
    assert!(
        (crossing - midpoint).abs() < 0.5,
        "u = 3/8 crosses at row {crossing}, the perspective midpoint is {midpoint} (affine would be {affine})"
    );
}

/// A cube (outward faces, 6 charts) under a uniform sky, baked by Kiln: every
/// texel is exactly the sky (convex: every cosine ray escapes).
fn baked_cube() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let mut s = kiln_fixtures::Scene::default();
    let m = s.material("white", [1.0; 3], [0.0; 3]);
    let mut p = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    p.cuboid(Vec3::ZERO, Vec3::splat(0.5), false);
    let mesh = s.mesh("cube", vec![p]);
    s.node("cube", mesh, Vec3::ZERO);
    s.pack(64, 2);
    let path = write_scene(&s, dir.path(), "cube.gltf");
    let out = dir.path().join("out");
    bake_ok(
        &path,
        &out,
        &["--resolution", "64", "--samples", "4", "--sky", "0.6,0.6,0.6"],
    );
    (dir, out.join("cube.gltf"))
}

#[test]
fn chart_borders_show_no_seams_at_any_zoom() {
    // Every cube pixel must be the sky value (0.6 × white) within f16 precision
    // and filtering (1 %), from far away (charts a few pixels wide, bilinear
    // footprints reaching the gutters) to close up. Kiln's dilation fills gutters
    // from the chart's own texels, so no dark texel is ever blended in; with the
    // gutters zeroed instead, dark pixels appear along chart borders (checked).
    let (_dir, gltf) = baked_cube();
    let scene = SceneData::load_baked(&gltf).unwrap();
    let gpu = Headless::new().unwrap();
    let mut zeroed = scene.clone();
    for t in zeroed.lightmaps[0].texels.iter_mut().filter(|t| t[3] == 0.0) {
        *t = [0.0; 4];
    }
    let mut worst_zeroed = 1.0f32;
    for distance in [1.2f32, 2.5, 6.0, 20.0] {
        let (w, h) = (160, 120);
        let camera = Camera::look_at(
            Vec3::new(0.8, 0.6, 1.0).normalize() * distance,
            Vec3::ZERO,
            0.8,
            0.01,
            100.0,
        );
        let frame = FrameParams {
            camera,
            aspect: w as f32 / h as f32,
            light: None,
            exposure: 1.0,
            directional: true,
            punctual: Vec::new(),
        };
        let img = gpu.render(&scene, &frame, w, h, Filtering::default()).unwrap();
        let px = interior(&img, &img, w, h);
        assert!(!px.is_empty(), "cube visible at distance {distance}");
        for &i in &px {
            let v = img[i][0];
            assert!((v / 0.6 - 1.0).abs() < 0.01, "pixel {i} at distance {distance}: {v}");
        }
        let z = gpu.render(&zeroed, &frame, w, h, Filtering::default()).unwrap();
        for &i in &interior(&z, &z, w, h) {
            worst_zeroed = worst_zeroed.min(z[i][0] / 0.6);
        }
    }
    assert!(worst_zeroed < 0.9, "undilated gutters do show seams ({worst_zeroed})");
}

#[test]
fn kiln_preview_renders_the_baked_demo() {
    // Bake the demo quickly and render it through the CLI; the PNG lands in
    // target/test-output/demo-preview.png for a person to open.
    let dir = tempfile::tempdir().unwrap();
    let scene = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/demo/demo.gltf"));
    let out = dir.path().join("demo");
    bake_ok(&scene, &out, &["--resolution", "128", "--samples", "16"]);
    let png = test_output_dir().join("demo-preview.png");
    let exr = dir.path().join("demo-preview.exr");
    for (file, extra) in [(&png, vec![]), (&exr, vec!["--exposure", "2"])] {
        // Without XDG_RUNTIME_DIR (CI, containers), Mesa's complaint about it
        // must not reach the user: kiln preview gives itself one.
        let o = kiln()
            .env_remove("XDG_RUNTIME_DIR")
            .args(["preview"])
            .arg(out.join("demo.gltf"))
            .arg("--out")
            .arg(file)
            .args(["--width", "320", "--height", "240"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("XDG_RUNTIME_DIR"), "stderr: {err}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            text.contains(" on ") && text.contains(&*file.to_string_lossy()),
            "reports the adapter: {text}"
        );
    }
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (320, 240));
    // The room fills the middle of the frame and is lit by its light map.
    let lit = img.pixels().filter(|p| p.0.iter().any(|&c| c > 40)).count();
    assert!(lit > 320 * 240 / 4, "{lit} lit pixels");
    // The EXR holds linear radiance × the exposure asked for: twice the PNG's values.
    let e = Lightmap::load(&exr).unwrap();
    let (mut se, mut sp) = (0.0f64, 0.0f64);
    for (t, p) in e.texels.iter().zip(img.pixels()) {
        if p.0[0] > 10 && p.0[0] < 120 {
            let lin = |v: u8| {
                let s = v as f64 / 255.0;
                if s <= 0.04045 {
                    s / 12.92
                } else {
                    ((s + 0.055) / 1.055).powf(2.4)
                }
            };
            se += t[0] as f64;
            sp += lin(p.0[0]);
        }
    }
    assert!((se / sp / 2.0 - 1.0).abs() < 0.02, "EXR / PNG = {}", se / sp);
    // Forced onto GL (llvmpipe), wgpu's fallback without Vulkan, the same image
    // comes out (8-bit MAE under 1/255; the GL target is 16-bit float).
    let gl = dir.path().join("demo-gl.png");
    let o = kiln()
        .env("WGPU_BACKEND", "gl")
        .args(["preview"])
        .arg(out.join("demo.gltf"))
        .arg("--out")
        .arg(&gl)
        .args(["--width", "320", "--height", "240"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("Gl)"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let g = image::open(&gl).unwrap().to_rgb8();
    let mae = img
        .as_raw()
        .iter()
        .zip(g.as_raw())
        .map(|(a, b)| a.abs_diff(*b) as f64)
        .sum::<f64>()
        / img.as_raw().len() as f64;
    assert!(mae < 1.0, "GL and Vulkan differ by {mae} on average");
    // Bad input fails cleanly, writing nothing.
    let bad = dir.path().join("nothing.png");
    let o = kiln()
        .args(["preview", "/no/such.gltf", "--out"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(!bad.exists());
}

#[test]
fn filtering_settings_reach_the_sampler() {
    // A 64×64-texel checker on a floor running away from the camera, where its
    // texels shrink in one screen direction: trilinear vs nearest-level MIP
    // selection, and 16× vs no anisotropic filtering, each change the far floor.
    // (How an implementation spends anisotropic taps is its own; lavapipe's gain
    // in contrast here is small, so only that the setting takes effect is held.)
    let n = 64;
    let checker = image(n, n, |x, y| {
        if (x + y) % 2 == 0 {
            [1.0; 4]
        } else {
            [0.0, 0.0, 0.0, 1.0]
        }
    });
    let mut mesh = plane_mesh(1.0);
    mesh.positions = vec![
        Vec3::new(-1.0, -0.3, -1.0),
        Vec3::new(-1.0, -0.3, -9.0),
        Vec3::new(1.0, -0.3, -9.0),
        Vec3::new(1.0, -0.3, -1.0),
    ];
    mesh.uv0 = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(0.0, 4.0),
        Vec2::new(1.0, 4.0),
        Vec2::new(1.0, 0.0),
    ];
    let scene = unlit_textured(mesh, checker, true);
    let (w, h) = (128, 128);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::ZERO, Vec3::new(0.0, -0.3, -4.0), 0.8, 0.05, 50.0),
        aspect: 1.0,
        light: None,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let gpu = Headless::new().unwrap();
    let render = |trilinear, anisotropy| {
        gpu.render(&scene, &frame, w, h, Filtering { trilinear, anisotropy })
            .unwrap()
    };
    let differ = |a: &[[f32; 4]], b: &[[f32; 4]]| a.iter().zip(b).filter(|(x, y)| (x[0] - y[0]).abs() > 0.01).count();
    let base = render(true, 1);
    assert!(differ(&base, &render(false, 1)) > 50, "trilinear vs nearest MIP level");
    assert!(differ(&base, &render(true, 16)) > 50, "anisotropic vs isotropic");
}

#[test]
fn supersampling_antialiases_silhouettes_and_keeps_interiors() {
    // `kiln preview --supersample N` renders N× larger and box-filters: silhouette
    // pixels get fractional coverage (alpha strictly between 0 and 1), while the
    // interior of the uniformly lit cube keeps its value.
    let (_dir, gltf) = baked_cube();
    let scene = SceneData::load_baked(&gltf).unwrap();
    let gpu = Headless::new().unwrap();
    let (w, h) = (96, 72);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(1.5, 1.1, 1.9), Vec3::ZERO, 0.8, 0.01, 100.0),
        aspect: w as f32 / h as f32,
        light: None,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let one = gpu.render(&scene, &frame, w, h, ISOTROPIC).unwrap();
    let big = gpu.render(&scene, &frame, 4 * w, 4 * h, ISOTROPIC).unwrap();
    let four = kiln_runtime::offscreen::downsample(&big, w, h, 4);
    let partial = |img: &[[f32; 4]]| img.iter().filter(|p| p[3] > 0.0 && p[3] < 1.0).count();
    assert_eq!(partial(&one), 0);
    assert!(partial(&four) > 50, "{} anti-aliased edge pixels", partial(&four));
    for &i in &interior(&one, &one, w, h) {
        if four[i][3] == 1.0 {
            assert!(
                (four[i][0] - one[i][0]).abs() < 0.01,
                "pixel {i}: {} vs {}",
                four[i][0],
                one[i][0]
            );
        }
    }
}

#[test]
fn inconsistent_scenes_are_refused_not_drawn() {
    // The lower-level API checks what it is given: an index past the vertices,
    // a missing material, a NaN light-map texel each come back as an error.
    let gpu = Headless::new().unwrap();
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(0.0, 2.0, 2.0), Vec3::ZERO, 0.8, 0.01, 10.0),
        aspect: 1.0,
        light: None,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let good = unlit_textured(plane_mesh(1.0), image(1, 1, |_, _| [1.0; 4]), false);
    assert!(gpu.render(&good, &frame, 8, 8, ISOTROPIC).is_ok());
    let mut bad_index = good.clone();
    bad_index.meshes[0].indices[4] = 9;
    let mut bad_material = good.clone();
    bad_material.meshes[0].material = Some(3);
    let mut nan = good.clone();
    nan.lightmaps[0].texels[0][1] = f32::NAN;
    for (scene, needle) in [
        (bad_index, "index 9 out of range"),
        (bad_material, "material Some(3) does not exist"),
        (nan, "texel 0 is NaN or Inf"),
    ] {
        let e = gpu.render(&scene, &frame, 8, 8, ISOTROPIC).unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
    }
}

#[test]
fn a_mirrored_instance_shades_like_its_unmirrored_twin() {
    // A normal map tilting every normal towards +y of tangent space (up the
    // image: −Z on this plane), lit from −Z. The node mirrored in X (det < 0) is
    // the same surface, so it must shade the same: MikkTSpace's bitangent is
    // w·sign(det M)·cross(n, t) in world space (as Bevy does), since
    // cross(Mn, Mt) = det(M)·M(n × t) flips under a reflection. Without the sign
    // the mirrored plane's tilt points away from the light (≈ 25 % darker here).
    let tilt = Vec3::new(0.0, 0.5, 1.0).normalize();
    let normals = image(4, 4, |_, _| {
        [tilt.x * 0.5 + 0.5, tilt.y * 0.5 + 0.5, tilt.z * 0.5 + 0.5, 1.0]
    });
    let scene = |world: Mat4| SceneData {
        meshes: vec![plane_mesh(1.0)],
        materials: vec![MaterialData {
            base_color: Vec4::new(0.8, 0.8, 0.8, 1.0),
            normal_texture: Some(0),
            double_sided: true,
            ..Default::default()
        }],
        images: vec![normals.clone()],
        lightmaps: vec![],
        instances: vec![InstanceData {
            name: "plane".into(),
            meshes: vec![0],
            world,
            lightmap: None,
        }],
        cameras: vec![],
        lights: vec![],
        probes: None,
        reflections: None,
    };
    let (w, h) = (64, 48);
    let frame = FrameParams {
        camera: Camera::look_at(Vec3::new(0.0, 2.0, 0.5), Vec3::ZERO, 0.9, 0.05, 10.0),
        aspect: w as f32 / h as f32,
        light: Some(DirectionalLight::new(Vec3::new(0.0, -1.0, 0.8), Vec3::splat(3.0))),
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    };
    let gpu = Headless::new().unwrap();
    let centre = |img: &[[f32; 4]]| img[(h / 2 * w + w / 2) as usize][0];
    let plain = scene(Mat4::IDENTITY);
    let mirrored = scene(Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
    let cpu = |s: &SceneData| reference::render(s, &frame, w, h);
    let gpu = |s: &SceneData| gpu.render(s, &frame, w, h, ISOTROPIC).unwrap();
    for (what, a, b) in [
        ("cpu", centre(&cpu(&plain)), centre(&cpu(&mirrored))),
        ("gpu", centre(&gpu(&plain)), centre(&gpu(&mirrored))),
    ] {
        // Flat would be 3·0.8·(0.78)/π; the tilt towards the light raises it.
        let flat = 3.0 * 0.8 * Vec3::Y.dot(Vec3::new(0.0, 1.0, -0.8).normalize()) / std::f32::consts::PI;
        assert!(
            a > flat * 1.05,
            "{what}: the tilt does not face the light ({a} vs flat {flat})"
        );
        assert!((a - b).abs() < 0.005 * a, "{what}: plain {a}, mirrored {b}");
    }
}

/// A green plane of half-size 0.5 (glTF MASK, cutoff 0.5) 0.3 above a floor
/// of half-size 1 and colour `floor`. The plane's 8×8 texture has alpha 0 on
/// its half at x < 4 (world x < 0) and 1 on the other. `lit`: both lit by a
/// light map of exactly 1, so each shows its base colour; else no light map.
fn half_cut_plane_over_floor(floor: Vec4, lit: bool) -> SceneData {
    let unit = Lightmap {
        width: 1,
        height: 1,
        texels: vec![[1.0; 4]],
        directional: None,
        shadowmask: None,
    };
    let at = |name: &str, mesh: usize, y: f32| InstanceData {
        name: name.into(),
        meshes: vec![mesh],
        world: Mat4::from_translation(Vec3::Y * y),
        lightmap: lit.then_some(LightmapRef {
            atlas: 0,
            scale_offset: [1.0, 1.0, 0.0, 0.0],
        }),
    };
    let mut bottom = plane_mesh(1.0);
    bottom.material = Some(0);
    let mut top = plane_mesh(0.5);
    top.material = Some(1);
    SceneData {
        meshes: vec![bottom, top],
        materials: vec![
            MaterialData {
                base_color: floor,
                ..Default::default()
            },
            MaterialData {
                base_color: Vec4::new(0.0, 1.0, 0.0, 1.0),
                base_color_texture: Some(0),
                alpha_cutoff: Some(0.5),
                double_sided: true,
                ..Default::default()
            },
        ],
        images: vec![image(8, 8, |x, _| [1.0, 1.0, 1.0, if x < 4 { 0.0 } else { 1.0 }])],
        lightmaps: if lit { vec![unit] } else { vec![] },
        instances: vec![at("floor", 0, 0.0), at("top", 1, 0.3)],
        cameras: vec![],
        lights: vec![],
        probes: None,
        reflections: None,
    }
}

/// [`half_cut_plane_over_floor`] over a red floor, its plane made BLEND of
/// alpha factor 0.5 (× its texture's 0 and 1), lit by a unit light map.
fn half_blend_plane_over_red_floor() -> SceneData {
    let mut scene = half_cut_plane_over_floor(Vec4::new(1.0, 0.0, 0.0, 1.0), true);
    let green = &mut scene.materials[1];
    (green.alpha_cutoff, green.blend, green.base_color.w) = (None, true, 0.5);
    scene
}

/// `scene` in `frame` at `size` by the GPU pass and by the CPU reference,
/// which must agree ([`assert_matches`], under `name`): (GPU, CPU).
fn matching(name: &str, scene: &SceneData, frame: &FrameParams, (w, h): (u32, u32)) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    let c = reference::render(scene, frame, w, h);
    let g = Headless::new().unwrap().render(scene, frame, w, h, ISOTROPIC).unwrap();
    assert_matches(name, &g, &c, w, h);
    (g, c)
}

/// Seen from (0, 2, 0) straight down, square: world +Z is up in the image and
/// world −X to its right; a floor point's x at depth 2 is 0.966 (tan 0.45 · 2)
/// per half image.
fn from_above(light: Option<DirectionalLight>) -> FrameParams {
    FrameParams {
        camera: Camera::look_at(Vec3::new(0.0, 2.0, 0.0), Vec3::ZERO, 0.9, 0.05, 10.0),
        aspect: 1.0,
        light,
        exposure: 1.0,
        directional: true,
        punctual: Vec::new(),
    }
}

#[test]
fn a_masked_surface_is_cut_out_where_its_alpha_is_below_the_cutoff() {
    // The half cut-out plane over a red floor, both showing their base colour,
    // seen from straight above: through the cut-out half the floor shows
    // (red), elsewhere the plane (green); the GPU pass and the CPU reference
    // agree.
    let scene = half_cut_plane_over_floor(Vec4::new(1.0, 0.0, 0.0, 1.0), true);
    let (w, h) = (128, 128);
    let frame = from_above(None);
    let (g, c) = matching("masked-plane", &scene, &frame, (w, h));
    // The plane spans ±0.5 seen from 1.7: about ±0.61 of the half-width, so
    // pixels 20 % left and right of centre lie on its two halves (the cut-out
    // x < 0 on the image's right); the image's corners see the floor only.
    let at = |img: &[[f32; 4]], x: u32, y: u32| Vec3::from_slice(&img[(y * w + x) as usize][..3]);
    for img in [&g, &c] {
        let (solid, cut) = (at(img, w / 2 - w / 5, h / 2), at(img, w / 2 + w / 5, h / 2));
        assert!(
            (cut - Vec3::X).length() < 1e-3,
            "the cut-out half shows the floor: {cut}"
        );
        assert!(
            (solid - Vec3::Y).length() < 1e-3,
            "the other half shows the plane: {solid}"
        );
        assert!((at(img, 2, 2) - Vec3::X).length() < 1e-3, "a corner shows the floor");
    }
}

#[test]
fn a_masked_caster_casts_no_shadow_where_it_is_cut_out() {
    // The half cut-out plane over a white floor, no light map, under a
    // realtime sun along (1, −1, 0): each floor point's shadow ray rises to
    // the plane 0.3 further along −x. Seen from straight above:
    // - floor x = −0.1, seen through the cut-out half, its ray to the sun
    //   through the cut-out half too (at x = −0.4): lit;
    // - floor x = −0.8, its ray past the plane: lit, the same;
    // - floor x = 0.65, beside the plane, its ray through the solid half
    //   (x = 0.35): in shadow.
    // The GPU pass (its caster pass discards cut-out fragments) and the CPU
    // reference agree.
    let scene = half_cut_plane_over_floor(Vec4::ONE, false);
    let (w, h) = (128, 128);
    let frame = from_above(Some(DirectionalLight::new(Vec3::new(1.0, -1.0, 0.0), Vec3::splat(3.0))));
    let (g, c) = matching("masked-caster", &scene, &frame, (w, h));
    let px = |x: f32| ((w / 2) as f32 + (-x / 0.966) * (w / 2) as f32) as u32;
    // E⊥ cos 45° / π on a white floor.
    let lit = 3.0 * std::f32::consts::FRAC_1_SQRT_2 / std::f32::consts::PI;
    for (name, img) in [("gpu", &g), ("cpu", &c)] {
        let v = |x: f32| img[((h / 2) * w + px(x)) as usize][0];
        assert!(
            (v(-0.1) - lit).abs() < 0.01 * lit,
            "{name}: through the cut-out: {} vs {lit}",
            v(-0.1)
        );
        assert!(
            (v(-0.8) - lit).abs() < 0.01 * lit,
            "{name}: beside the plane: {} vs {lit}",
            v(-0.8)
        );
        assert!(v(0.65) < 0.01 * lit, "{name}: in the solid half's shadow: {}", v(0.65));
    }
}

#[test]
fn blended_surfaces_are_composited_back_to_front_by_their_alpha() {
    // glTF BLEND: over the red floor, the half cut-out plane made BLEND with
    // alpha 0.5 × its texture's (0 on one half, 1 on the other) at height
    // 0.3, and above it at 0.6 a blue BLEND plane of alpha 0.5, listed first
    // so that drawing in the scene's order would put it under the green one.
    // Seen from above, each pixel is source-over, far to near:
    // - through both on the plane's textured half: 0.5·blue + 0.5·(0.5·green
    //   + 0.5·red) = (0.25, 0.25, 0.5) (the wrong order gives green 0.5);
    // - on its zero-alpha half: 0.5·blue + 0.5·red;
    // - a corner, beside both: the floor.
    // The GPU pass and the CPU reference agree.
    let mut scene = half_blend_plane_over_red_floor();
    scene.materials.push(MaterialData {
        base_color: Vec4::new(0.0, 0.0, 1.0, 0.5),
        blend: true,
        double_sided: true,
        ..Default::default()
    });
    let mut veil = plane_mesh(0.5);
    veil.material = Some(2);
    scene.meshes.push(veil);
    let mut above = scene.instances[1].clone();
    (above.name, above.meshes, above.world) = ("veil".into(), vec![2], Mat4::from_translation(Vec3::Y * 0.6));
    scene.instances.insert(0, above);
    let (w, h) = (128, 128);
    let frame = from_above(None);
    let (g, c) = matching("blended-planes", &scene, &frame, (w, h));
    // As in the masked test: 20 % left of centre on the textured half, 20 %
    // right on the other; the veil (±0.5 at 1.4 below the eye) covers both.
    // Colour channels of 0 and 1 and alphas of 0.5 × texels 0 and 255 under
    // a unit light map: compositing is exact but for f32 rounding (measured
    // below 1e-6 on lavapipe), so 1e-5.
    let at = |img: &[[f32; 4]], x: u32, y: u32| Vec4::from_array(img[(y * w + x) as usize]);
    for (name, img) in [("gpu", &g), ("cpu", &c)] {
        let (both, veiled) = (at(img, w / 2 - w / 5, h / 2), at(img, w / 2 + w / 5, h / 2));
        assert!(
            (both - Vec4::new(0.25, 0.25, 0.5, 1.0)).length() < 1e-5,
            "{name}: through both planes: {both}"
        );
        assert!(
            (veiled - Vec4::new(0.5, 0.0, 0.5, 1.0)).length() < 1e-5,
            "{name}: through the veil alone: {veiled}"
        );
        assert!(
            (at(img, 2, 2) - Vec4::new(1.0, 0.0, 0.0, 1.0)).length() < 1e-3,
            "{name}: a corner shows the floor"
        );
    }
}

#[test]
fn blended_surfaces_of_one_scene_composite_over_another_scenes_opaque_ones() {
    // The green half-cut BLEND plane (alpha 0.5 × texture) in a scene of its
    // own, uploaded and listed before the red floor's scene: every scene's
    // opaque draws go first (`draw_opaque`), then all BLEND draws
    // (`draw_blended`), so the plane still composites over the floor:
    // (0.5, 0.5, 0) on its textured half. Drawing each scene whole in turn
    // would leave the floor alone there (the plane writes no depth).
    let both = half_blend_plane_over_red_floor();
    let mut plane = both.clone();
    plane.instances.remove(0);
    let mut floor = both;
    floor.instances.remove(1);
    let gpu = Headless::new().unwrap();
    let renderer = kiln_runtime::gpu::Renderer::new(&gpu.device, gpu.format, ISOTROPIC);
    let upload = |s: &SceneData| kiln_runtime::gpu::GpuScene::upload(&gpu.device, &gpu.queue, &renderer, s).unwrap();
    let (p, f) = (upload(&plane), upload(&floor));
    let (w, h) = (128, 128);
    let img = gpu.draw(&renderer, &[&p, &f], &from_above(None), (w, h)).unwrap();
    let at = |x: u32, y: u32| Vec4::from_array(img[(y * w + x) as usize]);
    let (mixed, cut) = (at(w / 2 - w / 5, h / 2), at(w / 2 + w / 5, h / 2));
    // Exact but for f32 rounding, as in the test above.
    assert!(
        (mixed - Vec4::new(0.5, 0.5, 0.0, 1.0)).length() < 1e-5,
        "the plane over the other scene's floor: {mixed}"
    );
    assert!(
        (cut - Vec4::new(1.0, 0.0, 0.0, 1.0)).length() < 1e-3,
        "its zero-alpha half: the floor: {cut}"
    );
}
