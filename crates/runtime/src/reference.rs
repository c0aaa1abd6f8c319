//! The CPU definition of what the GPU pass draws, for image tests: one primary
//! ray per pixel centre, exact (perspective-correct) barycentrics at the hit, and
//! the same shading — base colour (level 0, bilinear, the texture's 8-bit values)
//! × (bilinear light map, evaluated with the MikkTSpace-mapped normal where it is
//! directional, or the light probes without a light map, + realtime light with
//! the same normal × its visibility) +
//! emission (factor × texture). The visibility is what a shadow map
//! approximates: a ray from the hit towards the light, against every caster
//! (exact, no bias, no filter), and with a shadow-mask channel min(mask, ray).
//! glTF MASK hits below the cutoff are skipped; BLEND hits in front of the
//! nearest opaque one are composited over it, far to near, by their alpha.
//! Brute force over triangles: meant for small test scenes.

use crate::camera::Camera;
use crate::gpu::FrameParams;
use crate::mips::{self, Role};
use crate::scene::{ImageData, MaterialData, SceneData};
use crate::shadow::Casters;
use glam::{DVec3, Vec2, Vec3, Vec4};

/// Texels as the GPU sees them: 8-bit, decoded (sRGB for colour).
struct Texture {
    width: u32,
    height: u32,
    texels: Vec<Vec4>,
}

impl Texture {
    fn new(img: &ImageData, role: Role) -> Texture {
        let texels = mips::level0(img, role)
            .chunks_exact(4)
            .map(|p| {
                let f = |v: u8| v as f32 / 255.0;
                let rgb = |v: u8| match role {
                    Role::Color => kiln_scene::texture::srgb8_to_linear(v),
                    Role::Normal | Role::Data => f(v),
                };
                Vec4::new(rgb(p[0]), rgb(p[1]), rgb(p[2]), f(p[3]))
            })
            .collect();
        Texture {
            width: img.width,
            height: img.height,
            texels,
        }
    }

    /// Bilinear at `uv` with repeat addressing, texel centres at half-integers.
    fn sample(&self, uv: Vec2) -> Vec4 {
        let (w, h) = (self.width as i64, self.height as i64);
        let (x, y) = (uv.x * w as f32 - 0.5, uv.y * h as f32 - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |i: i64, j: i64| self.texels[(j.rem_euclid(h) * w + i.rem_euclid(w)) as usize];
        let (i, j) = (x0 as i64, y0 as i64);
        (at(i, j) * (1.0 - fx) + at(i + 1, j) * fx) * (1.0 - fy)
            + (at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx) * fy
    }
}

/// A world-space triangle with its (instance, mesh) and vertex indices.
struct Tri {
    p: [DVec3; 3],
    inst: usize,
    mesh: usize,
    idx: [usize; 3],
}

/// The closest hit along a ray: distance, barycentrics (b1, b2), triangle, front face.
type Hit<'a> = (f64, f64, f64, &'a Tri, bool);

/// What a shaded pixel reads: the decoded textures, per image and role, and
/// the reflection probe of each instance.
struct Textures {
    colour: Vec<Option<Texture>>,
    normal: Vec<Option<Texture>>,
    data: Vec<Option<Texture>>,
    reflection: Vec<Option<usize>>,
}

/// Render `scene` as the GPU pass would, linear RGBA, top row first; alpha 0 where
/// no surface is hit (the GPU clears to black there). Every instance casts.
pub fn render(scene: &SceneData, frame: &FrameParams, width: u32, height: u32) -> Vec<[f32; 4]> {
    render_with(scene, frame, width, height, Casters::All)
}

