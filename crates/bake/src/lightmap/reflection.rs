//! Reflection probes (`--reflection-probe`, and nodes with
//! `extras.kiln.probe = "reflection"`): a cube map of the light arriving at a
//! point, prefiltered for GGX roughness, for the specular light of what the
//! light maps cannot hold (docs/CONVENTIONS.md, "Reflection probes"; the
//! schema is [`kiln_scene::reflection`]).
//!
//! Steps, per probe (texels in parallel, each on its own: bit-identical on
//! any thread count):
//! Cube-map texels hold the world direction (x, y, −z) of their own
//! ([`kiln_scene::cube::world_to_cube`]: KTX2's left-handed cube space).
//!
//! 1. Capture, level 0: per face texel `samples` directions spread over the
//!    texel's square (the sampler's Sobol points: a box-filtered texel, as the
//!    lecture asks of any texture), each traced by `Context::seen`: the sky, or
//!    the hit's emission plus albedo × the finished light map's E/π there
//!    (bilinear in the atlas, as the runtime reads it) plus the mixed lights'
//!    direct light; surfaces without light-map texels (lamps, instances left
//!    out of the bake) are path traced from the hit.
//! 2. Prefilter, levels 1…L−1 (perceptual roughness r = m/(L − 1), α = r²):
//!    L_m(n) = Σ L(l) D(h) (n·l) Ω(l) / Σ D(h) (n·l) Ω(l) with n = v = R and
//!    h = (n + l)/|n + l| (Karis 2013's split-sum assumption), a sum over the
//!    texels of solid-angle-weighted, box-downsampled copies of level 0: the
//!    lobe's core (tan θ_h ≤ 3α: `CORE`, 90 % of it) from the copy whose texels
//!    are about α/1.5 across (`TEXELS_PER_ALPHA`), its tail out to 14α (`TAIL`)
//!    (99.5 %) from one 4× coarser. Deterministic, no sampling noise; within
//!    0.3 % of the full-resolution sum on a sky of hard-edged octants.
//! 3. SH L2 of level 0, exact per texel solid angle, for diffuse light.

use super::integrate::Context;
use crate::BakeError;
use crate::texel::geometry::Frame;
use crate::texel::raster::AtlasRaster;
use crate::trace::sample::TexelSampler;
use glam::{Vec2, Vec3};
use kiln_scene::cube::{self, FACES};
use kiln_scene::probes::{SH_COEFFS, sh_basis};
use kiln_scene::reflection::{self as schema, MAX_REFLECTION_PROBES, MAX_REFLECTION_SIZE};
use rayon::prelude::*;

/// Most rays per level-0 texel.
pub const MAX_REFLECTION_SAMPLES: u32 = 1024;
/// A texel of the source of a lobe's core spans at most α/this (radians,
/// about). Measured on the octant sky against a full-resolution sum
/// (`prefiltered_levels_match_a_brute_force_integral`, 256² faces, 2 threads):
/// 0.75 → worst error 0.65 %, 0.66 s; 1.5 → 0.27 %, 1.6 s; 3 → 0.30 %, 5.5 s
/// (the tail's coarse source then dominates the error).
const TEXELS_PER_ALPHA: f32 = 1.5;
/// The prefilter's cone: tan θ_h ≤ TAIL·α holds TAIL²/(1 + TAIL²) of GGX's
/// projected microfacet area (99.5 % at 14).
const TAIL: f32 = 14.0;
/// Smallest face side a prefilter source has (where level 0 is that large).
const MIN_SOURCE: usize = 32;
/// The lobe's core, summed at full resolution: tan θ_h ≤ CORE·α, 90 % of it.
const CORE: f32 = 3.0;
/// Sampler "atlas" of probe p: apart from the light maps' and light probes'.
const REFLECTION_ATLAS: u32 = 0x0001_0000;
const DIRECTION_PAIR: u32 = 0x0c0b_e000;

/// A probe asked for by `--reflection-probe X,Y,Z[,SIZE][@MINX,MINY,MINZ,MAXX,MAXY,MAXZ]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReflectionProbeSpec {
    pub position: [f32; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<u32>,
    /// The world box [min, max] its reflections are parallax-corrected against.
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub parallax_box: Option<[[f32; 3]; 2]>,
}

