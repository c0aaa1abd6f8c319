//! glTF `alphaMode` in the light-map bake (docs/CONVENTIONS.md, "Alpha"): a
//! MASK surface is absent where its alpha is below the cutoff, a BLEND one
//! passes 1 − alpha of the light. Each bake is held to the view-factor answer
//! of a floor under a square occluder, or to an exact invariant.

use crate::common::*;
use glam::{Mat4, Vec3};
use kiln_fixtures::{Prim, Scene};

/// The view factor from a point of the floor (normal +Y) to the square
/// |x|, |z| ≤ `a` at height `h` above the floor, from the point at (`x`, `z`):
/// the sum of its four corner rectangles' (Howell's catalogue, B-3: a
/// differential area parallel to a rectangle with a corner above it).
fn view_factor(x: f32, z: f32, a: f32, h: f32) -> f64 {
    let corner = |u: f64, v: f64| {
        let (a, b) = (u / h as f64, v / h as f64);
        let (ra, rb) = ((1.0 + a * a).sqrt(), (1.0 + b * b).sqrt());
        (a / ra * (b / ra).atan() + b / rb * (a / rb).atan()) / (2.0 * std::f64::consts::PI)
    };
    let (x, z, a) = (x as f64, z as f64, a as f64);
    let mut f = 0.0;
    for u in [a - x, a + x] {
        for v in [a - z, a + z] {
            f += corner(u, v);
        }
    }
    f
}

/// An RGBA PNG of black texels whose alpha is `alpha(x, y)`.
fn alpha_png(w: u32, h: u32, alpha: impl Fn(u32, u32) -> u8) -> Vec<u8> {
    let img = image::RgbaImage::from_fn(w, h, |x, y| image::Rgba([0, 0, 0, alpha(x, y)]));
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
    bytes.into_inner()
}

/// The checker's alpha at texel (x, y): 32 × 32 cells of 4² texels, 1 and 0.
fn checker_alpha(x: i64, y: i64) -> f64 {
    (((x.rem_euclid(128) / 4) + (y.rem_euclid(128) / 4)) % 2 == 0) as u32 as f64
}

/// A 128² checker PNG ([`checker_alpha`]).
fn checker() -> Vec<u8> {
    alpha_png(128, 128, |x, y| (checker_alpha(x as i64, y as i64) * 255.0) as u8)
}

/// The share of the checker that is there at `cutoff`: its bilinear alpha
/// (texel centres at half-integers, glTF's LINEAR filter) at or above the
/// cutoff, over one 8 × 8-texel period on a 512² grid. Half at 0.5 (each cell
/// edge is crossed symmetrically), more at lower cutoffs.
fn checker_coverage(cutoff: f64) -> f64 {
    let n = 512;
    let mut there = 0;
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (
                (i as f64 + 0.5) * 8.0 / n as f64 - 0.5,
                (j as f64 + 0.5) * 8.0 / n as f64 - 0.5,
            );
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            let top = checker_alpha(x0, y0) * (1.0 - fx) + checker_alpha(x0 + 1, y0) * fx;
            let bottom = checker_alpha(x0, y0 + 1) * (1.0 - fx) + checker_alpha(x0 + 1, y0 + 1) * fx;
            there += (top * (1.0 - fy) + bottom * fy >= cutoff) as u32;
        }
    }
    there as f64 / (n * n) as f64
}

const A: f32 = 1.0;
const H: f32 = 1.0;

/// A 1 × 1 m floor (white, mesh 0) under a 2 × 2 m square at height 1 m
/// facing it (mesh 1), of material `occluder`, emitting `le`.
fn floor_under(occluder: kiln_fixtures::Material) -> Scene {
    let mut s = Scene::default();
    let white = s.material("floor", [0.8, 0.8, 0.8], [0.0; 3]);
    s.materials.push(occluder);
    let floor = plane(&mut s, 0.5, white);
    let mut p = Prim {
        material: 1,
        ..Default::default()
    };
    // X × Z = −Y: the square faces the floor.
    p.quad(Vec3::Y * H, Vec3::X * A, Vec3::Z * A);
    let top = s.mesh("occluder", vec![p]);
    s.node("floor", floor, Vec3::ZERO);
    s.node("occluder", top, Vec3::ZERO);
    s.pack(64, 2);
    s
}

