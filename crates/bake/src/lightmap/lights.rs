//! Light sources as the integrator samples them: KHR_lights_punctual lights,
//! emissive triangles (area lights, chosen per shading point by a light tree) and the
//! sky (constant radiance or an importance-sampled equirectangular map).

use super::light_tree::{Emitter, LightTree};
use crate::texel::geometry::{Frame, Geometry};
use glam::{Vec2, Vec3};
use kiln_scene::{LightKind, LightMode, Scene};
use std::f32::consts::PI;

/// Rec. 709 luminance of linear RGB.
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// A punctual light in the bake frame.
#[derive(Debug, Clone)]
pub struct Punctual {
    pub kind: LightKind,
    pub position: Vec3,
    /// Unit direction the light points along.
    pub direction: Vec3,
    /// colour × intensity (point/spot rescaled to the bake frame).
    pub intensity: Vec3,
    /// Range in the bake frame (infinite when unset).
    pub range: f32,
    /// Baked or mixed (realtime lights are not in the bake).
    pub mode: LightMode,
    /// Its channel of the shadow mask (`--mixed shadowmask`, mixed lights).
    pub mask: Option<u8>,
    spot_scale: f32,
    spot_offset: f32,
}

/// Radiance arriving from a punctual light: direction towards it, distance and the
/// irradiance it gives a surface facing it (before the cosine and visibility).
pub struct PunctualSample {
    pub wi: Vec3,
    pub dist: f32,
    pub irradiance: Vec3,
}

impl Punctual {
    pub fn from_scene(scene: &Scene, frame: &Frame) -> Vec<Punctual> {
        let s2 = (frame.scale * frame.scale) as f32;
        scene
            .lights
            .iter()
            .map(|l| {
                let (mut spot_scale, mut spot_offset) = (0.0, 1.0);
                if let LightKind::Spot { inner_cone, outer_cone } = l.kind {
                    // KHR_lights_punctual's recommended smooth cone falloff.
                    let (ci, co) = (inner_cone.cos(), outer_cone.cos());
                    spot_scale = 1.0 / (ci - co).max(0.001);
                    spot_offset = -co * spot_scale;
                }
                let scale = if l.kind == LightKind::Directional {
                    1.0
                } else {
                    1.0 / s2
                };
                let sanitize = |v: f32| if v.is_finite() { v.max(0.0) } else { 0.0 };
                Punctual {
                    kind: l.kind,
                    position: frame.to_bake(l.position),
                    direction: l.direction.as_vec3().normalize_or(Vec3::NEG_Z),
                    intensity: l.color.map(sanitize) * sanitize(l.intensity) * scale,
                    range: l
                        .range
                        .filter(|r| *r > 0.0)
                        .map_or(f32::INFINITY, |r| (r as f64 / frame.scale) as f32),
                    mode: l.mode,
                    mask: None,
                    spot_scale,
                    spot_offset,
                }
            })
            .collect()
    }

    /// Evaluate at point `p`, or say why the light cannot reach it (outside its
    /// range or cone) so no shadow ray is traced.
    #[inline]
    pub fn sample(&self, p: Vec3) -> Result<PunctualSample, Cull> {
        if self.kind == LightKind::Directional {
            return Ok(PunctualSample {
                wi: -self.direction,
                dist: f32::INFINITY,
                irradiance: self.intensity,
            });
        }
        let d = self.position - p;
        let d2 = d.length_squared();
        if d2 <= 0.0 {
            return Err(Cull::Range);
        }
        let dist = d2.sqrt();
        if dist >= self.range {
            return Err(Cull::Range);
        }
        let wi = d / dist;
        let mut atten = 1.0 / d2;
        if self.range.is_finite() {
            // Recommended range window: clamp(1 − (d/range)⁴, 0, 1) / d².
            let r = dist / self.range;
            atten *= (1.0 - r * r * r * r).clamp(0.0, 1.0);
        }
        if let LightKind::Spot { .. } = self.kind {
            let cd = self.direction.dot(-wi);
            let a = (cd * self.spot_scale + self.spot_offset).clamp(0.0, 1.0);
            if a <= 0.0 {
                return Err(Cull::Cone);
            }
            atten *= a * a;
        }
        if atten > 0.0 {
            Ok(PunctualSample {
                wi,
                dist,
                irradiance: self.intensity * atten,
            })
        } else {
            Err(Cull::Range)
        }
    }

    /// Whether any point of the box `lo..hi` lies inside the light's range (lights
    /// that reach no surface are dropped before the bake).
    pub fn reaches_box(&self, lo: Vec3, hi: Vec3) -> bool {
        self.kind == LightKind::Directional
            || !self.range.is_finite()
            || self.position.clamp(lo, hi).distance(self.position) < self.range
    }
}

/// Why a light was skipped at a shading point without tracing a shadow ray.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cull {
    /// Farther than KHR_lights_punctual `range`.
    Range,
    /// Outside a spot light's outer cone.
    Cone,
    /// Behind the surface (below its horizon).
    Behind,
}

/// Emissive triangles, chosen per shading point through a [`LightTree`]. A
/// triangle whose emission texture varies over it is split into pieces (see
/// `split`), each its own entry in the tree, so that light samples follow
/// the texture within the triangle too.
pub struct Emitters {
    /// The light tree's entries.
    pieces: Vec<Piece>,
    /// Per triangle id: its piece, [`NONE`] for a non-emitter, or
    /// [`SPLIT`] | the offset in `nodes` of its pieces' quadtree.
    index: Vec<u32>,
    /// The quadtrees of split triangles: four entries per node, one per child
    /// (see [`child`]), each a piece, [`NONE`] or [`SPLIT`] | its own offset.
    nodes: Vec<u32>,
    tree: LightTree,
}

/// An `Emitters` index entry with no piece: nothing to sample there.
const NONE: u32 = u32::MAX;
/// The flag of an `Emitters` index entry that is a quadtree node.
const SPLIT: u32 = 1 << 31;

/// One light-tree entry: a triangle, or the piece of one with barycentric
/// (b1, b2) `corners`.
struct Piece {
    tri: u32,
    /// Area in the bake frame.
    area: f32,
    corners: Option<[Vec2; 3]>,
}

/// The whole triangle in its own barycentrics (b1, b2).
const WHOLE: [Vec2; 3] = [Vec2::ZERO, Vec2::X, Vec2::Y];