/// How reflection probes are baked (`--reflection-probe`, `--reflection-size`,
/// `--reflection-samples`); the scene's probe nodes are baked with these too.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReflectionSettings {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub probes: Vec<ReflectionProbeSpec>,
    /// Face size of probes that name none.
    pub size: u32,
    /// Rays per level-0 texel.
    pub samples: u32,
}

impl Default for ReflectionSettings {
    fn default() -> Self {
        ReflectionSettings {
            probes: Vec::new(),
            size: 128,
            samples: 4,
        }
    }
}

fn check_size(size: u32) -> Result<(), BakeError> {
    if size == 0 || size > MAX_REFLECTION_SIZE {
        return Err(BakeError::setting(
            "reflection_size",
            format!("must be 1..={MAX_REFLECTION_SIZE}, got {size}"),
        ));
    }
    Ok(())
}

impl ReflectionSettings {
    pub fn validate(&self) -> Result<(), BakeError> {
        check_size(self.size)?;
        if self.samples == 0 || self.samples > MAX_REFLECTION_SAMPLES {
            return Err(BakeError::setting(
                "reflection_samples",
                format!("must be 1..={MAX_REFLECTION_SAMPLES}, got {}", self.samples),
            ));
        }
        for p in &self.probes {
            if !p.position.iter().all(|v| v.is_finite()) {
                return Err(BakeError::setting(
                    "reflection_probe",
                    format!("position {:?} is not finite", p.position),
                ));
            }
            if let Some(s) = p.size {
                check_size(s)?;
            }
        }
        Ok(())
    }
}

/// A probe to bake: where, how big, its parallax box, its name.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    pub name: String,
    pub position: Vec3,
    pub size: u32,
    pub parallax_box: Option<[[f32; 3]; 2]>,
}

/// The probes of a bake: the scene's nodes', then the flags', each inside the
/// scene's bounds `(lo, hi)` (1 ‰ of the extent of slack), at most
/// [`MAX_REFLECTION_PROBES`].
pub fn probes(
    nodes: &[kiln_scene::ReflectionProbeNode],
    settings: &ReflectionSettings,
    (lo, hi): (Vec3, Vec3),
) -> Result<Vec<Probe>, BakeError> {
    let mut out: Vec<Probe> = nodes
        .iter()
        .map(|n| Probe {
            name: n.name.clone(),
            position: n.position.as_vec3(),
            size: n.size.unwrap_or(settings.size),
            parallax_box: n
                .parallax_box
                .map(|(a, b)| [a.as_vec3().to_array(), b.as_vec3().to_array()]),
        })
        .collect();
    out.extend(settings.probes.iter().enumerate().map(|(i, p)| Probe {
        name: format!("probe{i}"),
        position: Vec3::from_array(p.position),
        size: p.size.unwrap_or(settings.size),
        parallax_box: p.parallax_box,
    }));
    if out.len() > MAX_REFLECTION_PROBES {
        return Err(BakeError::setting(
            "reflection_probe",
            format!("{} reflection probes: at most {MAX_REFLECTION_PROBES}", out.len()),
        ));
    }
    let slack = Vec3::splat((hi - lo).max_element() * 1e-3);
    for p in &out {
        check_size(p.size)?;
        let inside = p.position.cmpge(lo - slack).all() && p.position.cmple(hi + slack).all();
        if !p.position.is_finite() || !inside {
            return Err(BakeError::setting(
                "reflection_probe",
                format!(
                    "'{}' at {} lies outside the scene's bounds {lo}..{hi}",
                    p.name, p.position
                ),
            ));
        }
        if let Some([a, b]) = p.parallax_box {
            let (a, b) = (Vec3::from_array(a), Vec3::from_array(b));
            let holds = p.position.cmpge(a).all() && p.position.cmple(b).all();
            if !(a.is_finite() && b.is_finite() && a.cmplt(b).all() && holds) {
                return Err(BakeError::setting(
                    "reflection_probe",
                    format!(
                        "'{}' at {}: its box {a}..{b} must be finite, not empty, and hold it",
                        p.name, p.position
                    ),
                ));
            }
        }
    }
    Ok(out)
}

