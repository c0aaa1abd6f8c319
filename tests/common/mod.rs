//! Helpers shared by the end-to-end tests: run the `kiln` binary, read its output,
//! and recover each texel's sample point from a fixture scene.
#![allow(dead_code)]

use glam::{Mat4, Vec2, Vec3};
use kiln_bake::texel::coverage::{closest_point_barycentric, for_each_covered_texel};
use kiln_fixtures::{Container, Scene};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn kiln() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kiln"))
}

/// Run `kiln bake lightmap scene --out out <args>` and return its output.
pub fn bake(scene: &Path, out: &Path, args: &[&str]) -> Output {
    kiln()
        .args(["bake", "lightmap"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(args)
        .output()
        .expect("kiln runs")
}

/// Bake and insist on success, printing stderr otherwise.
pub fn bake_ok(scene: &Path, out: &Path, args: &[&str]) -> kiln_runtime::Bake {
    let o = bake(scene, out, args);
    assert!(
        o.status.success(),
        "kiln failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    kiln_runtime::Bake::load(out).expect("bake output loads")
}

/// Write a fixture scene into `dir/name` and return its path.
pub fn write_scene(scene: &Scene, dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    let container = if name.ends_with(".glb") {
        Container::Glb
    } else {
        Container::Separate
    };
    scene.write(&p, container).expect("fixture writes");
    p
}

/// World transform of a root fixture node.
pub fn node_matrix(scene: &Scene, node: usize) -> Mat4 {
    let n = &scene.nodes[node];
    match n.matrix {
        Some(m) => Mat4::from_cols_array(&m),
        None => Mat4::from_scale_rotation_translation(n.scale.unwrap_or(Vec3::ONE), n.rotation, n.translation),
    }
}

/// Per texel of a `res`² atlas: the world-space sample point and normal of the
/// triangle of `mesh` that bakes it, chosen exactly as Kiln's rasterizer does
/// (centre inside a triangle, else the closest point of the nearest triangle).
pub fn sample_points(scene: &Scene, mesh: usize, world: Mat4, so: [f32; 4], res: u32) -> Vec<Option<(Vec3, Vec3)>> {
    let mut best: Vec<Option<(f32, Vec3, Vec3)>> = vec![None; (res * res) as usize];
    for p in &scene.meshes[mesh].1 {
        let uv1 = p.uv1.as_ref().expect("fixture has uv1");
        for t in p.indices.chunks_exact(3) {
            let tc: [Vec2; 3] = std::array::from_fn(|k| {
                Vec2::new(
                    uv1[t[k] as usize].x * so[0] + so[2],
                    uv1[t[k] as usize].y * so[1] + so[3],
                ) * res as f32
            });
            let pos: [Vec3; 3] = std::array::from_fn(|k| world.transform_point3(p.positions[t[k] as usize]));
            let n = (pos[1] - pos[0]).cross(pos[2] - pos[0]).normalize();
            for_each_covered_texel(tc, res, res, |x, y| {
                let (b1, b2, d2) = closest_point_barycentric(tc, Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
                let w = pos[0] * (1.0 - b1 - b2) + pos[1] * b1 + pos[2] * b2;
                let i = (y * res + x) as usize;
                if best[i].is_none_or(|(bd, _, _)| d2 < bd) {
                    best[i] = Some((d2, w, n));
                }
            });
        }
    }
    best.into_iter().map(|b| b.map(|(_, p, n)| (p, n))).collect()
}

/// A horizontal plane of half-size `h` at y = 0 facing +Y, one chart.
pub fn plane(scene: &mut Scene, h: f32, material: usize) -> usize {
    let mut p = kiln_fixtures::Prim {
        material,
        ..Default::default()
    };
    p.quad(Vec3::ZERO, Vec3::X * h, Vec3::NEG_Z * h);
    scene.mesh("plane", vec![p])
}

/// Mean red channel of atlas 0's valid texels.
pub fn valid_mean(b: &kiln_runtime::Bake) -> f64 {
    let v: Vec<f64> = b.atlases[0]
        .texels
        .iter()
        .filter(|t| t[3] == 1.0)
        .map(|t| t[0] as f64)
        .collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// Relative RMSE of atlas 0 against a reference, over texels valid in both.
pub fn rel_rmse(a: &kiln_runtime::Bake, r: &kiln_runtime::Bake) -> f64 {
    let (mut se, mut sr) = (0.0f64, 0.0f64);
    for (x, y) in a.atlases[0].texels.iter().zip(&r.atlases[0].texels) {
        if x[3] == 1.0 && y[3] == 1.0 {
            se += (rgb(*x) - rgb(*y)).length_squared() as f64;
            sr += rgb(*y).length_squared() as f64;
        }
    }
    (se / sr).sqrt()
}

/// The unbiased mode: full paths, not denoised. Analytic tests hold their
/// tolerances in it; the default estimator is tested beside it where the issue
/// asks (the furnace, the form-factor sphere, the broken furnace).
pub const UNBIASED: [&str; 4] = ["--estimator", "path", "--denoise", "off"];

/// `args` followed by [`UNBIASED`].
pub fn unbiased<'a>(args: &[&'a str]) -> Vec<&'a str> {
    [args, &UNBIASED[..]].concat()
}

/// The unbiased mode with every sample from the texel's one sample point
/// (`--footprint off`), for tests that compare a texel exactly (1e-4) with the
/// analytic value at that point. With footprints a texel is the mean over its
/// square, which differs from the value at one point by O(texel²) curvature.
pub fn at_points<'a>(args: &[&'a str]) -> Vec<&'a str> {
    [args, &UNBIASED[..], &["--footprint", "off"]].concat()
}