/// Which of the four midpoint children of a triangle (corners c0, c1, c2) holds
/// the point c0 + s·(c1 − c0) + t·(c2 − c0), and its (s, t) in that child.
/// Children 0–2 hold the corners (c0, m01, m20), (m01, c1, m12), (m20, m12, c2);
/// child 3 is the middle one (m12, m20, m01), turned over.
#[inline]
fn child(s: f32, t: f32) -> (usize, f32, f32) {
    if s >= 0.5 {
        (1, 2.0 * s - 1.0, 2.0 * t)
    } else if t >= 0.5 {
        (2, 2.0 * s, 2.0 * t - 1.0)
    } else if s + t < 0.5 {
        (0, 2.0 * s, 2.0 * t)
    } else {
        (3, 1.0 - 2.0 * s, 1.0 - 2.0 * t)
    }
}

/// The corners of the four [`child`]ren of a triangle with corners `c`, in order.
fn children(c: [Vec2; 3]) -> [[Vec2; 3]; 4] {
    let (m01, m12, m20) = ((c[0] + c[1]) * 0.5, (c[1] + c[2]) * 0.5, (c[2] + c[0]) * 0.5);
    [[c[0], m01, m20], [m01, c[1], m12], [m20, m12, c[2]], [m12, m20, m01]]
}

/// A piece is split only while it covers more texels of its emission texture
/// than this: its four children then cover at least 1 each.
const SPLIT_TEXELS: f32 = 4.0;
/// Most levels of splitting (4⁵ = 1024 pieces at most per triangle).
const MAX_SPLIT_DEPTH: u32 = 5;
/// A piece is split where its emission is this uneven or more (see
/// [`mean_emission`]): where uniform points lose at least this factor in
/// second moment to points that follow the texture.
const SPLIT_UNEVEN: f32 = 1.25;
/// Only a piece with more than 1/`SPLIT_SHARE` of the scene's emitted power
/// is split, so the pieces go where the light is, and there are at most about
/// `SPLIT_SHARE` × [`MAX_SPLIT_DEPTH`] × 4 of them however many triangles
/// emit (each level's pieces share the scene's power). A sign's one textured
/// quad is split down to a few texels a piece; DamagedHelmet's 914 emitting
/// triangles, each a small part of its light, become 1,328 pieces. At 4096
/// it had 5 to 8 thousand (by the splitting rules tried), and its default
/// bake's trace took 4–5 % longer for a 2 % lower estimated error.
const SPLIT_SHARE: u32 = 256;

/// What one triangle emits, for its power and its pieces'.
struct TriEmission<'a> {
    factor: Vec3,
    texture: Option<(&'a kiln_scene::Texture, &'a TexturePeaks)>,
    /// TEXCOORD_0 at the corners.
    uv: [Vec2; 3],
    /// Area in the bake frame, twice for a two-sided material.
    area: f32,
}

impl TriEmission<'_> {
    /// TEXCOORD_0 at the barycentric `corners` of a piece.
    fn uv_at(&self, corners: [Vec2; 3]) -> [Vec2; 3] {
        corners.map(|b| self.uv[0] * (1.0 - b.x - b.y) + self.uv[1] * b.x + self.uv[2] * b.y)
    }

    /// The emitted power of the piece with `corners`, `depth` levels below the
    /// triangle (its mean emitted luminance, see [`mean_emission`], times its
    /// area), and how uneven its emission is ([`mean_emission`]).
    fn power(&self, corners: [Vec2; 3], depth: u32) -> (f32, f32) {
        let (e, uneven) = mean_emission(self.factor, self.texture, self.uv_at(corners));
        (luminance(e) * (self.area / (1u32 << (2 * depth)) as f32), uneven)
    }

    /// The emission texture's texels the piece with `corners` covers (0 untextured).
    fn texels(&self, corners: [Vec2; 3]) -> f32 {
        self.texture.map_or(0.0, |(t, _)| texels_under(t, self.uv_at(corners)))
    }
}

/// One triangle's pieces, before the bake's pieces are numbered.
#[derive(Default)]
struct Split {
    /// The triangle's entry: a local piece, NONE, or SPLIT | a local node.
    root: u32,
    nodes: Vec<[u32; 4]>,
    /// (corners, power) of each piece with power.
    pieces: Vec<([Vec2; 3], f32)>,
}

/// Split the piece with `corners`, its power and unevenness, of triangle `tri`
/// into `out`, at `depth` levels below the triangle; returns its entry.
///
/// Unbiased whatever the split: light sampling picks each piece by its power
/// and samples it uniformly, and [`Emitters::pdf_area`] finds a point's piece
/// by [`child`], so the MIS weights of BSDF hits use the same pdf (0 on a
/// piece left out, whose emission they then count in full). A piece is left
/// out only where its power is 0, which [`mean_emission`] gives only where
/// every texel it can read is black.
fn split(
    corners: [Vec2; 3],
    (power, uneven): (f32, f32),
    depth: u32,
    min_power: f32,
    tri: &TriEmission,
    out: &mut Split,
) -> u32 {
    if !(power > 0.0 && power.is_finite()) {
        return NONE;
    }
    if depth < MAX_SPLIT_DEPTH && power > min_power && uneven > SPLIT_UNEVEN && tri.texels(corners) > SPLIT_TEXELS {
        let kids = children(corners);
        let at = out.nodes.len();
        out.nodes.push([NONE; 4]);
        for (k, c) in kids.into_iter().enumerate() {
            out.nodes[at][k] = split(c, tri.power(c, depth + 1), depth + 1, min_power, tri, out);
        }
        return SPLIT | at as u32;
    }
    out.pieces.push((corners, power));
    (out.pieces.len() - 1) as u32
}