fn material(
    name: &str,
    emissive: [f32; 3],
    alpha: f32,
    png: Option<Vec<u8>>,
    mode: Option<(&'static str, Option<f32>)>,
) -> kiln_fixtures::Material {
    kiln_fixtures::Material {
        name: name.into(),
        base_color: [0.0, 0.0, 0.0, alpha],
        emissive,
        double_sided: false,
        base_color_png: png,
        emissive_png: None,
        metallic_roughness: None,
        alpha: mode,
    }
}

/// The floor's texels against `expected(point)`: (mean ratio, worst ratio's
/// distance from 1).
fn floor_ratios(s: &Scene, bake: &kiln_runtime::Bake, expected: impl Fn(Vec3) -> f64) -> (f64, f64) {
    let pts = sample_points(s, 0, Mat4::IDENTITY, [1.0, 1.0, 0.0, 0.0], 64);
    let ratios: Vec<f64> = pts
        .iter()
        .zip(&bake.atlases[0].texels)
        .filter(|(p, t)| p.is_some() && t[3] == 1.0)
        .map(|(p, t)| t[0] as f64 / expected(p.unwrap().0))
        .collect();
    assert!(ratios.len() > 200, "the floor has {} texels", ratios.len());
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    let worst = ratios.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
    (mean, worst)
}

#[test]
fn a_cut_out_or_translucent_occluder_lets_the_sky_through_by_its_coverage() {
    // Under a uniform sky of radiance 1 and a black square (it reflects
    // nothing), a floor point's E/π is 1 − c·F: F the square's view factor,
    // c the fraction of the light it stops. OPAQUE stops all of it; a MASK
    // checker the share of it whose alpha reaches the cutoff (half at the
    // default 0.5; at 0.1, `checker_coverage`); BLEND of alpha 0.75, 0.75
    // (each ray meets it there with that probability). The unbiased mode at
    // the texel's point (`--footprint off`), 1024 paths. Each path sees the
    // sky or not, so at E/π ≈ 0.6 independent draws would leave σ ≈
    // √(0.6 · 0.4 / 1024) / 0.6 ≈ 2.6 % per texel; the Sobol points stratify
    // the directions, and the measured spread is 0.6 % opaque, 1.6–1.7 %
    // masked and BLEND (worst texels 1.6 %, 4.8–5.7 %, 6.4 %). So every texel
    // holds to 10 % (about 6σ), and the mean of the floor's 361 texels to
    // 0.5 % (σ of the mean about 0.1 %; measured within 0.2 % in every case). The checker's cells are
    // 6 cm seen from 1 m: their pattern moves the answer by far less.
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, kiln_fixtures::Material, f64); 5] = [
        ("opaque", material("opaque", [0.0; 3], 1.0, Some(checker()), None), 1.0),
        (
            "mask",
            material("mask", [0.0; 3], 1.0, Some(checker()), Some(("MASK", None))),
            0.5,
        ),
        (
            "mask-low-cutoff",
            material("m2", [0.0; 3], 1.0, Some(checker()), Some(("MASK", Some(0.1)))),
            checker_coverage(0.1),
        ),
        (
            "blend",
            material("blend", [0.0; 3], 0.75, None, Some(("BLEND", None))),
            0.75,
        ),
        // Alpha 0.4 under the default cutoff 0.5: not there at all.
        (
            "mask-below-cutoff",
            material("m3", [0.0; 3], 0.4, None, Some(("MASK", None))),
            0.0,
        ),
    ];
    assert!((checker_coverage(0.5) - 0.5).abs() < 1e-9, "half the checker at 0.5");
    for (name, m, stopped) in cases {
        let s = floor_under(m);
        let path = write_scene(&s, dir.path(), &format!("{name}.gltf"));
        let bake = bake_ok(
            &path,
            &dir.path().join(name),
            &at_points(&[
                "--resolution",
                "64",
                "--samples",
                "1024",
                "--bounces",
                "1",
                "--sky",
                "1,1,1",
            ]),
        );
        let (mean, worst) = floor_ratios(&s, &bake, |p| 1.0 - stopped * view_factor(p.x, p.z, A, H));
        assert!((mean - 1.0).abs() < 0.005, "{name}: floor mean {mean:.4}× the answer");
        assert!(worst < 0.10, "{name}: a texel off by {worst:.4}");
    }
}