/// [`render`] with the realtime light's shadows cast by `casters` only.
pub fn render_with(scene: &SceneData, frame: &FrameParams, width: u32, height: u32, casters: Casters) -> Vec<[f32; 4]> {
    let textures = Textures {
        colour: scene
            .images
            .iter()
            .map(|i| Some(Texture::new(i, Role::Color)))
            .collect(),
        normal: scene
            .images
            .iter()
            .map(|i| Some(Texture::new(i, Role::Normal)))
            .collect(),
        data: scene.images.iter().map(|i| Some(Texture::new(i, Role::Data))).collect(),
        // The probe nearest each instance's bounds' centre, as the GPU pass picks it.
        reflection: (0..scene.instances.len())
            .map(|i| scene.reflections.as_ref()?.nearest(scene.instance_centre(i)))
            .collect(),
    };
    let tris = world_triangles(scene);
    let shadow_tris: Vec<&Tri> = tris
        .iter()
        .filter(|t| casters == Casters::All || scene.instances[t.inst].lightmap.is_none())
        .collect();
    let cam: &Camera = &frame.camera;
    let mut out = vec![[0.0f32; 4]; (width * height) as usize];
    // What the pass keeps: MASK's cut-out parts are discarded; BLEND surfaces
    // are composited over the rest, and cast shadows whole.
    let kept = |h: &Hit| !cut_out(scene, &textures, h);
    let blend = |t: &Tri| material_of(scene, t, &MaterialData::default()).blend;
    let eye = cam.position.as_dvec3();
    for y in 0..height {
        for x in 0..width {
            let d = cam.ray(x as f32 + 0.5, y as f32 + 0.5, width, height).as_dvec3();
            let in_range =
                |h: &Hit| (cam.near as f64..=cam.far as f64).contains(&(h.0 * d.dot(cam.forward.as_dvec3())));
            let shaded = |hit: Hit| {
                let p = eye + d * hit.0;
                shade(scene, frame, &textures, hit, &|l, r| {
                    visible(&shadow_tris, hit.3, p, l, r, kept)
                })
            };
            let opaque = closest_hit(tris.iter(), eye, d, |h| kept(h) && !blend(h.3)).filter(in_range);
            let mut px = [0.0f32; 4];
            if let Some(hit) = opaque
                && let Some(c) = shaded(hit)
            {
                px = [c.x, c.y, c.z, 1.0];
            }
            // BLEND hits in front of it, far to near (the pass sorts whole
            // draws; the two agree where draws do not interleave in depth).
            let mut layers: Vec<Hit> = tris
                .iter()
                .filter(|t| blend(t))
                .filter_map(|t| intersect(t, eye, d))
                .filter(|h| in_range(h) && opaque.is_none_or(|o| h.0 < o.0))
                .collect();
            layers.sort_by(|a, b| b.0.total_cmp(&a.0));
            for hit in layers {
                if let Some(c) = shaded(hit) {
                    let a = alpha(scene, &textures, &hit).clamp(0.0, 1.0);
                    for k in 0..3 {
                        px[k] = c[k] * a + px[k] * (1.0 - a);
                    }
                    px[3] = a + px[3] * (1.0 - a);
                }
            }
            out[(y * width + x) as usize] = px;
        }
    }
    out
}

fn world_triangles(scene: &SceneData) -> Vec<Tri> {
    let mut tris = Vec::new();
    for (ii, inst) in scene.instances.iter().enumerate() {
        for &mi in &inst.meshes {
            let m = &scene.meshes[mi];
            for t in m.indices.chunks_exact(3) {
                let idx = [t[0] as usize, t[1] as usize, t[2] as usize];
                tris.push(Tri {
                    p: idx.map(|i| inst.world.transform_point3(m.positions[i]).as_dvec3()),
                    inst: ii,
                    mesh: mi,
                    idx,
                });
            }
        }
    }
    tris
}