impl Emitters {
    pub fn build(geom: &Geometry, scene: &Scene) -> Emitters {
        use rayon::prelude::*;
        // The emission textures' brightest texels, for `mean_emission`'s floor.
        let peaks: Vec<Option<TexturePeaks>> = (0..scene.textures.len())
            .into_par_iter()
            .map(|t| {
                let emits = geom
                    .materials
                    .iter()
                    .any(|m| m.emission != Vec3::ZERO && m.emission_texture == Some(t));
                emits.then(|| TexturePeaks::new(&scene.textures[t]))
            })
            .collect();
        // Each piece's emitted power: its mean emitted luminance over its
        // area (see `mean_emission`) times that area, twice for two-sided
        // materials (`TriEmission::power`). A piece of zero power is no
        // emitter: light sampling never picks it, and a BSDF ray that hits it
        // counts its emission in full (`pdf_area` 0), so the power only
        // shapes the variance.
        let emission = |i: usize| {
            let sh = &geom.shading[i];
            let m = &geom.materials[sh.material as usize];
            TriEmission {
                factor: m.emission,
                texture: m
                    .emission_texture
                    .and_then(|t| Some((scene.textures.get(t)?, peaks.get(t)?.as_ref()?))),
                uv: sh.uv0,
                area: geom.area[i] * if m.double_sided { 2.0 } else { 1.0 },
            }
        };
        // Whole triangles first; then pieces, where the scene's power
        // leaves them enough to be worth a light-tree entry.
        let whole: Vec<(f32, f32)> = (0..geom.len())
            .into_par_iter()
            .map(|i| emission(i).power(WHOLE, 0))
            .collect();
        let total: f64 = whole
            .iter()
            .filter(|w| w.0 > 0.0 && w.0.is_finite())
            .map(|w| w.0 as f64)
            .sum();
        let min_power = (total / SPLIT_SHARE as f64) as f32;
        let splits: Vec<Split> = whole
            .into_par_iter()
            .enumerate()
            .map(|(i, w)| {
                let mut out = Split::default();
                out.root = split(WHOLE, w, 0, min_power, &emission(i), &mut out);
                out
            })
            .collect();
        // Number the pieces in triangle order.
        let (mut pieces, mut list, mut nodes) = (Vec::new(), Vec::new(), Vec::new());
        let mut index = vec![NONE; geom.len()];
        for (i, sp) in splits.into_iter().enumerate() {
            let first = pieces.len() as u32;
            let node0 = nodes.len() as u32;
            // A triangle's local entries, in the bake's numbering.
            fn global(e: u32, first: u32, node0: u32) -> u32 {
                match e {
                    NONE => NONE,
                    e if e & SPLIT != 0 => SPLIT | (node0 + 4 * (e & !SPLIT)),
                    e => first + e,
                }
            }
            index[i] = global(sp.root, first, node0);
            for n in &sp.nodes {
                nodes.extend(n.map(|e| global(e, first, node0)));
            }
            let v = geom.positions[i];
            let sh = &geom.shading[i];
            let unsplit = sp.root & SPLIT == 0;
            for (c, w) in sp.pieces {
                let p = c.map(|b| v[0] + (v[1] - v[0]) * b.x + (v[2] - v[0]) * b.y);
                // The piece's share of the triangle: 4^-depth, exact (the
                // corners are dyadic), as `TriEmission::power` took it.
                let area = geom.area[i] * (c[1] - c[0]).perp_dot(c[2] - c[0]).abs();
                pieces.push(Piece {
                    tri: i as u32,
                    area,
                    corners: (!unsplit).then_some(c),
                });
                list.push(Emitter {
                    lo: p[0].min(p[1]).min(p[2]),
                    hi: p[0].max(p[1]).max(p[2]),
                    power: w,
                    normal: sh.ng,
                    two_sided: geom.materials[sh.material as usize].double_sided,
                });
            }
        }
        Emitters {
            pieces,
            index,
            nodes,
            tree: LightTree::build(&list),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.pieces.is_empty()
    }

    /// The light tree's root branch at (`p`, `n`) (see [`LightTree::root_at`]):
    /// what a texel's samples pass to [`Self::pick`] and [`Self::pdf_area`].
    #[inline]
    pub fn root_at(&self, p: Vec3, n: Vec3) -> Option<f32> {
        self.tree.root_at(p, n)
    }

    /// Choose an emitter for the receiver at `p` with shading normal `n`, with
    /// `u` in [0, 1), and a point on it with `ub` in [0, 1)²: the triangle,
    /// the point's barycentrics (b1, b2) and the area-measure pdf of light
    /// sampling there, or None when no emitter can light the point. `root`:
    /// the tree's root branch taken at a point nearby (see
    /// [`LightTree::sample`]), None to take it at `p`.
    #[inline]
    pub fn pick(&self, u: f32, ub: [f32; 2], p: Vec3, n: Vec3, root: Option<f32>) -> Option<(u32, f32, f32, f32)> {
        let (k, pmf) = self.tree.sample(u, p, n, root)?;
        let e = &self.pieces[k as usize];
        let (b1, b2) = sample_triangle(ub);
        let (b1, b2) = match e.corners {
            None => (b1, b2),
            Some(c) => {
                let b = c[0] + (c[1] - c[0]) * b1 + (c[2] - c[0]) * b2;
                (b.x, b.y)
            }
        };
        Some((e.tri, b1, b2, pmf / e.area))
    }

    /// The area-measure pdf with which [`Self::pick`] at (`p`, `n`) with
    /// `root` samples the point (b1, b2) of triangle `tri` (0 for non-emitters
    /// and for pieces left out).
    #[inline]
    pub fn pdf_area(&self, tri: u32, (b1, b2): (f32, f32), p: Vec3, n: Vec3, root: Option<f32>) -> f32 {
        let mut k = self.index[tri as usize];
        let (mut s, mut t) = (b1, b2);
        while k != NONE && k & SPLIT != 0 {
            let c;
            (c, s, t) = child(s, t);
            k = self.nodes[(k & !SPLIT) as usize + c];
        }
        if k == NONE {
            return 0.0;
        }
        self.tree.pmf(k, p, n, root) / self.pieces[k as usize].area
    }
}

/// Most points [`mean_emission`] reads over one triangle.
const EMISSION_POINTS: usize = 256;

/// Mean emitted radiance over a triangle with TEXCOORD_0 `uv` of a material
/// emitting `factor` × `texture`: the texture averaged over the triangle's
/// footprint in it, at about one point per texel it covers (at least 16, at
/// most [`EMISSION_POINTS`]; a rank-1 lattice through `sample_triangle`).
/// Exact for an untextured material. A textured one whose emissive parts are
/// small next to the material (a helmet's lamps in a mostly black emission
/// texture) would otherwise give every triangle the texture's mean: light
/// sampling would spend its rays on black triangles.
///
/// Zero only where every texel the triangle's bilinear reads can reach is
/// black ([`TexturePeaks::max_in`]): where the points miss a small bright spot,
/// the result is floored at the spot's largest channel ÷ the points (grey), as
/// if one point had seen it. So a scene whose only light is such a spot still has an
/// emitter (it is not taken for dark), and the estimate stays unbiased either
/// way (see [`Emitters::build`]).
///
/// Returns that mean and how uneven the emitted luminance is over the triangle:
/// the second moment of its points' luminance ÷ the squared mean (1 where it
/// is even, ∞ where the points missed the light the floor stands for), which
/// is how much more a uniform light sample's second moment is than one's that
/// follows the texture perfectly.
fn mean_emission(factor: Vec3, texture: Option<(&kiln_scene::Texture, &TexturePeaks)>, uv: [Vec2; 3]) -> (Vec3, f32) {
    let Some((t, peaks)) = texture.filter(|_| factor != Vec3::ZERO) else {
        return (factor, 1.0);
    };
    let texels = texels_under(t, uv);
    let n = if texels.is_finite() {
        (texels.ceil() as usize).clamp(16, EMISSION_POINTS)
    } else {
        EMISSION_POINTS
    };
    // Fibonacci lattice: point k at (k + ½)/n, frac(k/φ).
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let (sum, sum2) = (0..n)
        .map(|k| {
            let u = [
                ((k as f64 + 0.5) / n as f64) as f32,
                ((k as f64 * INV_PHI).fract()) as f32,
            ];
            let (b1, b2) = sample_triangle(u);
            let p = uv[0] * (1.0 - b1 - b2) + uv[1] * b1 + uv[2] * b2;
            t.sample_bilinear(p).truncate().as_dvec3()
        })
        .fold((glam::DVec3::ZERO, 0.0f64), |(s, s2), e| {
            let l = luminance((factor.as_dvec3() * e).as_vec3()) as f64;
            (s + e, s2 + l * l)
        });
    let mean = (sum / n as f64).as_vec3();
    if mean != Vec3::ZERO {
        let l = luminance(factor * mean) as f64;
        let uneven = if l > 0.0 {
            (sum2 / n as f64 / (l * l)) as f32
        } else {
            1.0
        };
        return (factor * mean, uneven);
    }
    let lo = uv[0].min(uv[1]).min(uv[2]);
    let hi = uv[0].max(uv[1]).max(uv[2]);
    (factor * (peaks.max_in(lo, hi) / n as f32), f32::INFINITY)
}

/// How many texels of `t` the triangle with TEXCOORD_0 `uv` covers.
fn texels_under(t: &kiln_scene::Texture, uv: [Vec2; 3]) -> f32 {
    0.5 * (uv[1] - uv[0]).perp_dot(uv[2] - uv[0]).abs() * t.width as f32 * t.height as f32
}

/// Per texel block, the largest channel of an emission texture's texels: a
/// max-pooled pyramid, level k over blocks of 2^k × 2^k texels, its last level
/// one block for the whole texture; with the texture's wrap modes.
struct TexturePeaks {
    levels: Vec<(u32, u32, Vec<f32>)>,
    wrap: [kiln_scene::Wrap; 2],
}

/// The texels (first, last) of an axis of `n` that bilinear lookups at
/// coordinates `lo..=hi` read after `wrap` folds them in: bilinear at u reads
/// texels ⌊u·n − ½⌋ and the one after it. A range that a repeat folds into
/// two pieces (across its edge) is taken as the whole axis.
fn texel_range(lo: f32, hi: f32, wrap: kiln_scene::Wrap, n: u32) -> (u32, u32) {
    use kiln_scene::Wrap;
    let n = n as i64;
    let whole = (0, n as u32 - 1);
    let (i0, i1) = (
        (lo as f64 * n as f64 - 0.5).floor(),
        (hi as f64 * n as f64 - 0.5).floor() + 1.0,
    );
    if !(i0.is_finite() && i1.is_finite()) || i1 - i0 + 1.0 >= n as f64 || i0.abs() > 1e15 || i1.abs() > 1e15 {
        return whole;
    }
    let (i0, i1) = (i0 as i64, i1 as i64);
    let (a, b) = match wrap {
        Wrap::ClampToEdge => (i0.clamp(0, n - 1), i1.clamp(0, n - 1)),
        Wrap::Repeat => {
            let a = i0.rem_euclid(n);
            (a, a + (i1 - i0))
        }
        Wrap::MirroredRepeat => {
            let fold = |i: i64| {
                let p = i.rem_euclid(2 * n);
                if p < n { p } else { 2 * n - 1 - p }
            };
            let (a, b) = (fold(i0), fold(i1));
            // Shorter than the axis, the range turns at most once: at the last
            // texel out of an even tile, at the first out of an odd one.
            match (i0.div_euclid(n), i1.div_euclid(n)) {
                (t0, t1) if t0 == t1 => (a.min(b), a.max(b)),
                (t0, _) if t0.rem_euclid(2) == 0 => (a.min(b), n - 1),
                _ => (0, a.max(b)),
            }
        }
    };
    if b > n - 1 { whole } else { (a as u32, b as u32) }
}

impl TexturePeaks {
    fn new(t: &kiln_scene::Texture) -> TexturePeaks {
        let (mut w, mut h) = (t.width, t.height);
        let mut level: Vec<f32> = t.texels().map(|c| c.truncate().max_element().max(0.0)).collect();
        let mut levels = Vec::new();
        while w > 1 || h > 1 {
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            let next = (0..nw * nh)
                .map(|i| {
                    let (x, y) = (2 * (i % nw), 2 * (i / nw));
                    let at = |x: u32, y: u32| level[(y.min(h - 1) * w + x.min(w - 1)) as usize];
                    at(x, y).max(at(x + 1, y)).max(at(x, y + 1)).max(at(x + 1, y + 1))
                })
                .collect();
            levels.push((w, h, std::mem::replace(&mut level, next)));
            (w, h) = (nw, nh);
        }
        levels.push((w, h, level));
        TexturePeaks {
            levels,
            wrap: [t.wrap_s, t.wrap_t],
        }
    }