#[test]
fn a_cut_out_emitter_emits_only_where_it_is_there() {
    // A MASK checker lamp of radiance 2 lights the floor as an opaque lamp of
    // radiance 1 does: E/π = 1 · F. Light sampling picks points over the whole
    // square, BSDF rays find only its covered half; if light sampling did not
    // weigh its points by coverage, the two would disagree and their MIS sum
    // would read between 1× and 2× (1.68× when tried). The unbiased mode at
    // points, direct light only, 1024 paths: the texels spread by σ = 2.5 %
    // (worst 6.8 %), so the mean of the 361 holds to 1 % (measured 1.0004)
    // and every texel to 12 % (about 5σ).
    let dir = tempfile::tempdir().unwrap();
    let lamp = material("lamp", [2.0; 3], 1.0, Some(checker()), Some(("MASK", None)));
    let s = floor_under(lamp);
    let path = write_scene(&s, dir.path(), "lamp.gltf");
    let bake = bake_ok(
        &path,
        &dir.path().join("out"),
        &at_points(&["--resolution", "64", "--samples", "1024", "--bounces", "0"]),
    );
    let (mean, worst) = floor_ratios(&s, &bake, |p| view_factor(p.x, p.z, A, H));
    assert!((mean - 1.0).abs() < 0.01, "floor mean {mean:.4}× the answer");
    assert!(worst < 0.12, "a texel off by {worst:.4}");
}

#[test]
fn a_fully_cut_out_occluder_changes_no_ray() {
    // A MASK square whose texture's alpha is 0 everywhere is never hit: every
    // ray's answer is what it is with the square out of the tracer (a
    // non-caster), so the floor's texels are the same bit for bit. The test
    // runs at every hit (the material is textured), unlike an untextured
    // alpha under the cutoff, which leaves the tracer at once.
    let dir = tempfile::tempdir().unwrap();
    let clear = material(
        "clear",
        [0.0; 3],
        1.0,
        Some(alpha_png(8, 8, |_, _| 0)),
        Some(("MASK", None)),
    );
    let cut = floor_under(clear.clone());
    let mut absent = floor_under(material("black", [0.0; 3], 1.0, None, None));
    absent.nodes[1].extras = Some(serde_json::json!({"kiln": {"cast_shadows": false}}));
    let args = unbiased(&["--resolution", "64", "--samples", "64", "--sky", "1,1,1"]);
    let a = bake_ok(
        &write_scene(&cut, dir.path(), "cut.gltf"),
        &dir.path().join("cut"),
        &args,
    );
    let b = bake_ok(
        &write_scene(&absent, dir.path(), "absent.gltf"),
        &dir.path().join("absent"),
        &args,
    );
    let pts = sample_points(&cut, 0, Mat4::IDENTITY, [1.0, 1.0, 0.0, 0.0], 64);
    let floor: Vec<usize> = (0..pts.len()).filter(|&i| pts[i].is_some()).collect();
    assert!(floor.len() > 200);
    for &i in &floor {
        assert_eq!(
            a.atlases[0].texels[i], b.atlases[0].texels[i],
            "floor texel {i}: cut-out square against no square"
        );
    }
    // And the sky reaches it unblocked: E/π = 1 (the floor sees nothing else).
    let mean = floor.iter().map(|&i| a.atlases[0].texels[i][0] as f64).sum::<f64>() / floor.len() as f64;
    assert!((mean - 1.0).abs() < 1e-4, "floor mean {mean}");
}