pub fn rgb(t: [f32; 4]) -> Vec3 {
    Vec3::new(t[0], t[1], t[2])
}

/// Run the Khronos glTF validator (tools/gltf-validator) and insist on zero errors.
pub fn validate(gltf: &Path) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tools/gltf-validator/validate.mjs");
    let modules = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tools/gltf-validator/node_modules/gltf-validator"
    );
    assert!(
        Path::new(modules).exists(),
        "the Khronos glTF validator is not installed: run `npm ci --prefix tools/gltf-validator` (.ci/run does)"
    );
    let o = Command::new("node").arg(script).arg(gltf).output().expect("node runs");
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "validator output is not JSON ({e}): {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    assert_eq!(
        report["issues"]["numErrors"], 0,
        "validator errors: {:#}",
        report["issues"]["messages"]
    );
}

/// A plane of half-size 1 at y = 0 with a 0.5 m cube hovering 0.5 m above it
/// (node extras `block_extras`), under `light`, packed for `res`²; returns the
/// scene and the plane's and the cube's mesh indices.
pub fn plane_and_block(
    block_extras: Option<serde_json::Value>,
    light: kiln_fixtures::Light,
    light_pos: Vec3,
    light_dir: Vec3,
    res: u32,
) -> (Scene, usize, usize) {
    let mut s = Scene::default();
    let m = s.material("white", [0.5; 3], [0.0; 3]);
    let plane_mesh = plane(&mut s, 1.0, m);
    s.node("plane", plane_mesh, Vec3::ZERO);
    let mut b = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    b.cuboid(Vec3::ZERO, Vec3::splat(0.25), false);
    let block = s.mesh("block", vec![b]);
    let n = s.node("block", block, Vec3::new(0.0, 0.5, 0.0));
    s.nodes[n].extras = block_extras;
    s.light("light", light, light_pos, light_dir);
    s.pack(res, 2);
    (s, plane_mesh, block)
}

/// Where the tests leave images a person can open: target/test-output/.
pub fn test_output_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("../test-output");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The Khronos NormalTangentMirrorTest fixture copied into `dir` with a
/// KHR_lights_punctual sun added (travelling along `sun`), as `mirror-sun.gltf`.
pub fn mirror_test_with_sun(dir: &Path, sun: Vec3) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/normal-tangent-mirror-test");
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    let text = std::fs::read(src.join("NormalTangentMirrorTest.gltf")).unwrap();
    let mut g: serde_json::Value = serde_json::from_slice(&text).unwrap();
    let q = glam::Quat::from_rotation_arc(Vec3::NEG_Z, sun.normalize());
    g["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual"]);
    g["extensions"] = serde_json::json!({"KHR_lights_punctual": {"lights": [
        {"type": "directional", "name": "sun", "color": [1.0, 0.95, 0.85], "intensity": 3.0}
    ]}});
    let nodes = g["nodes"].as_array_mut().unwrap();
    nodes.push(serde_json::json!({"name": "sun", "rotation": q.to_array(), "extensions": {"KHR_lights_punctual": {"light": 0}}}));
    let sun_node = nodes.len() - 1;
    g["scenes"][0]["nodes"].as_array_mut().unwrap().push(sun_node.into());
    let p = dir.join("mirror-sun.gltf");
    std::fs::write(&p, serde_json::to_vec_pretty(&g).unwrap()).unwrap();
    p
}

/// A grey UV sphere of radius `r` (`seg` × `rings` quads, TEXCOORD_0 only) at
/// the origin, node and mesh "sphere": the high and low polys of normal bakes.
pub fn sphere_scene(r: f32, seg: u32, rings: u32) -> Scene {
    let mut s = Scene::default();
    let m = s.material("grey", [0.5; 3], [0.0; 3]);
    let mut p = kiln_fixtures::Prim {
        material: m,
        ..Default::default()
    };
    p.sphere(Vec3::ZERO, r, seg, rings);
    let mesh = s.mesh("sphere", vec![p]);
    s.node("sphere", mesh, Vec3::ZERO);
    s
}