    /// The largest channel of any texel that bilinear lookups at uv in
    /// `lo..=hi` read ([`texel_range`] per axis): from the level where those
    /// texels span at most 2 × 2 blocks.
    fn max_in(&self, lo: Vec2, hi: Vec2) -> f32 {
        let (w, h, _) = self.levels[0];
        let (x0, x1) = texel_range(lo.x, hi.x, self.wrap[0], w);
        let (y0, y1) = texel_range(lo.y, hi.y, self.wrap[1], h);
        for (k, (lw, _, v)) in self.levels.iter().enumerate() {
            let (bx0, by0, bx1, by1) = (x0 >> k, y0 >> k, x1 >> k, y1 >> k);
            if bx1 - bx0 <= 1 && by1 - by0 <= 1 {
                let mut m = 0.0f32;
                for by in by0..=by1 {
                    for bx in bx0..=bx1 {
                        m = m.max(v[(by * lw + bx) as usize]);
                    }
                }
                return m;
            }
        }
        self.levels.last().map_or(0.0, |l| l.2[0])
    }
}

/// Uniform point on a triangle (Heitz 2019, "A Low-Distortion Map Between Triangle
/// and Square"): barycentrics (b1, b2).
#[inline]
pub fn sample_triangle(u: [f32; 2]) -> (f32, f32) {
    // pbrt-v4 SampleUniformTriangle.
    let (b0, b1) = if u[0] < u[1] {
        let b0 = u[0] / 2.0;
        (b0, u[1] - b0)
    } else {
        let b1 = u[1] / 2.0;
        (u[0] - b1, b1)
    };
    (b1, 1.0 - b0 - b1)
}

/// An equirectangular (latitude–longitude) environment map with a piecewise-constant
/// importance-sampling distribution over its texels, weighted by sin θ
/// (pbrt-v3 §14.2.4).
///
/// Orientation (docs/CONVENTIONS.md): +Y is up. u = 0.5 + atan2(x, −z) / 2π, so the
/// image's centre column looks along −Z and u grows towards +X; v = acos(y) / π, so
/// the top row is the zenith.
#[derive(Clone)]
pub struct EnvMap {
    pub width: usize,
    pub height: usize,
    pub texels: Vec<Vec3>,
    /// Marginal CDF over rows and conditional CDFs per row.
    row_cdf: Vec<f32>,
    col_cdf: Vec<f32>,
    /// Piecewise-constant density value per texel, normalised over [0,1]².
    density: Vec<f32>,
}

pub fn dir_to_equirect(d: Vec3) -> Vec2 {
    let u = 0.5 + d.x.atan2(-d.z) / (2.0 * PI);
    let v = d.y.clamp(-1.0, 1.0).acos() / PI;
    Vec2::new(u.rem_euclid(1.0), v)
}

pub fn equirect_to_dir(uv: Vec2) -> Vec3 {
    let phi = (uv.x - 0.5) * 2.0 * PI;
    let theta = uv.y * PI;
    let (st, ct) = theta.sin_cos();
    Vec3::new(st * phi.sin(), ct, -st * phi.cos())
}

impl EnvMap {
    pub fn new(width: usize, height: usize, texels: Vec<Vec3>) -> EnvMap {
        let mut density = vec![0.0f32; width * height];
        let mut row_cdf = Vec::with_capacity(height);
        let mut col_cdf = vec![0.0f32; width * height];
        let mut total = 0.0f64;
        let mut row_sums = vec![0.0f64; height];
        for y in 0..height {
            let sin_t = (PI * (y as f32 + 0.5) / height as f32).sin();
            let mut acc = 0.0f64;
            for x in 0..width {
                let f = luminance(texels[y * width + x]) as f64 * sin_t as f64;
                acc += f;
                col_cdf[y * width + x] = acc as f32;
            }
            for x in 0..width {
                let c = &mut col_cdf[y * width + x];
                *c = if acc > 0.0 {
                    (*c as f64 / acc) as f32
                } else {
                    (x + 1) as f32 / width as f32
                };
            }
            row_sums[y] = acc;
            total += acc;
        }
        let mut acc = 0.0f64;
        for (y, s) in row_sums.iter().enumerate() {
            acc += s;
            row_cdf.push(if total > 0.0 {
                (acc / total) as f32
            } else {
                (y + 1) as f32 / height as f32
            });
        }
        let mean = total / (width * height) as f64;
        for y in 0..height {
            let sin_t = (PI * (y as f32 + 0.5) / height as f32).sin() as f64;
            for x in 0..width {
                let f = luminance(texels[y * width + x]) as f64 * sin_t;
                density[y * width + x] = if mean > 0.0 { (f / mean) as f32 } else { 1.0 };
            }
        }
        EnvMap {
            width,
            height,
            texels,
            row_cdf,
            col_cdf,
            density,
        }
    }