#[test]
fn alpha_modes_are_read_from_gltf_and_mtl_and_carried_into_the_output() {
    // glTF: alphaMode and alphaCutoff as written (the cutoff defaults to 0.5).
    let dir = tempfile::tempdir().unwrap();
    let mut s = floor_under(material(
        "mask",
        [0.0; 3],
        1.0,
        Some(checker()),
        Some(("MASK", Some(0.3))),
    ));
    s.materials
        .push(material("blend", [0.0; 3], 0.6, None, Some(("BLEND", None))));
    s.materials
        .push(material("mask-default", [0.0; 3], 1.0, None, Some(("MASK", None))));
    let scene = kiln_scene::load(&write_scene(&s, dir.path(), "modes.gltf")).unwrap();
    let mode = |name: &str| scene.materials.iter().find(|m| m.name == name).unwrap().alpha_mode;
    assert_eq!(mode("floor"), kiln_scene::AlphaMode::Opaque);
    assert_eq!(mode("mask"), kiln_scene::AlphaMode::Mask { cutoff: 0.3 });
    assert_eq!(mode("blend"), kiln_scene::AlphaMode::Blend);
    assert_eq!(mode("mask-default"), kiln_scene::AlphaMode::Mask { cutoff: 0.5 });
    // MTL: a dissolve d below 1 is BLEND with alpha d; d 1 is opaque; a
    // dissolve map that cannot be read leaves d alone, and says so.
    std::fs::write(
        dir.path().join("quad.mtl"),
        "newmtl veil\nKd 1 1 1\nd 0.25\nmap_d mask.png\nnewmtl solid\nKd 1 1 1\nd 1\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("quad.obj"),
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nvn 0 1 0\n\
         usemtl veil\nf 1//1 2//1 3//1\nusemtl solid\nf 1//1 3//1 4//1\n",
    )
    .unwrap();
    let obj = dir.path().join("quad.obj");
    let before = kiln_scene::load(&obj).unwrap();
    let veil = before.materials.iter().find(|m| m.name == "veil").unwrap();
    assert_eq!(
        (veil.alpha_mode, veil.base_color.w),
        (kiln_scene::AlphaMode::Blend, 0.25)
    );
    let solid = before.materials.iter().find(|m| m.name == "solid").unwrap();
    assert_eq!(
        (solid.alpha_mode, solid.base_color.w),
        (kiln_scene::AlphaMode::Opaque, 1.0)
    );
    assert!(
        before
            .warnings
            .iter()
            .any(|w| w.contains("map_d") && w.contains("mask.png") && w.ends_with("using d alone")),
        "{:?}",
        before.warnings
    );
    // `kiln unwrap` writes the OBJ afresh as glTF: BLEND and alpha 0.25 there.
    let out = dir.path().join("out.gltf");
    let (_, after) = unwrapped(&obj, &out);
    let veil = after.materials.iter().find(|m| m.name == "veil").unwrap();
    assert_eq!(
        (veil.alpha_mode, veil.base_color.w),
        (kiln_scene::AlphaMode::Blend, 0.25)
    );
}

/// A grey PNG of `w` × `h` texels, `v(x, y)` each.
fn grey_png(w: u32, h: u32, v: impl Fn(u32, u32) -> u8) -> Vec<u8> {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([v(x, y)]));
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
    bytes.into_inner()
}