/// The finished light maps, read where a reflection ray hits a light-mapped
/// triangle: bilinear at the hit's atlas uv, texel centres at half-integers,
/// clamped to the atlas (whose gutters the dilation filled), as the runtime's
/// sampler reads it.
pub struct LitAtlases<'a> {
    /// Per triangle: its atlas and texel-space vertex coordinates.
    tris: Vec<Option<(u32, [Vec2; 3])>>,
    atlases: Vec<(u32, u32, &'a [[f32; 4]])>,
}

impl<'a> LitAtlases<'a> {
    pub fn new(triangles: usize, rasters: &[AtlasRaster], atlases: &'a [super::Atlas]) -> LitAtlases<'a> {
        let mut tris = vec![None; triangles];
        for (a, r) in rasters.iter().enumerate() {
            for t in &r.triangles {
                tris[t.tri as usize] = Some((a as u32, t.tc));
            }
        }
        let atlases = atlases.iter().map(|a| (a.width, a.height, &a.rgba[..])).collect();
        LitAtlases { tris, atlases }
    }

    /// E/π at barycentrics (b1, b2) of triangle `tri`, if it has a light map.
    pub fn lookup(&self, tri: u32, b1: f32, b2: f32) -> Option<Vec3> {
        let (a, tc) = (*self.tris.get(tri as usize)?)?;
        let &(w, h, texels) = self.atlases.get(a as usize)?;
        let uv = tc[0] * (1.0 - b1 - b2) + tc[1] * b1 + tc[2] * b2 - Vec2::splat(0.5);
        let (x0, y0) = (uv.x.floor(), uv.y.floor());
        let (fx, fy) = (uv.x - x0, uv.y - y0);
        let at = |x: f32, y: f32| {
            let x = (x as i64).clamp(0, w as i64 - 1) as usize;
            let y = (y as i64).clamp(0, h as i64 - 1) as usize;
            let t = texels[y * w as usize + x];
            Vec3::new(t[0], t[1], t[2])
        };
        let top = at(x0, y0).lerp(at(x0 + 1.0, y0), fx);
        let bottom = at(x0, y0 + 1.0).lerp(at(x0 + 1.0, y0 + 1.0), fx);
        Some(top.lerp(bottom, fy))
    }
}

/// A bake's reflection probes: `reflections.json`, each probe's cube map with
/// its MIP chain, the rays they took (not in the light maps' `stats.rays`), and
/// the seconds spent capturing level 0 and prefiltering the rest.
#[derive(Debug, Clone)]
pub struct ReflectionBake {
    pub file: schema::ReflectionFile,
    pub cubes: Vec<kiln_scene::ktx::Image>,
    pub rays: u64,
    pub capture_s: f64,
    pub prefilter_s: f64,
}

/// Bake every probe (uri `reflection-<i>.ktx2`).
pub fn bake(ctx: &Context, lit: &LitAtlases, probes: &[Probe], samples: u32, frame: Frame) -> ReflectionBake {
    let mut entries = Vec::with_capacity(probes.len());
    let mut cubes = Vec::with_capacity(probes.len());
    let (mut rays, mut capture_s, mut prefilter_s) = (0, 0.0, 0.0);
    for (i, p) in probes.iter().enumerate() {
        let at = ((p.position.as_dvec3() - frame.center) / frame.scale).as_vec3();
        let t = std::time::Instant::now();
        let (base, r) = capture(ctx, lit, at, p.size as usize, samples, i as u32);
        capture_s += t.elapsed().as_secs_f64();
        rays += r;
        let t = std::time::Instant::now();
        let sh = project_sh(&base, p.size as usize);
        let levels = prefilter(base, p.size as usize);
        prefilter_s += t.elapsed().as_secs_f64();
        entries.push(schema::ReflectionProbe {
            name: p.name.clone(),
            position: p.position.to_array(),
            size: p.size,
            levels: levels.len() as u32,
            uri: format!("reflection-{i}.ktx2"),
            parallax_box: p.parallax_box,
            sh: sh.map(|c| c.to_array()),
            samples,
            diffuse: format!("reflection-{i}-diffuse.ktx2"),
        });
        cubes.push(kiln_scene::ktx::Image {
            width: p.size,
            height: p.size,
            depth: 1,
            faces: 6,
            levels,
        });
    }
    ReflectionBake {
        file: schema::ReflectionFile {
            format: schema::REFLECTION_FORMAT.into(),
            probes: entries,
        },
        cubes,
        rays,
        capture_s,
        prefilter_s,
    }
}

/// Level 0 of the probe at bake-frame point `at`: 6 faces of size² texels,
/// each the mean of `samples` rays over its square; and the rays traced.
fn capture(ctx: &Context, lit: &LitAtlases, at: Vec3, size: usize, samples: u32, probe: u32) -> (Vec<[f32; 4]>, u64) {
    let lookup = |tri: u32, b1: f32, b2: f32| lit.lookup(tri, b1, b2);
    let texels: Vec<(Vec3, u64)> = (0..FACES * size * size)
        .into_par_iter()
        .with_max_len(size)
        .map(|i| {
            let (face, x, y) = (i / (size * size), i % size, (i / size) % size);
            let sampler = TexelSampler::new(ctx.seed, REFLECTION_ATLAS + probe, i as u32, 0);
            let (mut sum, mut rays) = (Vec3::ZERO, 0);
            for s in 0..samples {
                let j = Vec2::from_array(sampler.get_2d(s, DIRECTION_PAIR));
                let st = (Vec2::new(x as f32, y as f32) + j) / size as f32;
                let world = cube::cube_to_world(cube::direction(face, st));
                let (l, r) = ctx.seen(at, world, &sampler, s, &lookup);
                rays += r;
                // A non-finite sample (never expected) would poison the whole chain.
                sum += if l.is_finite() { l } else { Vec3::ZERO };
            }
            (sum / samples as f32, rays)
        })
        .collect();
    let rays = texels.iter().map(|t| t.1).sum();
    (
        texels.into_iter().map(|(l, _)| l.extend(1.0).to_array()).collect(),
        rays,
    )
}

/// A picture of a level-0 cube map as a horizontal cross (4 × 3 faces: +Y
/// above, −X, +Z, +X, −Z across, −Y below), seamless as seen from inside;
/// the empty squares have alpha 0.
pub fn cross_picture(base: &[[f32; 4]], size: usize) -> (u32, u32, Vec<[f32; 4]>) {
    let (w, h) = (4 * size, 3 * size);
    let mut out = vec![[0.0f32; 4]; w * h];
    for (face, (cx, cy)) in [(2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (3, 1)].into_iter().enumerate() {
        for y in 0..size {
            for x in 0..size {
                out[(cy * size + y) * w + cx * size + x] = base[face * size * size + y * size + x];
            }
        }
    }
    (w as u32, h as u32, out)
}

/// SH L2 of the radiance in a level-0 cube map (c_k = Σ L Y_k Ω).
fn project_sh(base: &[[f32; 4]], size: usize) -> [Vec3; SH_COEFFS] {
    let mut sh = [Vec3::ZERO; SH_COEFFS];
    for (i, t) in base.iter().enumerate() {
        let (face, x, y) = (i / (size * size), i % size, (i / size) % size);
        let w = cube::texel_solid_angle(x, y, size);
        let l = Vec3::new(t[0], t[1], t[2]) * w;
        let world = cube::cube_to_world(cube::texel_direction(face, x, y, size));
        for (c, b) in sh.iter_mut().zip(sh_basis(world)) {
            *c += l * b;
        }
    }
    sh
}

/// A cube map level as the prefilter reads it: its texels tile by tile (8×8
/// texels of a face), each with its direction, solid angle and radiance, and
/// per tile its centre, angular radius and texel range.
struct Source {
    texels: Vec<(Vec3, f32, Vec3)>,
    tiles: Vec<(Vec3, f32, std::ops::Range<usize>)>,
}

impl Source {
    fn new(faces: &[[f32; 4]], size: usize) -> Source {
        let mut s = Source {
            texels: Vec::with_capacity(FACES * size * size),
            tiles: Vec::new(),
        };
        let tile = size.min(8);
        for face in 0..FACES {
            for ty in (0..size).step_by(tile) {
                for tx in (0..size).step_by(tile) {
                    let first = s.texels.len();
                    for y in ty..ty + tile {
                        for x in tx..tx + tile {
                            let t = faces[face * size * size + y * size + x];
                            s.texels.push((
                                cube::texel_direction(face, x, y, size),
                                cube::texel_solid_angle(x, y, size),
                                Vec3::new(t[0], t[1], t[2]),
                            ));
                        }
                    }
                    let members = &s.texels[first..];
                    let centre = members.iter().map(|t| t.0).sum::<Vec3>().normalize();
                    let radius = members
                        .iter()
                        .map(|t| centre.dot(t.0).clamp(-1.0, 1.0).acos())
                        .fold(0.0f32, f32::max);
                    // Texel corners lie up to a half diagonal beyond their centres.
                    let half = std::f32::consts::SQRT_2 / size as f32;
                    s.tiles.push((centre, radius + half, first..s.texels.len()));
                }
            }
        }
        s
    }

    /// The tiles that may hold texels at angles in [`inner`, `outer`) from
    /// some direction within `spread` of `centre`.
    fn candidates(&self, centre: Vec3, spread: f32, (inner, outer): (f32, f32)) -> Vec<u32> {
        (0..self.tiles.len() as u32)
            .filter(|&t| {
                let (c, radius, _) = &self.tiles[t as usize];
                let angle = centre.dot(*c).clamp(-1.0, 1.0).acos();
                angle <= outer + radius + spread && angle + radius + spread >= inner
            })
            .collect()
    }

    /// Add the GGX weights and weighted radiance around `n` at roughness α of
    /// the texels of `tiles` whose centres lie at angles in [`inner`, `outer`):
    /// D(h)·(n·l)·Ω up to D's constant factor α²/π, which the normalisation
    /// cancels; n·h² = (1 + n·l)/2 for h halfway between n and l.
    fn gather(&self, n: Vec3, alpha: f32, (inner, outer): (f32, f32), tiles: &[u32], acc: &mut (Vec3, f32)) {
        let (max_cos, min_cos) = (inner.cos(), outer.cos());
        let a2m1 = (alpha * alpha).max(1e-12) - 1.0;
        for &t in tiles {
            for &(l, omega, value) in &self.texels[self.tiles[t as usize].2.clone()] {
                let c = n.dot(l);
                if c <= 0.0 || c < min_cos || (inner > 0.0 && c >= max_cos) {
                    continue;
                }
                let d = (1.0 + c) * 0.5 * a2m1 + 1.0;
                let w = c * omega / (d * d);
                acc.0 += value * w;
                acc.1 += w;
            }
        }
    }
}

/// One level of the prefilter: per 8×8 tile of output texels (in parallel),
/// the source tiles near the output tile's cone, then each texel's sum over
/// them: the lobe's core from `fine`, its tail from `coarse`.
fn filter_level(
    side: usize,
    alpha: f32,
    (fine, coarse): (&Source, Option<&Source>),
    (core, tail): (f32, f32),
) -> Vec<[f32; 4]> {
    let tile = side.min(8);
    let per_face = side.div_ceil(tile);
    let tiles: Vec<Vec<(usize, [f32; 4])>> = (0..FACES * per_face * per_face)
        .into_par_iter()
        .map(|t| {
            let (face, tx, ty) = (t / (per_face * per_face), t % per_face, (t / per_face) % per_face);
            let texels: Vec<(usize, Vec3)> = (ty * tile..((ty + 1) * tile).min(side))
                .flat_map(|y| (tx * tile..((tx + 1) * tile).min(side)).map(move |x| (x, y)))
                .map(|(x, y)| {
                    (
                        face * side * side + y * side + x,
                        cube::texel_direction(face, x, y, side),
                    )
                })
                .collect();
            let centre = texels.iter().map(|t| t.1).sum::<Vec3>().normalize();
            let spread = texels
                .iter()
                .map(|t| centre.dot(t.1).clamp(-1.0, 1.0).acos())
                .fold(0.0f32, f32::max);
            let (near_fine, near_coarse) = match coarse {
                Some(c) => (
                    fine.candidates(centre, spread, (0.0, core)),
                    c.candidates(centre, spread, (core, tail)),
                ),
                None => (fine.candidates(centre, spread, (0.0, tail)), Vec::new()),
            };
            texels
                .into_iter()
                .map(|(i, n)| {
                    let mut acc = (Vec3::ZERO, 0.0f32);
                    match coarse {
                        Some(c) => {
                            fine.gather(n, alpha, (0.0, core), &near_fine, &mut acc);
                            c.gather(n, alpha, (core, tail), &near_coarse, &mut acc);
                        }
                        None => fine.gather(n, alpha, (0.0, tail), &near_fine, &mut acc),
                    }
                    let l = if acc.1 > 0.0 { acc.0 / acc.1 } else { Vec3::ZERO };
                    (i, l.extend(1.0).to_array())
                })
                .collect()
        })
        .collect();
    let mut level = vec![[0.0f32; 4]; FACES * side * side];
    for (i, v) in tiles.into_iter().flatten() {
        level[i] = v;
    }
    level
}

/// Halve a level: each texel the solid-angle-weighted mean of its 2×2.
fn downsample(faces: &[[f32; 4]], size: usize) -> Vec<[f32; 4]> {
    let half = size / 2;
    let mut out = Vec::with_capacity(FACES * half * half);
    for face in 0..FACES {
        for y in 0..half {
            for x in 0..half {
                let (mut sum, mut wsum) = (Vec3::ZERO, 0.0);
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (sx, sy) = (2 * x + dx, 2 * y + dy);
                    let w = cube::texel_solid_angle(sx, sy, size);
                    let t = faces[face * size * size + sy * size + sx];
                    sum += Vec3::new(t[0], t[1], t[2]) * w;
                    wsum += w;
                }
                out.push((sum / wsum).extend(1.0).to_array());
            }
        }
    }
    out
}

/// The MIP chain of a level-0 cube map of `size`² faces: level m the GGX
/// prefilter at perceptual roughness m/(L − 1) (see the module docs).
pub fn prefilter(base: Vec<[f32; 4]>, size: usize) -> Vec<Vec<[f32; 4]>> {
    let levels = schema::levels_for(size as u32) as usize;
    // Box-downsampled copies of level 0, the sources of the rough levels.
    let mut chain: Vec<(usize, Vec<[f32; 4]>)> = vec![(size, base)];
    while let Some((s, faces)) = chain.last().filter(|(s, _)| *s >= 2 * schema::SMALLEST_FACE as usize) {
        let next = (s / 2, downsample(faces, *s));
        chain.push(next);
    }
    let mut out = vec![chain[0].1.clone()];
    for m in 1..levels {
        let r = schema::level_roughness(m as u32, levels as u32);
        let alpha = r * r;
        // The lobe's core (tan θ_h ≤ CORE·α) from the coarsest copy whose
        // texels (≈ π/2 / side across) are within α/TEXELS_PER_ALPHA; its tail
        // out to TAIL·α, where D varies CORE× more slowly, from a copy 4× coarser.
        // Rough lobes are cheap at any size: at least MIN_SOURCE texels a side.
        let want = (std::f32::consts::FRAC_PI_2 * TEXELS_PER_ALPHA / alpha).ceil() as usize;
        let fine_at = chain.iter().rposition(|(s, _)| *s >= want.max(MIN_SOURCE)).unwrap_or(0);
        let coarse_at = chain
            .iter()
            .rposition(|(s, _)| *s >= (chain[fine_at].0 / 4).max(MIN_SOURCE / 2))
            .unwrap_or(0)
            .max(fine_at);
        let fine = Source::new(&chain[fine_at].1, chain[fine_at].0);
        let coarse = (coarse_at != fine_at).then(|| Source::new(&chain[coarse_at].1, chain[coarse_at].0));
        let ring = |t: f32| (2.0 * (t * alpha).atan()).min(std::f32::consts::PI);
        let (core, tail) = (ring(CORE), ring(TAIL));
        let side = cube::level_size(size, m);
        let level = filter_level(side, alpha, (&fine, coarse.as_ref()), (core, tail));
        out.push(level);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sky of one colour per octant (r from x's sign, g from y's, b from z's).
    fn octant(d: Vec3) -> Vec3 {
        let s = |v: f32| if v >= 0.0 { 1.0 } else { 0.25 };
        Vec3::new(s(d.x), s(d.y) * 2.0, s(d.z) * 0.5) + Vec3::splat(0.1)
    }

    fn octant_cube(size: usize) -> Vec<[f32; 4]> {
        (0..FACES * size * size)
            .map(|i| {
                let (face, x, y) = (i / (size * size), i % size, (i / size) % size);
                octant(cube::texel_direction(face, x, y, size)).extend(1.0).to_array()
            })
            .collect()
    }

    #[test]
    fn prefiltered_levels_match_a_brute_force_integral() {
        // The brute force: every texel of level 0 (no downsampling), the whole
        // hemisphere (no cone), in f64; a few texels per level, on face
        // centres, edges, corners and the octant borders.
        let mut worst = 0.0f32;
        for size in [64, 256] {
            let base = octant_cube(size);
            let t = std::time::Instant::now();
            let levels = prefilter(base.clone(), size);
            eprintln!("{size}²: prefiltered in {:?}", t.elapsed());
            assert_eq!(levels.len(), schema::levels_for(size as u32) as usize);
            for (m, level) in levels.iter().enumerate().skip(1) {
                let r = schema::level_roughness(m as u32, levels.len() as u32);
                let alpha = r * r;
                let side = cube::level_size(size, m);
                for (face, x, y) in [
                    (0, 0, 0),
                    (0, side / 2, side / 2),
                    (2, side - 1, 0),
                    (4, side / 2 - 1, 1),
                    (5, 3 % side, side / 2),
                ] {
                    let n = cube::texel_direction(face, x, y, side);
                    let (mut sum, mut wsum) = ([0.0f64; 3], 0.0f64);
                    for (i, t) in base.iter().enumerate() {
                        let (f, sx, sy) = (i / (size * size), i % size, (i / size) % size);
                        let l = cube::texel_direction(f, sx, sy, size);
                        let c = n.dot(l);
                        if c <= 0.0 {
                            continue;
                        }
                        let w = schema::ggx_d(((1.0 + c) * 0.5).sqrt(), alpha) as f64
                            * c as f64
                            * cube::texel_solid_angle(sx, sy, size) as f64;
                        for k in 0..3 {
                            sum[k] += t[k] as f64 * w;
                        }
                        wsum += w;
                    }
                    let got = level[face * side * side + y * side + x];
                    for k in 0..3 {
                        let want = (sum[k] / wsum) as f32;
                        let err = (got[k] - want).abs() / want;
                        worst = worst.max(err);
                        assert!(
                            err < 0.01,
                            "{size}² level {m} face {face} ({x}, {y}) channel {k}: {} vs {want}",
                            got[k]
                        );
                    }
                }
            }
        }
        eprintln!("worst relative error against the brute force: {worst}");
    }

    #[test]
    fn the_sh_of_a_cube_map_reconstructs_a_uniform_sky_as_pi_l() {
        let size = 16;
        let base = vec![[2.0, 1.0, 0.5, 1.0]; FACES * size * size];
        let sh = project_sh(&base, size).map(|c| c.to_array());
        for n in [Vec3::X, Vec3::NEG_Y, Vec3::new(0.3, -0.5, 0.8).normalize()] {
            let e = kiln_scene::probes::sh_irradiance(&sh, n);
            let want = Vec3::new(2.0, 1.0, 0.5) * std::f32::consts::PI;
            assert!((e - want).abs().max_element() < 1e-3 * want.x, "{e}");
        }
    }
}