    fn texel_index(&self, uv: Vec2) -> usize {
        let x = ((uv.x * self.width as f32) as usize).min(self.width - 1);
        let y = ((uv.y * self.height as f32) as usize).min(self.height - 1);
        y * self.width + x
    }

    /// Radiance arriving from direction `d` (nearest texel, matching the sampling density).
    #[inline]
    pub fn eval(&self, d: Vec3) -> Vec3 {
        self.texels[self.texel_index(dir_to_equirect(d))]
    }

    /// Solid-angle pdf of [`EnvMap::sample`] producing direction `d`.
    #[inline]
    pub fn pdf(&self, d: Vec3) -> f32 {
        let uv = dir_to_equirect(d);
        let sin_t = (uv.y * PI).sin();
        if sin_t <= 0.0 {
            return 0.0;
        }
        self.density[self.texel_index(uv)] / (2.0 * PI * PI * sin_t)
    }

    /// Importance-sample a direction: (direction, radiance, solid-angle pdf).
    #[inline]
    pub fn sample(&self, u: [f32; 2]) -> Option<(Vec3, Vec3, f32)> {
        let y = self.row_cdf.partition_point(|&c| c <= u[0]).min(self.height - 1);
        let lo = if y == 0 { 0.0 } else { self.row_cdf[y - 1] };
        let fy = ((u[0] - lo) / (self.row_cdf[y] - lo).max(1e-12)).clamp(0.0, 0.999_999);
        let row = &self.col_cdf[y * self.width..(y + 1) * self.width];
        let x = row.partition_point(|&c| c <= u[1]).min(self.width - 1);
        let lo = if x == 0 { 0.0 } else { row[x - 1] };
        let fx = ((u[1] - lo) / (row[x] - lo).max(1e-12)).clamp(0.0, 0.999_999);
        let uv = Vec2::new(
            (x as f32 + fx) / self.width as f32,
            (y as f32 + fy) / self.height as f32,
        );
        let d = equirect_to_dir(uv);
        let sin_t = (uv.y * PI).sin();
        let dens = self.density[y * self.width + x];
        if sin_t <= 0.0 || dens <= 0.0 {
            return None;
        }
        Some((d, self.texels[y * self.width + x], dens / (2.0 * PI * PI * sin_t)))
    }
}

/// Radiance arriving from outside the scene.
#[derive(Clone)]
pub enum Sky {
    Constant(Vec3),
    Map(EnvMap),
}

impl Sky {
    #[inline]
    pub fn eval(&self, d: Vec3) -> Vec3 {
        match self {
            Sky::Constant(c) => *c,
            Sky::Map(m) => m.eval(d),
        }
    }