/// Whether the point `p` on triangle `on` sees a light in direction `to_light`
/// at distance `r` (infinite for a distant light) past every triangle of
/// `casters` where `kept` says it is there: a ray from `p`, lifted off its
/// triangle's plane towards the light by a relative 1e-6 (rounding, not a bias).
fn visible<'a>(
    casters: &[&'a Tri],
    on: &Tri,
    p: DVec3,
    to_light: DVec3,
    r: f64,
    kept: impl Fn(&Hit<'a>) -> bool,
) -> bool {
    let mut ng = (on.p[1] - on.p[0]).cross(on.p[2] - on.p[0]).normalize_or_zero();
    if ng.dot(to_light) < 0.0 {
        ng = -ng;
    }
    let o = p + ng * (1e-6 * (1.0 + p.abs().max_element()));
    // A MASK caster's cut-out parts cast nothing, as in the caster pass.
    closest_hit(casters.iter().copied(), o, to_light, kept).is_none_or(|h| h.0 >= r)
}

/// The material of triangle `t`'s mesh (the default where it has none).
fn material_of<'a>(scene: &'a SceneData, t: &Tri, default: &'a MaterialData) -> &'a MaterialData {
    scene.meshes[t.mesh]
        .material
        .and_then(|i| scene.materials.get(i))
        .unwrap_or(default)
}

/// TEXCOORD_0 at barycentrics (`b1`, `b2`) of triangle `t`.
fn uv0_at(scene: &SceneData, t: &Tri, b1: f64, b2: f64) -> Vec2 {
    let m = &scene.meshes[t.mesh];
    let w = [(1.0 - b1 - b2) as f32, b1 as f32, b2 as f32];
    t.idx.iter().zip(w).map(|(&i, w)| m.uv0[i] * w).sum::<Vec2>()
}

/// The hit's alpha: the base colour's, factor × texture.
fn alpha(scene: &SceneData, tex: &Textures, &(_, b1, b2, t, _): &Hit) -> f32 {
    let default = MaterialData::default();
    let mat = material_of(scene, t, &default);
    let texture = mat
        .base_color_texture
        .and_then(|i| tex.colour.get(i))
        .and_then(Option::as_ref);
    mat.base_color.w * texture.map_or(1.0, |x| x.sample(uv0_at(scene, t, b1, b2)).w)
}

/// Whether the pass discards the hit: a MASK material whose alpha there is
/// below its cutoff.
fn cut_out(scene: &SceneData, tex: &Textures, h: &Hit) -> bool {
    let default = MaterialData::default();
    material_of(scene, h.3, &default)
        .alpha_cutoff
        .is_some_and(|cutoff| alpha(scene, tex, h) < cutoff.max(0.0))
}

/// The ray's hit on triangle `t` (Möller–Trumbore in f64), either face.
fn intersect(t: &Tri, o: DVec3, d: DVec3) -> Option<Hit<'_>> {
    let (e1, e2) = (t.p[1] - t.p[0], t.p[2] - t.p[0]);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det.abs() < 1e-14 {
        return None;
    }
    let tv = o - t.p[0];
    let u = tv.dot(pv) / det;
    let qv = tv.cross(e1);
    let v = d.dot(qv) / det;
    let dist = e2.dot(qv) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && dist > 0.0).then_some((dist, u, v, t, det > 0.0))
}

/// Closest hit ([`intersect`]) among those `keep` accepts.
fn closest_hit<'a>(
    tris: impl Iterator<Item = &'a Tri>,
    o: DVec3,
    d: DVec3,
    keep: impl Fn(&Hit<'a>) -> bool,
) -> Option<Hit<'a>> {
    let mut best: Option<Hit> = None;
    for t in tris {
        if let Some(hit) = intersect(t, o, d)
            && best.is_none_or(|b| hit.0 < b.0)
            && keep(&hit)
        {
            best = Some(hit);
        }
    }
    best
}