/// sRGB 8-bit → linear.
pub fn linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A 4×4 white plane, a light-mapped white board floating above it and a sun
/// at ~60° elevation of illuminance 3, `mode` on its node; black sky.
pub fn mixed_sun_scene(mode: Option<&str>) -> kiln_fixtures::Scene {
    let sun = kiln_fixtures::Light::Directional {
        color: [1.0; 3],
        intensity: 3.0,
    };
    mixed_light_scene(mode, ("sun", sun), Vec3::new(0.0, 4.0, 0.0), Vec3::new(0.5, -1.0, 0.2))
}

/// `scene(None)` and `scene(Some("mixed"))` written as `d/baked.gltf` and
/// `d/mixed.gltf` and baked with `args` into `d/baked` and `d/mixed`; returns
/// the mixed scene's path.
pub fn bake_baked_and_mixed(d: &Path, scene: fn(Option<&str>) -> kiln_fixtures::Scene, args: &[&str]) -> PathBuf {
    let mut mixed = PathBuf::new();
    for (mode, name) in [(None, "baked"), (Some("mixed"), "mixed")] {
        let p = write_scene(&scene(mode), d, &format!("{name}.gltf"));
        bake_ok(&p, &d.join(name), args);
        mixed = p;
    }
    mixed
}

/// `kiln preview` of `d/<bake>/<stem>.gltf` from `view` with `extra` into
/// `d/<out>`, copied to the test output as `<prefix>-<out>`, read back.
pub fn preview_shot(
    d: &Path,
    (bake, stem): (&str, &str),
    out: &str,
    view: &[&str; 6],
    extra: &[&str],
    prefix: &str,
) -> image::RgbaImage {
    let p = d.join(out);
    kiln_preview_from(&d.join(bake).join(format!("{stem}.gltf")), &p, view, extra);
    std::fs::copy(&p, test_output_dir().join(format!("{prefix}-{out}"))).unwrap();
    rgba(&p)
}

/// [`mixed_sun_scene`] with `light` (name, light) at `pos` pointing along `dir`.
pub fn mixed_light_scene(
    mode: Option<&str>,
    (name, light): (&str, kiln_fixtures::Light),
    pos: Vec3,
    dir: Vec3,
) -> kiln_fixtures::Scene {
    let mut s = kiln_fixtures::Scene::default();
    let white = s.material("white", [0.6; 3], [0.0; 3]);
    let mesh = plane(&mut s, 2.0, white);
    s.node("plane", mesh, Vec3::ZERO);
    let mut board = kiln_fixtures::Prim {
        material: white,
        ..Default::default()
    };
    board.cuboid(Vec3::new(-0.3, 0.6, 0.0), Vec3::new(0.5, 0.05, 0.5), false);
    let bm = s.mesh("board", vec![board]);
    s.node("board", bm, Vec3::ZERO);
    let sun = s.light(name, light, pos, dir);
    if let Some(m) = mode {
        s.nodes[sun].extras = Some(serde_json::json!({"kiln": {"mode": m}}));
    }
    s.pack(128, 2);
    s
}

/// The mixed-sun scene's direct light on its plane, ρ·E·cos θ/π with
/// cos θ = 1/|(0.5, −1, 0.2)|: what separates sunlit from shadowed pixels.
pub const MIXED_SUN_DIRECT: f32 = 0.6 * 3.0 / 1.135_781_7 / std::f32::consts::PI;

/// A runtime's picture of a mixed sun against the fully baked one.
#[derive(Debug)]
pub struct Consistency {
    /// Lit pixels compared (baked luminance above 0.05).
    pub compared: usize,
    /// Pixels the baked picture has in sunlight.
    pub sunlit: usize,
    /// Relative luminance difference: mean and 95th percentile.
    pub mean: f32,
    pub p95: f32,
    /// Pixels sunlit in one picture and shadowed in the other (each decisively:
    /// see [`mixed_consistency`]) more than 1.5 px from the baked picture's
    /// boundary (every 3×3 neighbour decisively of the pixel's baked class).
    pub far_mismatch: Vec<(u32, u32)>,
}