#[test]
fn mtl_dissolve_maps_become_the_base_colour_alpha_and_cut_out_or_pass_light() {
    // An MTL's `map_d` is its opacity: it becomes the base colour texture's
    // alpha (at the larger map's size, the other bilinear; 8-bit), and a cut-out
    // map makes the material MASK at 0.5, any other BLEND (docs/CONVENTIONS.md,
    // "Alpha").
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // An 8 × 8 grey mask, 0 on its left half and 1 on its right; a 16 × 16
    // colour map; a flat mid-grey translucency map; an RGBA image, white,
    // whose alpha is the mask's.
    std::fs::write(d.join("mask.png"), grey_png(8, 8, |x, _| if x < 4 { 0 } else { 255 })).unwrap();
    let wood = image::RgbaImage::from_fn(16, 16, |x, y| image::Rgba([(x * 16) as u8, (y * 16) as u8, 80, 255]));
    wood.save(d.join("wood.png")).unwrap();
    std::fs::write(d.join("glass.png"), grey_png(4, 4, |_, _| 128)).unwrap();
    let rgba_white = image::RgbaImage::from_fn(8, 8, |x, _| image::Rgba([255, 255, 255, if x < 4 { 0 } else { 255 }]));
    rgba_white.save(d.join("rgba.png")).unwrap();
    std::fs::write(
        d.join("leaf.mtl"),
        "newmtl leaf\nKd 1 1 1\nmap_Kd wood.png\nmap_d mask.png\n\
         newmtl veil\nKd 1 1 1\nd 0.5\nmap_d mask.png\n\
         newmtl glass\nKd 1 1 1\nmap_d glass.png\n\
         newmtl matte\nKd 1 1 1\nmap_d rgba.png\n\
         newmtl luma\nKd 1 1 1\nmap_d -imfchan l rgba.png\n",
    )
    .unwrap();
    let mut obj = String::from("mtllib leaf.mtl\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 1 0\n");
    for (i, m) in ["leaf", "veil", "glass", "matte", "luma"].iter().enumerate() {
        let x = i as f32 * 2.0;
        obj += &format!("v {x} 0 0\nv {} 0 0\nv {} 0 -1\nusemtl {m}\n", x + 1.0, x + 1.0);
        let k = 3 * i + 1;
        obj += &format!("f {k}/1/1 {}/2/1 {}/3/1\n", k + 1, k + 2);
    }
    std::fs::write(d.join("leaf.obj"), obj).unwrap();
    let scene = kiln_scene::load(&d.join("leaf.obj")).unwrap();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let mat = |name: &str| scene.materials.iter().find(|m| m.name == name).unwrap();
    let tex = |name: &str| &scene.textures[mat(name).base_color_texture.unwrap().texture];
    use kiln_scene::AlphaMode::{Blend, Mask};
    assert_eq!(mat("leaf").alpha_mode, Mask { cutoff: 0.5 });
    // d below 1 makes even a cut-out translucent: BLEND, alpha d × map.
    assert_eq!((mat("veil").alpha_mode, mat("veil").base_color.w), (Blend, 0.5));
    assert_eq!(mat("glass").alpha_mode, Blend);
    assert_eq!(mat("matte").alpha_mode, Mask { cutoff: 0.5 });
    assert_eq!(mat("luma").alpha_mode, Mask { cutoff: 0.5 });
    // The leaf: the colour map's size and texels, the mask bilinear at its
    // texel centres (x/2 − 0.25 in mask texels, repeating: 0 up to x = 6,
    // then 0.25, 0.75, 1, and the wrap's 0.75 and 0.25 at the two ends).
    let leaf = tex("leaf");
    assert_eq!((leaf.width, leaf.height), (16, 16));
    for y in 0..16 {
        for x in 0..16 {
            let t = leaf.texel((y * 16 + x) as usize);
            let want = kiln_scene::texture::srgb_to_linear((x * 16) as f32 / 255.0);
            assert!((t.x - want).abs() < 1e-6, "({x}, {y}): {t}");
            let a = match x {
                0 | 7 => 0.25,
                1..=6 => 0.0,
                8 | 15 => 0.75,
                _ => 1.0,
            };
            // Held in 8 bits, as the written glTF's image.
            let a = (a * 255.0f32).round() / 255.0;
            assert!((t.w - a).abs() < 1e-6, "({x}, {y}): alpha {} against {a}", t.w);
        }
    }
    // Without a colour map: white at the mask's own texels, exactly.
    let veil = tex("veil");
    assert_eq!((veil.width, veil.height), (8, 8));
    assert!(
        veil.texels()
            .enumerate()
            .all(|(i, t)| t.truncate() == Vec3::ONE && t.w == if i % 8 < 4 { 0.0 } else { 1.0 })
    );
    assert!(tex("glass").texels().all(|t| t.w == 128.0 / 255.0));
    // An image with an alpha channel gives its alpha; `-imfchan l` its
    // luminance, white here.
    assert!(
        tex("matte")
            .texels()
            .enumerate()
            .all(|(i, t)| t.w == if i % 8 < 4 { 0.0 } else { 1.0 })
    );
    assert!(tex("luma").texels().all(|t| t.w == 1.0));
    // The maps once part of an alpha are not kept on their own.
    let used: std::collections::BTreeSet<usize> = scene
        .materials
        .iter()
        .filter_map(|m| m.base_color_texture.map(|t| t.texture))
        .collect();
    assert_eq!(used.len(), scene.textures.len());
    // The dissolve maps are inputs: a change to them re-bakes.
    assert!(scene.files.iter().any(|f| f.path.ends_with("mask.png")));
    // `kiln unwrap` writes them as glTF: MASK at 0.5 and BLEND, and the
    // alpha in the base colour image: the same 8-bit texels, so the OBJ and
    // the glTF written of it bake the same.
    let out = d.join("out.gltf");
    let (_, after) = unwrapped(&d.join("leaf.obj"), &out);
    let m = after.materials.iter().find(|m| m.name == "leaf").unwrap();
    assert_eq!(m.alpha_mode, Mask { cutoff: 0.5 });
    let t = &after.textures[m.base_color_texture.unwrap().texture];
    assert!(t.texels().eq(leaf.texels()), "the written image's texels");
    let g = after.materials.iter().find(|m| m.name == "glass").unwrap();
    assert_eq!(g.alpha_mode, Blend);
}