/// `base_color × (lightmap + realtime light × visibility) + emission`, times
/// exposure, at a hit (None for the back of a single-sided material); `sees`
/// tells whether the hit sees a light in a direction.
fn shade(
    scene: &SceneData,
    frame: &FrameParams,
    tex: &Textures,
    (_, b1, b2, t, front): Hit,
    sees: &dyn Fn(DVec3, f64) -> bool,
) -> Option<Vec3> {
    let default_material = MaterialData::default();
    let inst = &scene.instances[t.inst];
    let m = &scene.meshes[t.mesh];
    let mat = material_of(scene, t, &default_material);
    // A mirroring node (det < 0) reverses the winding: its front faces are the
    // world-space back faces (glTF 2.0 §3.7.2.1).
    let mirror = glam::Mat3::from_mat4(inst.world).determinant() < 0.0;
    let front = front != mirror;
    if !front && !mat.double_sided {
        return None;
    }
    let w = [(1.0 - b1 - b2) as f32, b1 as f32, b2 as f32];
    let lerp2 = |a: &[Vec2]| t.idx.iter().zip(w).map(|(&i, w)| a[i] * w).sum::<Vec2>();
    let lerp3 = |a: &[Vec3]| t.idx.iter().zip(w).map(|(&i, w)| a[i] * w).sum::<Vec3>();
    let (uv0, uv1) = (uv0_at(scene, t, b1, b2), lerp2(&m.uv1));
    let nm = glam::Mat3::from_mat4(inst.world).inverse().transpose();
    let side = if front { 1.0 } else { -1.0 };
    let mut n = nm * lerp3(&m.normals) * side;
    // The surface's normal before normal mapping (directional light maps read both).
    let n_surface = n.normalize();
    if let Some(nt) = mat
        .normal_texture
        .and_then(|i| tex.normal.get(i))
        .and_then(Option::as_ref)
    {
        let tan = t.idx.iter().zip(w).map(|(&i, w)| m.tangents[i] * w).sum::<Vec4>();
        let tv = glam::Mat3::from_mat4(inst.world) * tan.truncate() * side;
        // b = w·sign(det M)·cross(n, t): cross(Mn, Mt) = det(M)·M(n × t) flips
        // under a reflection, so the sign restores M·b.
        let bv = tan.w * if mirror { -1.0 } else { 1.0 } * n.cross(tv);
        let s = nt.sample(uv0).truncate() * 2.0 - 1.0;
        let s = Vec3::new(s.x * mat.normal_scale, s.y * mat.normal_scale, s.z);
        n = s.x * tv + s.y * bv + s.z * n;
    }
    let n = n.normalize();
    let colour = |i: Option<usize>| i.and_then(|i| tex.colour.get(i)).and_then(Option::as_ref);
    let base = mat.base_color * colour(mat.base_color_texture).map_or(Vec4::ONE, |t| t.sample(uv0));
    let p = t.p[0] * (1.0 - b1 - b2) + t.p[1] * b1 + t.p[2] * b2;
    let mut light = Vec3::ZERO;
    // An instance without a light map is lit by the probes, if any.
    if let (None, Some(probes)) = (inst.lightmap, &scene.probes) {
        light = probes.irradiance(p.as_vec3(), n);
    }
    if let Some(l) = inst.lightmap.filter(|l| l.atlas < scene.lightmaps.len()) {
        let so = l.scale_offset;
        let lm = &scene.lightmaps[l.atlas];
        let (u, v) = (uv1.x * so[0] + so[2], uv1.y * so[1] + so[3]);
        let s = lm.sample_bilinear(u, v);
        let l0 = [s[0], s[1], s[2]];
        light = Vec3::from_array(match lm.sample_l1(u, v, l0).filter(|_| frame.directional) {
            Some(l1) => crate::shade_directional(l0, l1, n_surface, n),
            None => l0,
        });
    }
    let mask = |k: Option<u8>| match (k, inst.lightmap.filter(|l| l.atlas < scene.lightmaps.len())) {
        (Some(k), Some(l)) => {
            let so = l.scale_offset;
            scene.lightmaps[l.atlas].sample_shadowmask(uv1.x * so[0] + so[2], uv1.y * so[1] + so[3], k as usize)
        }
        _ => 1.0,
    };
    if let Some(dl) = frame.light {
        let to_light = -dl.direction.normalize_or(Vec3::NEG_Y);
        let cos = n.dot(to_light).max(0.0);
        let mut shadow: f32 = if dl.shadows && cos > 0.0 && !sees(to_light.as_dvec3(), f64::INFINITY) {
            0.0
        } else {
            1.0
        };
        shadow = shadow.min(mask(dl.shadowmask));
        light += dl.illuminance * cos * shadow * std::f32::consts::FRAC_1_PI;
    }
    for pl in frame.punctual.iter().take(crate::gpu::MAX_PUNCTUAL) {
        light += punctual(pl, p, n, sees, mask(pl.shadowmask));
    }
    let emission = mat.emissive * colour(mat.emissive_texture).map_or(Vec3::ONE, |t| t.sample(uv0).truncate());
    let mut c = base.truncate() * light + emission;
    if let (Some(r), Some(k)) = (&scene.reflections, tex.reflection[t.inst]) {
        let mr = mat
            .metallic_roughness_texture
            .and_then(|i| tex.data.get(i))
            .and_then(Option::as_ref)
            .map_or(Vec4::ONE, |t| t.sample(uv0));
        let (spec, diffuse) = specular(r, k, mat, mr, (p.as_vec3(), n, frame.camera.position), base.truncate());
        c = diffuse * light + emission + spec;
    }
    Some(c * frame.exposure)
}