impl Consistency {
    /// The bounds: 2 % mean, 5 % at the 95th percentile, no pixel off
    /// the shadow boundary by more than 1.5 px; and enough of the picture lit
    /// for the numbers to mean something.
    pub fn assert_within_bounds(&self) {
        assert!(
            self.compared > 20_000 && self.sunlit > 10_000,
            "{} pixels compared, {} sunlit",
            self.compared,
            self.sunlit
        );
        assert!(
            self.mean <= 0.02 && self.p95 <= 0.05,
            "relative difference: mean {:.4}, p95 {:.4}",
            self.mean,
            self.p95
        );
        assert!(
            self.far_mismatch.is_empty(),
            "{} pixels off the shadow boundary by more than 1.5 px: {:?}",
            self.far_mismatch.len(),
            &self.far_mismatch[..self.far_mismatch.len().min(10)]
        );
    }
}

/// Compare `mixed` (baked-indirect light map + a runtime's sun) with `baked` (the
/// sun in the light map); `indirect` is the light map alone. A pixel is sunlit
/// where it exceeds `indirect` by more than 3/4 of `direct`, shadowed where by
/// less than 1/4, neither in between (a surface the sun grazes, a penumbra):
/// only a sunlit pixel shadowed in the other picture, or the reverse, counts
/// as a boundary displaced.
pub fn mixed_consistency(
    baked: &image::RgbaImage,
    mixed: &image::RgbaImage,
    indirect: &image::RgbaImage,
    direct: f32,
) -> Consistency {
    let lum = |p: &image::Rgba<u8>| 0.2126 * linear(p[0]) + 0.7152 * linear(p[1]) + 0.0722 * linear(p[2]);
    let (w, h) = baked.dimensions();
    let class = |img: &image::RgbaImage, x: u32, y: u32| {
        let d = lum(img.get_pixel(x, y)) - lum(indirect.get_pixel(x, y));
        if d > 0.75 * direct {
            Some(true)
        } else if d < 0.25 * direct {
            Some(false)
        } else {
            None
        }
    };
    let (mut rel, mut far_mismatch) = (Vec::new(), Vec::new());
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let (pb, pm) = (baked.get_pixel(x, y), mixed.get_pixel(x, y));
            if pb[3] < 255 || pm[3] < 255 {
                continue;
            }
            let lb = lum(pb);
            if lb > 0.05 {
                rel.push((lum(pm) - lb).abs() / lb);
            }
            let (cb, cm) = (class(baked, x, y), class(mixed, x, y));
            if cb.is_some() && cm.is_some() && cb != cm {
                let near = (-1i32..=1).any(|dy| {
                    (-1i32..=1)
                        .any(|dx| class(baked, (x as i32 + dx) as u32, (y as i32 + dy) as u32) != class(baked, x, y))
                });
                if !near {
                    far_mismatch.push((x, y));
                }
            }
        }
    }
    rel.sort_by(f32::total_cmp);
    Consistency {
        compared: rel.len(),
        sunlit: (0..w * h).filter(|&k| class(baked, k % w, k / w) == Some(true)).count(),
        mean: rel.iter().sum::<f32>() / rel.len().max(1) as f32,
        p95: rel.get(rel.len() * 95 / 100).copied().unwrap_or(f32::INFINITY),
        far_mismatch,
    }
}

/// `kiln preview` of `gltf` into `out` from `view` (camera, look-at, fov,
/// width, height, near), with `extra` flags.
pub fn kiln_preview_from(gltf: &Path, out: &Path, view: &[&str; 6], extra: &[&str]) {
    let o = kiln()
        .arg("preview")
        .arg(gltf)
        .arg("--out")
        .arg(out)
        .args(["--camera-pos", view[0], "--look-at", view[1], "--fov-y", view[2]])
        .args(["--width", view[3], "--height", view[4], "--anisotropy", "1", "--quiet"])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// An image file as RGBA8.
pub fn rgba(p: &Path) -> image::RgbaImage {
    image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgba8()
}

/// `kiln unwrap INPUT --out OUT` (a glTF), which must succeed and pass the
/// Khronos validator; its stdout and the scene it wrote.
pub fn unwrapped(input: &Path, out: &Path) -> (String, kiln_scene::Scene) {
    let o = kiln().arg("unwrap").arg(input).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    validate(out);
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        kiln_scene::load(out).unwrap(),
    )
}

/// `data` from `camera` at `size`, no realtime light, by the GPU pass and by
/// the CPU reference.
pub fn gpu_and_reference(
    data: &kiln_runtime::scene::SceneData,
    camera: kiln_runtime::camera::Camera,
    size: (u32, u32),
) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    let f = kiln_runtime::gpu::FrameParams {
        camera,
        aspect: size.0 as f32 / size.1 as f32,
        light: None,
        punctual: Vec::new(),
        exposure: 1.0,
        directional: true,
    };
    let gpu = kiln_runtime::offscreen::Headless::new()
        .unwrap()
        .render(data, &f, size.0, size.1, kiln_runtime::gpu::Filtering::default())
        .unwrap();
    (gpu, kiln_runtime::reference::render(data, &f, size.0, size.1))
}