    pub fn is_black(&self) -> bool {
        match self {
            Sky::Constant(c) => *c == Vec3::ZERO,
            Sky::Map(m) => m.texels.iter().all(|t| *t == Vec3::ZERO),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equirect_orientation_is_as_documented() {
        let close = |a: Vec2, b: Vec2| (a - b).length() < 1e-5;
        assert!(close(dir_to_equirect(Vec3::NEG_Z), Vec2::new(0.5, 0.5)));
        assert!(close(dir_to_equirect(Vec3::X), Vec2::new(0.75, 0.5)));
        assert!(close(dir_to_equirect(Vec3::NEG_X), Vec2::new(0.25, 0.5)));
        assert!(dir_to_equirect(Vec3::Y).y.abs() < 1e-6);
        for uv in [Vec2::new(0.1, 0.2), Vec2::new(0.6, 0.9), Vec2::new(0.9, 0.4)] {
            assert!(close(dir_to_equirect(equirect_to_dir(uv)), uv));
        }
    }

    #[test]
    fn env_sampling_pdf_is_consistent_and_normalised() {
        // A map with a bright band: pdf returned by sample equals pdf(dir), and the
        // Monte Carlo integral of pdf over the sphere is 1.
        let (w, h) = (16, 8);
        let tex = (0..w * h)
            .map(|i| {
                if (i / w) == 2 {
                    Vec3::splat(10.0)
                } else {
                    Vec3::splat(0.5)
                }
            })
            .collect();
        let m = EnvMap::new(w, h, tex);
        let n = 64;
        for i in 0..n {
            for j in 0..n {
                let u = [(i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32];
                let (d, _, pdf) = m.sample(u).unwrap();
                assert!((m.pdf(d) - pdf).abs() <= 1e-3 * pdf, "{} vs {}", m.pdf(d), pdf);
            }
        }
        // Midpoint quadrature over z = cos θ and φ; the pdf jumps 20× at the band's
        // edges, so the quadrature error is O(20/n): n = 1024 keeps it near 0.5 %.
        let mut integral = 0.0f64;
        let n = 1024;
        for i in 0..n {
            for j in 0..n {
                let u = [(i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32];
                // Uniform sphere quadrature of the pdf.
                let z = 1.0 - 2.0 * u[0];
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = 2.0 * PI * u[1];
                integral += m.pdf(Vec3::new(r * phi.cos(), z, r * phi.sin())) as f64 * 4.0 * PI as f64;
            }
        }
        integral /= (n * n) as f64;
        assert!((integral - 1.0).abs() < 0.02, "∫pdf = {integral}");
    }

    #[test]
    fn spot_falloff_follows_khr_lights_punctual() {
        let l = Punctual {
            kind: LightKind::Spot {
                inner_cone: 0.2,
                outer_cone: 0.4,
            },
            position: Vec3::ZERO,
            direction: Vec3::NEG_Y,
            intensity: Vec3::ONE,
            range: f32::INFINITY,
            mode: LightMode::Baked,
            mask: None,
            spot_scale: 1.0 / (0.2f32.cos() - 0.4f32.cos()),
            spot_offset: -0.4f32.cos() / (0.2f32.cos() - 0.4f32.cos()),
        };
        // Inside the inner cone at distance 2: 1/4.
        assert!((l.sample(Vec3::new(0.0, -2.0, 0.0)).unwrap().irradiance.x - 0.25).abs() < 1e-6);
        // Outside the outer cone: nothing.
        assert_eq!(l.sample(Vec3::new(2.0, -2.0, 0.0)).err(), Some(Cull::Cone));
        // Halfway in cos between the cones: (0.5)² / d².
        let c = 0.5 * (0.2f32.cos() + 0.4f32.cos());
        let p = Vec3::new((1.0 - c * c).sqrt(), -c, 0.0);
        assert!((l.sample(p).unwrap().irradiance.x - 0.25).abs() < 1e-4);
    }

    /// A black `n`² texture (repeat) but for texel `at`, of value `v`.
    fn one_texel(n: u32, at: (u32, u32), v: glam::Vec4) -> kiln_scene::Texture {
        let mut texels = vec![glam::Vec4::new(0.0, 0.0, 0.0, 1.0); (n * n) as usize];
        texels[(at.1 * n + at.0) as usize] = v;
        kiln_scene::Texture::from_texels("spot", n, n, texels)
    }

    #[test]
    fn a_textured_emitter_is_split_where_its_texture_varies_and_sampled_consistently() {
        // One lamp triangle over the unit square's lower half (its TEXCOORD_0 is
        // its x, z), whose 64² emissive texture is white on the 8² texels
        // (40..48, 8..16) and black elsewhere: 64 of the triangle's 2048 texels.
        let mut texels = vec![glam::Vec4::new(0.0, 0.0, 0.0, 1.0); 64 * 64];
        for y in 8..16 {
            for x in 40..48 {
                texels[y * 64 + x] = glam::Vec4::ONE;
            }
        }
        let prim = kiln_scene::Primitive {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Z],
            normals: None,
            uv0: Some(vec![Vec2::ZERO, Vec2::X, Vec2::Y]),
            uv1: None,
            tangents: None,
            triangles: vec![[0, 1, 2]],
            material: Some(0),
        };
        let mut scene = crate::test_scene::scene_of(vec![prim], glam::DMat4::IDENTITY);
        scene.materials.push(kiln_scene::Material {
            emissive: Vec3::splat(3.0),
            emissive_texture: Some(kiln_scene::TextureRef {
                texture: 0,
                tex_coord: 0,
            }),
            double_sided: true,
            ..Default::default()
        });
        let clamp = kiln_scene::Wrap::ClampToEdge;
        scene
            .textures
            .push(kiln_scene::Texture::from_texels("sign", 64, 64, texels).with_wrap(clamp, clamp));
        let geom = Geometry::build(&scene);
        let e = Emitters::build(&geom, &scene);
        assert!(e.pieces.len() > 16, "split into {} pieces", e.pieces.len());
        let lit = |b1: f32, b2: f32| scene.textures[0].sample_bilinear(geom.uv0(0, b1, b2)).x;
        let (p, n) = (Vec3::new(0.6, 1.0, 0.2), Vec3::NEG_Y);
        // A Fibonacci lattice, off the dyadic lines where pieces meet (a point
        // on one belongs to either piece).
        let lattice = |k: usize, m: usize| {
            [
                (k as f32 + 0.5) / m as f32,
                ((k as f64 + 0.5) * 0.618_033_988_749_894_9).fract() as f32,
            ]
        };
        // Light samples land on the lit texels and their ramps: uniform points
        // would, for 64 + 2·8 (the ramps' half texels) of 2048 texels, 3.9 % of
        // the time. The pdf of each is the one `pdf_area` reads there.
        let m = 4096;
        let mut on_light = 0;
        for k in 0..m {
            let (tri, b1, b2, pdf) = e
                .pick(lattice(k, m)[0], lattice(k, m), p, n, None)
                .expect("the lamp is picked");
            assert_eq!(tri, 0);
            on_light += (lit(b1, b2) > 0.0) as usize;
            let again = e.pdf_area(0, (b1, b2), p, n, None);
            assert!(
                (again / pdf - 1.0).abs() < 1e-5,
                "pick's pdf {pdf}, pdf_area's {again} at ({b1}, {b2})"
            );
        }
        let share = on_light as f32 / m as f32;
        assert!(share > 0.6, "{share} of the light samples land on light");
        // The pdf integrates to 1 over the lamp (the lattice's points are
        // uniform: within 1 %), and it is 0 only where the texture is black.
        let mut sum = 0.0f64;
        for k in 0..m {
            let (b1, b2) = sample_triangle(lattice(k, m));
            let pdf = e.pdf_area(0, (b1, b2), p, n, None);
            assert!(pdf > 0.0 || lit(b1, b2) == 0.0, "no pdf at a lit point ({b1}, {b2})");
            sum += (pdf * geom.area[0]) as f64;
        }
        let integral = sum / m as f64;
        assert!((integral - 1.0).abs() < 0.01, "the pdf integrates to {integral}");
    }

    #[test]
    fn emitted_power_follows_the_emissive_texture_over_each_triangle() {
        // 16² texels, white (1.0) on columns 8.. and black before them.
        let texels = (0..256)
            .map(|i| {
                if i % 16 >= 8 {
                    glam::Vec4::ONE
                } else {
                    glam::Vec4::new(0.0, 0.0, 0.0, 1.0)
                }
            })
            .collect();
        let clamp = kiln_scene::Wrap::ClampToEdge;
        let texture = kiln_scene::Texture::from_texels("half", 16, 16, texels).with_wrap(clamp, clamp);
        let peaks = TexturePeaks::new(&texture);
        let texture = (&texture, &peaks);
        let factor = Vec3::new(2.0, 3.0, 4.0);
        let tri = |x0: f32, x1: f32| [Vec2::new(x0, 0.1), Vec2::new(x1, 0.1), Vec2::new(x0, 0.9)];
        // Untextured: the factor, exactly.
        assert_eq!(mean_emission(factor, None, tri(0.1, 0.4)).0, factor);
        // Wholly on black texels (bilinear reads texel 7, the last black one,
        // only past its centre at u = 15/32): no power, so no light-sampling
        // target. The texture's mean would have given it half the factor.
        assert_eq!(mean_emission(factor, Some(texture), tri(0.05, 0.45)).0, Vec3::ZERO);
        // Wholly on white texels: the factor.
        let white = mean_emission(factor, Some(texture), tri(0.55, 0.95)).0;
        assert!((white - factor).abs().max_element() < 1e-5, "{white}");
        // Straddling the edge at u = 0.5 (the bilinear ramp between the texel
        // centres 15/32 and 17/32 is symmetric about it): the lit share of
        // the triangle's area, the corner beyond u = 0.5: ((0.9 − 0.5)/(0.9 − 0.1))²
        // = 0.25, within the 256 points' resolution (2 % of the factor).
        let mixed = mean_emission(factor, Some(texture), tri(0.1, 0.9)).0 / factor;
        assert!((mixed - Vec3::splat(0.25)).abs().max_element() < 0.02, "{mixed}");
        // A large triangle reads its points at most (the cap), a tiny one at least 16.
        let tiny = [Vec2::new(0.6, 0.6), Vec2::new(0.6001, 0.6), Vec2::new(0.6, 0.6001)];
        assert_eq!(mean_emission(factor, Some(texture), tiny).0, factor);
        // A single bright texel (20, 20) of a black 64² texture: a triangle
        // over it emits, whether its points see the texel (here they do, in
        // part) or not (then floored at its value ÷ the points), and one whose
        // bilinear reads cannot reach it does not.
        let spot = one_texel(64, (20, 20), glam::Vec4::new(5.0, 0.0, 0.0, 1.0));
        let peaks = TexturePeaks::new(&spot);
        let big = [Vec2::new(0.05, 0.05), Vec2::new(0.95, 0.05), Vec2::new(0.05, 0.95)];
        let e = mean_emission(Vec3::ONE, Some((&spot, &peaks)), big).0;
        assert!(e.x > 0.0 && e.y == 0.0, "{e}");
        let missed = [Vec2::new(0.05, 0.05), Vec2::new(0.9, 0.05), Vec2::new(0.05, 0.9)];
        let lo = missed[0];
        let hi = Vec2::new(0.9, 0.9);
        assert_eq!(peaks.max_in(lo, hi), 5.0, "the box round a triangle reaches the texel");
        let away = [Vec2::new(0.8, 0.1), Vec2::new(0.95, 0.1), Vec2::new(0.8, 0.25)];
        assert_eq!(mean_emission(Vec3::ONE, Some((&spot, &peaks)), away).0, Vec3::ZERO);
        // A 1024² texture's one bright texel, which none of a large triangle's
        // 256 points reads: the floor (its largest channel ÷ the points, grey),
        // exactly.
        let led = one_texel(1024, (300, 300), glam::Vec4::new(0.0, 5.0, 0.0, 1.0));
        let led_peaks = TexturePeaks::new(&led);
        let e = mean_emission(Vec3::ONE, Some((&led, &led_peaks)), big).0;
        assert_eq!(e, Vec3::splat(5.0 / EMISSION_POINTS as f32));
        // The wrap modes fold what bilinear reads: a box one tile over reads
        // the same texels; at u = 0 Repeat also reads the last column, Clamp
        // the first alone.
        assert_eq!(peaks.max_in(Vec2::new(1.31, 2.31), Vec2::new(1.32, 2.32)), 5.0);
        assert_eq!(peaks.max_in(Vec2::new(1.5, 2.5), Vec2::new(1.6, 2.6)), 0.0);
        assert_eq!(texel_range(0.001, 0.01, kiln_scene::Wrap::Repeat, 64), (0, 63));
        assert_eq!(texel_range(0.001, 0.01, kiln_scene::Wrap::ClampToEdge, 64), (0, 1));
        assert_eq!(texel_range(1.001, 1.01, kiln_scene::Wrap::MirroredRepeat, 64), (62, 63));
        assert_eq!(texel_range(1.99, 2.001, kiln_scene::Wrap::MirroredRepeat, 64), (0, 1));
        assert_eq!(texel_range(1.2, 1.3, kiln_scene::Wrap::MirroredRepeat, 64), (44, 51));
        assert_eq!(texel_range(0.2, 0.3, kiln_scene::Wrap::Repeat, 64), (12, 19));
    }

    #[test]
    fn triangle_sampling_is_uniform() {
        // Mean of uniform barycentrics is the centroid (1/3, 1/3).
        let n = 4096;
        let (mut s1, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let (b1, b2) = sample_triangle([(i as f32 + 0.5) / n as f32, ((i * 37 % n) as f32 + 0.5) / n as f32]);
            assert!(b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 + 1e-6);
            s1 += b1;
            s2 += b2;
        }
        assert!((s1 / n as f32 - 1.0 / 3.0).abs() < 0.01 && (s2 / n as f32 - 1.0 / 3.0).abs() < 0.01);
    }
}

impl Sky {
    /// The sky of a bake: `sky_map` when given (negative texels clamped to 0), else
    /// the constant `sky`; with the record of the sky map's bytes read.
    pub fn from_settings(
        settings: &super::LightmapSettings,
    ) -> Result<(Sky, Option<kiln_scene::SourceFile>), crate::BakeError> {
        let Some(p) = &settings.sky_map else {
            return Ok((Sky::Constant(Vec3::from_array(settings.sky)), None));
        };
        let (img, source) = kiln_scene::read_float_image(p).map_err(|e| crate::BakeError::SkyMap {
            path: p.clone(),
            message: e.to_string(),
        })?;
        let texels = img
            .texels
            .iter()
            .map(|t| Vec3::new(t[0], t[1], t[2]).max(Vec3::ZERO))
            .collect();
        Ok((Sky::Map(EnvMap::new(img.width, img.height, texels)), Some(source)))
    }
}

/// How a bake treats its mixed lights (`--mixed`; docs/CONVENTIONS.md, "Mixed
/// lighting").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MixedMode {
    /// The light map holds a mixed light's indirect light only.
    #[default]
    BakedIndirect,
    /// As baked-indirect, plus each texel's unoccluded fraction of every mixed
    /// light in a shadow mask (one RGBA8 channel per light).
    Shadowmask,
}

impl MixedMode {
    pub fn is_baked_indirect(&self) -> bool {
        *self == MixedMode::BakedIndirect
    }

    pub fn name(self) -> &'static str {
        match self {
            MixedMode::BakedIndirect => "baked-indirect",
            MixedMode::Shadowmask => "shadowmask",
        }
    }
}

/// Most mixed lights of a shadow-mask bake: one per channel of its RGBA8 mask.
pub const MAX_MASK_LIGHTS: usize = 4;

/// Each scene light's bake mode: `overrides` (`--light-mode NAME=MODE`, each
/// naming a light) over its node's `extras.kiln.mode`. A shadow mask holds at
/// most [`MAX_MASK_LIGHTS`] mixed lights.
pub fn light_modes(
    scene: &Scene,
    overrides: &[(String, LightMode)],
    mixed: MixedMode,
) -> Result<Vec<LightMode>, crate::BakeError> {
    let mut modes: Vec<LightMode> = scene.lights.iter().map(|l| l.mode).collect();
    for (name, mode) in overrides {
        let hits: Vec<usize> = (0..scene.lights.len())
            .filter(|&i| scene.lights[i].name == *name)
            .collect();
        if hits.is_empty() {
            let names: Vec<&str> = scene.lights.iter().map(|l| l.name.as_str()).collect();
            // Named after the flag that sets one entry, `--light-mode`.
            return Err(crate::BakeError::setting(
                "light_mode",
                format!(
                    "'{name}': no KHR_lights_punctual light of that name (lights: {})",
                    names.join(", ")
                ),
            ));
        }
        hits.into_iter().for_each(|i| modes[i] = *mode);
    }
    let n = modes.iter().filter(|m| **m == LightMode::Mixed).count();
    if mixed == MixedMode::Shadowmask && n > MAX_MASK_LIGHTS {
        return Err(crate::BakeError::setting(
            "mixed",
            format!(
                "shadowmask holds at most {MAX_MASK_LIGHTS} mixed lights (one per RGBA channel), the scene has {n}: make the others baked or realtime"
            ),
        ));
    }
    Ok(modes)
}

/// Every light of a bake: punctual lights that can reach a surface (the rest
/// are dropped, with their reason), emissive triangles and the sky.
pub struct SceneLights {
    pub punctual: Vec<Punctual>,
    pub dropped: Vec<super::SkippedLight>,
    pub emitters: Emitters,
    pub sky: Sky,
    /// The lights of the shadow mask's channels, by name (empty without one).
    pub mask_channels: Vec<String>,
}

impl SceneLights {
    /// Lights that cannot reach any surface (zero intensity, or a `range` that
    /// ends before the geometry's bounds) are dropped here; the rest are culled per
    /// shading point (range, cone, horizon) before any shadow ray.
    /// `modes` gives each scene light's bake mode ([`light_modes`]): realtime
    /// lights are dropped, and with `--mixed shadowmask` each mixed light gets
    /// the next channel of the mask, in scene order.
    pub fn gather(scene: &Scene, geom: &Geometry, sky: Sky, modes: &[LightMode], mixed: MixedMode) -> SceneLights {
        let (lo, hi) = geom
            .positions
            .iter()
            .flatten()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(*p), hi.max(*p))
            });
        let (mut punctual, mut dropped, mut mask_channels) = (Vec::new(), Vec::new(), Vec::new());
        for ((l, mut p), &mode) in scene
            .lights
            .iter()
            .zip(Punctual::from_scene(scene, &geom.frame))
            .zip(modes)
        {
            p.mode = mode;
            if mode == LightMode::Mixed && mixed == MixedMode::Shadowmask {
                p.mask = Some(mask_channels.len() as u8);
                mask_channels.push(l.name.clone());
            }
            let reason = if mode == LightMode::Realtime {
                Some("mode realtime: drawn by the runtime, not baked")
            } else if p.intensity.max_element() <= 0.0 {
                Some("zero intensity")
            } else if !p.reaches_box(lo, hi) {
                Some("its range reaches no surface")
            } else {
                None
            };
            match reason {
                Some(r) => dropped.push(super::SkippedLight {
                    name: l.name.clone(),
                    reason: r.into(),
                }),
                None => punctual.push(p),
            }
        }
        SceneLights {
            punctual,
            dropped,
            emitters: Emitters::build(geom, scene),
            sky,
            mask_channels,
        }
    }

    /// No light reaches anything: the light maps will be black.
    pub fn is_dark(&self) -> bool {
        self.punctual.is_empty() && self.emitters.is_empty() && self.sky.is_black()
    }

    /// The warning a bake gives when [`Self::is_dark`]: where the scene has
    /// lights, which were dropped and why (a realtime sun, a zero intensity).
    pub fn dark_warning(&self) -> Option<String> {
        self.is_dark().then(|| {
            let lights = match self.dropped.len() {
                0 => "the scene has no lights".to_string(),
                n => {
                    let some: Vec<String> = self
                        .dropped
                        .iter()
                        .take(3)
                        .map(|l| format!("'{}': {}", l.name, l.reason))
                        .collect();
                    let more = if n > 3 {
                        format!(", and {} more", n - 3)
                    } else {
                        String::new()
                    };
                    let which = match n {
                        1 => "the scene's one light is".to_string(),
                        _ => format!("the scene's {n} lights are"),
                    };
                    format!("{which} not baked ({}{more})", some.join("; "))
                }
            };
            format!("{lights}, no material emits and the sky is black: the light maps will be black")
        })
    }
}