/// Specular light from reflection probe `k` at `p` with mapped normal `n` seen
/// from `eye`, as the GPU pass: metallic and roughness = factors × the
/// texture's B and G (`mr`); and the diffuse colour base × (1 − metallic).
fn specular(
    r: &crate::scene::ReflectionData,
    k: usize,
    mat: &MaterialData,
    mr: Vec4,
    (p, n, eye): (Vec3, Vec3, Vec3),
    base: Vec3,
) -> (Vec3, Vec3) {
    let metallic = (mat.metallic * mr.z).clamp(0.0, 1.0);
    let roughness = (mat.roughness * mr.y).clamp(0.0, 1.0);
    let v = (eye - p).normalize();
    let refl = -v + 2.0 * n.dot(v) * n;
    let pre = r.sample(k, r.lookup_direction(k, p, refl), roughness);
    kiln_scene::reflection::shade_specular(base, metallic, roughness, n.dot(v), pre)
}

/// E/π of point or spot light `pl` at `p` (mapped normal `n`): I·cos/r² ×
/// range window × cone falloff × visibility (`sees`, spots with shadows) ×
/// min with the shadow mask's value `mask`.
fn punctual(pl: &crate::gpu::PunctualLight, p: DVec3, n: Vec3, sees: &dyn Fn(DVec3, f64) -> bool, mask: f32) -> Vec3 {
    let to = pl.position.as_dvec3() - p;
    let r = to.length();
    let wi = (to / r).as_vec3();
    let cos = n.dot(wi);
    if cos.is_nan() || cos <= 0.0 {
        return Vec3::ZERO;
    }
    let mut k = 1.0 / (r * r) as f32;
    if let Some(range) = pl.range {
        k *= (1.0 - (r as f32 / range).powi(4)).clamp(0.0, 1.0);
    }
    if let Some((inner, outer)) = pl.cone {
        let s = 1.0 / (inner.cos() - outer.cos()).max(0.001);
        let a = (pl.direction.normalize_or(Vec3::NEG_Z).dot(-wi) * s - outer.cos() * s).clamp(0.0, 1.0);
        k *= a * a;
    }
    let lit = !(pl.shadows && pl.cone.is_some()) || sees(wi.as_dvec3(), r);
    let shadow = if lit { 1.0f32 } else { 0.0 }.min(mask);
    pl.intensity * (k * cos * shadow * std::f32::consts::FRAC_1_PI)
}
