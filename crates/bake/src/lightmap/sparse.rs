//! Sparse indirect light (`--indirect sparse`): the last pass traces indirect
//! light at sites a few texels apart and interpolates it over each chart; direct
//! light, shadows and sky occlusion stay per texel.
//!
//! Indirect light varies slowly over a surface, but it carries most of a bake's
//! noise (issue 11: 97 % of the variance on the Cornell box). Each path sample
//! splits exactly into its direct part (next-event estimation at the receiver
//! and what the first BSDF ray sees directly) and its indirect part (the light
//! reflected at the first hit: the radiance cache's value or the path on from
//! there), [`super::integrate::Part`]. So:
//!
//! 1. **Direct** at every texel, with the bake's samples.
//! 2. **Groups**: texels are interpolated only from texels of their own region
//!    ([`super::links`]: a chart, split wherever a wall stands on it), the
//!    radiance cache's, or linked here from the direct pass's sample points.
//! 3. **Sites**: texels on a grid of `spacing` texels, every texel on its
//!    group's boundary (where bounced light changes fastest: contacts, walls)
//!    and each group's first texel trace the indirect part with
//!    [`site_samples`] paths (spacing²/2 × the bake's, so that grid sites and
//!    checks together trace as many indirect paths as a dense bake).
//!    **Checks**, the texels midway between grid sites, trace it as well.
//! 4. **Triangulation**, per group: a constrained Delaunay triangulation (spade)
//!    of its sites at their sample points in texel space, with its chart's UV
//!    boundary edges as constraint edges (split into pieces of at most
//!    `spacing` texels). Every texel's sample point lies in its chart's
//!    triangles, so the face it falls in lies inside the chart, and its vertices
//!    are the group's sites or corners of the chart's boundary: nothing is
//!    interpolated across charts, gutters, a concave chart's notches or a wall.
//!    A corner takes a least-squares plane through the sites it is joined to
//!    (edges from a corner to a site cannot leave the chart: they would cross a
//!    constraint), so light that varies linearly is reproduced exactly.
//! 5. **Refinement**: at each check, the indirect light interpolated from the
//!    sites alone is compared with the check's own. Where they differ by more
//!    than three standard deviations of their noise and by more than
//!    [`REFINE_TOLERANCE`] of the texel's light, every texel of the group within
//!    `spacing` − 1 texels of the check traces it too (contact shadows of
//!    bounced light, corners). A texel in no group traces its own.
//! 6. **Interpolation**: the triangulation of every traced texel (sites, checks,
//!    refined), barycentric within its face; each texel adds the interpolated
//!    mean, checkpoint mean and L1 to its direct part. Traced texels add their
//!    own. Invalid texels (direct pass) take no part and get none: dilation
//!    refills them.
//!
//! Error estimate: a texel's half buffers are its direct halves plus the
//! interpolated halves of the sites, so the estimate sees the sites' noise as
//! interpolated. The interpolation's own bias is estimated at the checks that did
//! not refine: their squared disagreement beyond noise, averaged per atlas, and
//! divided by 4, since the final triangulation holds the checks too (sites h/√2
//! apart instead of h, and linear interpolation's error grows as h²); it is
//! spread over the interpolated texels ([`TexelResult::bias2`]) and the
//! denoiser adds its own to it.
//!
//! Not with `--target-error` (sites trace fixed samples) or shards (the
//! refinement needs every texel's result): both are refused.

use super::directional::L1;
use super::integrate::{Context, Part, TexelResult};
use super::links::TexelLinks;
use crate::texel::driver::{self, Progress};
use crate::texel::raster::AtlasRaster;
use glam::{DMat3, DVec2, DVec3, Vec2, Vec3};
use rayon::prelude::*;
use spade::handles::FixedVertexHandle;
use spade::{ConstrainedDelaunayTriangulation, HasPosition, Point2, PositionInTriangulation, Triangulation as _};
use std::collections::HashMap;

/// Texels between sites (`--indirect-spacing`'s default).
pub const DEFAULT_SPACING: u32 = 3;
/// Largest `--indirect-spacing`.
pub const MAX_SPACING: u32 = 16;
/// A check refines when its traced and interpolated indirect light differ by more
/// than this fraction of the texel's light (and by more than their noise).
pub const REFINE_TOLERANCE: f32 = 0.02;

type Results = Vec<Vec<Option<TexelResult>>>;

/// What the stage traced (bake.json `stats.sparse`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SparseStats {
    /// Texels between sites.
    pub spacing: u32,
    /// Indirect paths per site.
    pub site_samples: u32,
    /// Texels that traced indirect light: sites, checks, refined.
    pub sites: u64,
    pub checks: u64,
    pub refined: u64,
    /// Checks whose interpolated light disagreed with their own.
    pub disagreeing_checks: u64,
    /// Valid texels whose indirect light was interpolated.
    pub interpolated: u64,
}

/// Indirect paths per site: spacing²/2 × `samples`, even, at least 2.
pub fn site_samples(samples: u32, spacing: u32) -> u32 {
    let m = (samples as u64 * (spacing * spacing) as u64).div_ceil(4) * 2;
    m.clamp(2, u32::MAX as u64 & !1) as u32
}

/// What a texel does in the indirect part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Interpolated.
    Interpolated,
    Site,
    Check,
    Refined,
}

/// The indirect part of a texel's light, as traced or interpolated.
#[derive(Debug, Clone, Copy)]
struct IndirectPart {
    value: Vec3,
    half: Vec3,
    l1: L1,
    /// Estimated squared noise of `value` (RGB).
    err2: f32,
}

impl IndirectPart {
    const ZERO: IndirectPart = IndirectPart {
        value: Vec3::ZERO,
        half: Vec3::ZERO,
        l1: L1::ZERO,
        err2: 0.0,
    };

    fn of(r: &TexelResult) -> IndirectPart {
        IndirectPart {
            value: r.value,
            half: r.half_mean(),
            l1: r.l1,
            err2: r.err2(),
        }
    }

    /// Σ wᵢ·partᵢ over `parts` (noise as Σ wᵢ²·errᵢ²).
    fn blend(parts: impl Iterator<Item = (f32, IndirectPart)>) -> IndirectPart {
        let mut out = IndirectPart::ZERO;
        for (w, p) in parts {
            out.value += p.value * w;
            out.half += p.half * w;
            out.l1 = out.l1 + p.l1 * w;
            out.err2 += p.err2 * w * w;
        }
        out
    }
}

/// The last pass with sparse indirect light (see the module docs): `last` is the
/// dense last pass's context (its caches, seed, samples), `starts` every texel's
/// unoccluded start (traced here when None). Returns every texel's result, direct
/// plus indirect, and what was traced.
pub fn trace(
    last: &Context,
    rasters: &[AtlasRaster],
    starts: Option<&Results>,
    links: Option<&TexelLinks>,
    spacing: u32,
    progress: &dyn Progress,
) -> Sparse {
    let total = driver::covered_texels(rasters);
    let traced_starts;
    let starts = match starts {
        Some(s) => s,
        None => {
            traced_starts = driver::run(rasters, "unoccluding", total, progress, |at| {
                rasters[at.atlas as usize].texels[at.index].map(|ts| last.start_texel(&ts))
            });
            &traced_starts
        }
    };
    // 1. Direct light at every texel (its start's rays counted once, here).
    let direct = Context {
        part: Part::Direct,
        cache: None,
        second: None,
        second_from: None,
        ..*last
    };
    let mut results = driver::run(rasters, "direct light", total, progress, |at| {
        let start = starts[at.atlas as usize][at.index]?;
        Some(direct.bake_from(start, at.atlas, at.x, at.y))
    });
    // 2. Sites and checks.
    let m = site_samples(last.samples, spacing);
    let indirect = Context {
        part: Part::Indirect,
        samples: m,
        second_from: last.second_from.map(|_| m / 2),
        ..*last
    };
    // Interpolation groups: the regions of texels that see each other, from the
    // radiance cache's links, else linked here from the direct pass's points.
    let mut built = None;
    let links: &TexelLinks = match links {
        Some(l) => l,
        None => built.insert(TexelLinks::build(rasters, &results, last.tracer)),
    };
    let groups: Vec<Groups> = rasters
        .iter()
        .zip(&links.atlases)
        .map(|(r, l)| Groups::new(r, &l.regions))
        .collect();
    let mut roles: Vec<Vec<Option<Role>>> = rasters
        .iter()
        .zip(&results)
        .zip(&groups)
        .map(|((r, res), g)| roles(r, res, g, spacing))
        .collect();
    let mut parts = trace_parts(
        &indirect,
        rasters,
        starts,
        &roles,
        |r| r != Role::Interpolated,
        progress,
    );
    let mut stats = SparseStats {
        spacing,
        site_samples: m,
        ..Default::default()
    };
    // Refinement: interpolate at the checks from the sites; trace more texels
    // where they disagree.
    let mut bias2 = Vec::with_capacity(rasters.len());
    for (a, r) in rasters.iter().enumerate() {
        let (b, disagreeing) = refine(r, &groups[a], &mut roles[a], &parts[a], &results[a], spacing);
        bias2.push(b);
        stats.disagreeing_checks += disagreeing;
    }
    let refined = trace_parts(&indirect, rasters, starts, &roles, |r| r == Role::Refined, progress);
    for (p, q) in parts.iter_mut().flatten().zip(refined.into_iter().flatten()) {
        *p = q.or(*p);
    }
    // Interpolate every other texel from all that traced, and add the parts.
    for (a, r) in rasters.iter().enumerate() {
        let (g, b) = (&groups[a], bias2[a]);
        add_parts(r, g, &roles[a], &parts[a], &mut results[a], spacing, b, &mut stats);
    }
    Sparse { results, stats, built }
}

/// Refinement in one atlas (see the module docs): each check's own indirect
/// light against the sites' interpolation; the texels round those that disagree
/// (and every texel of a group with no site) become [`Role::Refined`]. Returns
/// the interpolation's estimated squared bias per interpolated texel, and the
/// number of checks that disagreed.
fn refine(
    r: &AtlasRaster,
    groups: &Groups,
    roles: &mut [Option<Role>],
    parts: &[Option<(IndirectPart, u64)>],
    direct: &[Option<TexelResult>],
    spacing: u32,
) -> (f32, u64) {
    let tins = groups.tins(r, roles, parts, spacing, |role| role == Role::Site);
    let mut disagree = Vec::new();
    let (mut excess, mut kept) = (0.0f64, 0u64);
    for (i, role) in roles.iter().enumerate() {
        if *role != Some(Role::Check) {
            continue;
        }
        let (Some((own, _)), Some(d)) = (parts[i], &direct[i]) else {
            continue;
        };
        let tin = tins[groups.group_of[i] as usize].as_ref();
        let Some(at) = tin.and_then(|t| t.at(groups.uv[i])) else {
            continue;
        };
        let diff2 = (own.value - at.value).length_squared();
        let noise2 = own.err2 + at.err2;
        let light = (d.value + own.value).length();
        if diff2 > 9.0 * noise2 && diff2 > (REFINE_TOLERANCE * light).powi(2) {
            disagree.push(i);
        } else {
            excess += (diff2 - noise2).max(0.0) as f64;
            kept += 1;
        }
    }
    let w = r.width as i64;
    let reach = spacing as i64 - 1;
    for &i in &disagree {
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        let group = groups.group_of[i];
        for ny in (y - reach).max(0)..=(y + reach).min(r.height as i64 - 1) {
            for nx in (x - reach).max(0)..=(x + reach).min(w - 1) {
                let j = (ny * w + nx) as usize;
                if groups.group_of[j] == group && roles[j] == Some(Role::Interpolated) {
                    roles[j] = Some(Role::Refined);
                }
            }
        }
    }
    // A group none of whose sites traced a finite value traces all its texels.
    for (j, role) in roles.iter_mut().enumerate() {
        if *role == Some(Role::Interpolated) && tins[groups.group_of[j] as usize].is_none() {
            *role = Some(Role::Refined);
        }
    }
    // The checks' squared excess over their noise, where the sites were h
    // apart. Linear interpolation's error grows as h²; the final triangulation
    // holds the checks too (h/√2), so its squared bias is a quarter of that.
    let bias2 = if kept > 0 {
        (0.25 * excess / kept as f64) as f32
    } else {
        0.0
    };
    (bias2, disagree.len() as u64)
}

/// The last step in one atlas: every interpolated texel adds the triangulation's
/// value (and `bias2`), every traced one its own part, and each its part's rays.
#[allow(clippy::too_many_arguments)]
fn add_parts(
    r: &AtlasRaster,
    groups: &Groups,
    roles: &[Option<Role>],
    parts: &[Option<(IndirectPart, u64)>],
    results: &mut [Option<TexelResult>],
    spacing: u32,
    bias2: f32,
    stats: &mut SparseStats,
) {
    let tins = groups.tins(r, roles, parts, spacing, |role| role != Role::Interpolated);
    let interpolated: Vec<(usize, IndirectPart)> = (0..r.texels.len())
        .into_par_iter()
        .with_max_len(r.width.max(1) as usize)
        .filter_map(|i| {
            if roles[i] != Some(Role::Interpolated) {
                return None;
            }
            let tin = tins[groups.group_of[i] as usize].as_ref();
            Some((i, tin.and_then(|t| t.at(groups.uv[i]))?))
        })
        .collect();
    for (i, p) in interpolated {
        if let Some(d) = results[i].as_mut() {
            d.add_part(p.value, p.half, p.l1, 0, bias2);
            stats.interpolated += 1;
        }
    }
    for (i, role) in roles.iter().enumerate() {
        let Some(role) = role else { continue };
        match role {
            Role::Site => stats.sites += 1,
            Role::Check => stats.checks += 1,
            Role::Refined => stats.refined += 1,
            Role::Interpolated => continue,
        }
        // Roles are given to valid texels only.
        if let (Some(d), Some((p, rays))) = (results[i].as_mut(), parts[i]) {
            d.add_part(p.value, p.half, p.l1, rays, 0.0);
        }
    }
}

/// What [`trace`] hands on.
pub struct Sparse {
    /// Every texel's result, direct plus indirect.
    pub results: Results,
    pub stats: SparseStats,
    /// The links it built when none were given (their rays are not in
    /// `results`: the caller counts them).
    pub built: Option<TexelLinks>,
}

/// The indirect part at every texel whose role `want` selects: its part and rays.
fn trace_parts(
    ctx: &Context,
    rasters: &[AtlasRaster],
    starts: &Results,
    roles: &[Vec<Option<Role>>],
    want: impl Fn(Role) -> bool + Sync,
    progress: &dyn Progress,
) -> Vec<Vec<Option<(IndirectPart, u64)>>> {
    let total = roles.iter().flatten().filter(|r| r.is_some_and(&want)).count() as u64;
    driver::run(rasters, "indirect sites", total, progress, |at| {
        roles[at.atlas as usize][at.index].filter(|r| want(*r))?;
        let mut start = starts[at.atlas as usize][at.index]?;
        start.rays = 0;
        let r = ctx.bake_from(start, at.atlas, at.x, at.y);
        Some((IndirectPart::of(&r), r.rays))
    })
}

/// Each valid texel's role: site, check, refined (a texel in no group traces
/// its own) or interpolated (None: no texel, or an invalid one).
fn roles(r: &AtlasRaster, direct: &[Option<TexelResult>], groups: &Groups, spacing: u32) -> Vec<Option<Role>> {
    let (w, h) = (r.width, r.height);
    let mid = spacing / 2;
    let mut seen = vec![false; groups.count];
    let mut out = vec![None; r.texels.len()];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            // Invalid texels (inside geometry) take no part: dilation refills them.
            if !direct[i].is_some_and(|d| d.valid) {
                continue;
            }
            let g = groups.group_of[i];
            if g == NO_GROUP {
                out[i] = Some(Role::Refined);
                continue;
            }
            let inside = |dx: i64, dy: i64| {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                nx >= 0
                    && ny >= 0
                    && nx < w as i64
                    && ny < h as i64
                    && groups.group_of[(ny * w as i64 + nx) as usize] == g
            };
            let boundary = !(inside(-1, 0) && inside(1, 0) && inside(0, -1) && inside(0, 1));
            let first = !std::mem::replace(&mut seen[g as usize], true);
            let grid = x % spacing == 0 && y % spacing == 0;
            let edge = boundary;
            out[i] = Some(if grid || edge || first {
                Role::Site
            } else if x % spacing == mid && y % spacing == mid {
                Role::Check
            } else {
                Role::Interpolated
            });
        }
    }
    out
}

/// An atlas's interpolation groups — its regions of texels that see each other
/// ([`super::links`]): a chart, split wherever a wall stands on it — each
/// texel's sample point in texel space, and each chart's boundary edges.
struct Groups {
    /// Number of groups.
    count: usize,
    /// Group of each texel, [`NO_GROUP`] where none (no texel, invalid, or in
    /// no region).
    group_of: Vec<u32>,
    /// Chart of each group.
    group_chart: Vec<u32>,
    /// Each texel's sample point in texel space.
    uv: Vec<Vec2>,
    /// Per chart, the edges of its triangles that no other triangle of it shares.
    boundary: Vec<Vec<[Vec2; 2]>>,
}

/// Marks a texel in no interpolation group.
const NO_GROUP: u32 = u32::MAX;

impl Groups {
    fn new(r: &AtlasRaster, regions: &[u32]) -> Groups {
        let tc: HashMap<u32, [Vec2; 3]> = r.triangles.iter().map(|t| (t.tri, t.tc)).collect();
        let mut group_of = vec![NO_GROUP; r.texels.len()];
        let mut group_chart = Vec::new();
        let mut dense: HashMap<u32, u32> = HashMap::new();
        let mut uv = vec![Vec2::ZERO; r.texels.len()];
        for (i, t) in r.texels.iter().enumerate() {
            let Some(t) = t else { continue };
            if let Some(c) = tc.get(&t.tri) {
                uv[i] = c[0] * (1.0 - t.b1 - t.b2) + c[1] * t.b1 + c[2] * t.b2;
            }
            // Regions are numbered by their first texel: dense ids in texel order.
            let region = regions.get(i).copied().unwrap_or(super::links::NO_REGION);
            if region != super::links::NO_REGION {
                group_of[i] = *dense.entry(region).or_insert_with(|| {
                    group_chart.push(t.chart);
                    group_chart.len() as u32 - 1
                });
            }
        }
        // Edges keyed by their endpoints' bits: shared edges cancel.
        let mut edges: HashMap<(u32, [u32; 4]), ([Vec2; 2], u32)> = HashMap::new();
        for t in &r.triangles {
            for e in 0..3 {
                let (a, b) = (t.tc[e], t.tc[(e + 1) % 3]);
                let (ka, kb) = ([a.x.to_bits(), a.y.to_bits()], [b.x.to_bits(), b.y.to_bits()]);
                let key = if ka < kb {
                    [ka[0], ka[1], kb[0], kb[1]]
                } else {
                    [kb[0], kb[1], ka[0], ka[1]]
                };
                edges.entry((t.chart, key)).or_insert(([a, b], 0)).1 += 1;
            }
        }
        let mut boundary = vec![Vec::new(); r.charts as usize];
        let mut keyed: Vec<_> = edges.into_iter().filter(|(_, (_, n))| *n == 1).collect();
        // Hash order is not deterministic; the triangulation's insertion order is.
        keyed.sort_unstable_by_key(|((c, k), _)| (*c, *k));
        for ((c, _), (e, _)) in keyed {
            if let Some(b) = boundary.get_mut(c as usize) {
                b.push(e);
            }
        }
        Groups {
            count: group_chart.len(),
            group_of,
            group_chart,
            uv,
            boundary,
        }
    }

    /// Per group, the triangulation of its texels that `use_role` selects and
    /// that traced, within its chart's boundary (None: the group has none).
    fn tins(
        &self,
        r: &AtlasRaster,
        roles: &[Option<Role>],
        parts: &[Option<(IndirectPart, u64)>],
        spacing: u32,
        use_role: impl Fn(Role) -> bool,
    ) -> Vec<Option<Tin>> {
        let mut sites: Vec<Vec<(Vec2, IndirectPart)>> = vec![Vec::new(); self.count];
        for i in 0..r.texels.len() {
            if let (Some(role), Some((p, _))) = (roles[i], parts[i]) {
                let g = self.group_of[i];
                if use_role(role) && p.value.is_finite() && g != NO_GROUP {
                    sites[g as usize].push((self.uv[i], p));
                }
            }
        }
        sites
            .into_par_iter()
            .zip(&self.group_chart)
            .map(|(s, c)| Tin::build(&self.boundary[*c as usize], s, spacing as f32))
            .collect()
    }
}

/// A vertex of a chart's triangulation: a site (its index) or a boundary corner.
#[derive(Debug, Clone, Copy)]
struct Node {
    p: Point2<f64>,
    site: u32,
}

const CORNER: u32 = u32::MAX;

impl HasPosition for Node {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// One chart's constrained Delaunay triangulation, with the value of every
/// vertex (sites their own, corners their joined sites' mean).
struct Tin {
    cdt: ConstrainedDelaunayTriangulation<Node>,
    values: Vec<IndirectPart>,
    /// The sites, for points the triangulation does not cover.
    sites: Vec<(Vec2, IndirectPart)>,
}

impl Tin {
    /// The triangulation of `sites` within the chart's `boundary` (None: no sites),
    /// whose edges are split into pieces no longer than `step` texels so that each
    /// corner lies near the sites it takes its value from. Boundary edges that
    /// would cross an earlier one (a chart whose UVs fold over themselves) are
    /// left out.
    fn build(boundary: &[[Vec2; 2]], sites: Vec<(Vec2, IndirectPart)>, step: f32) -> Option<Tin> {
        if sites.is_empty() {
            return None;
        }
        let mut cdt = ConstrainedDelaunayTriangulation::<Node>::new();
        let point = |v: Vec2| Point2::new(v.x as f64, v.y as f64);
        let mut corners: HashMap<[u32; 2], FixedVertexHandle> = HashMap::new();
        let mut corner = |cdt: &mut ConstrainedDelaunayTriangulation<Node>, v: Vec2| {
            if let Some(h) = corners.get(&[v.x.to_bits(), v.y.to_bits()]) {
                return Some(*h);
            }
            let h = cdt
                .insert(Node {
                    p: point(v),
                    site: CORNER,
                })
                .ok()?;
            corners.insert([v.x.to_bits(), v.y.to_bits()], h);
            Some(h)
        };
        for &[a, b] in boundary {
            let pieces = ((a.distance(b) / step).ceil() as u32).clamp(1, 1 << 16);
            let mut from = corner(&mut cdt, a);
            for k in 1..=pieces {
                let to = corner(
                    &mut cdt,
                    if k == pieces {
                        b
                    } else {
                        a.lerp(b, k as f32 / pieces as f32)
                    },
                );
                if let (Some(ha), Some(hb)) = (from, to)
                    && ha != hb
                {
                    cdt.try_add_constraint(ha, hb);
                }
                from = to;
            }
        }
        for (k, (p, _)) in sites.iter().enumerate() {
            // A site on a corner takes the vertex over; one on a constraint
            // edge splits it.
            let _ = cdt.insert(Node {
                p: point(*p),
                site: k as u32,
            });
        }
        let mut tin = Tin {
            values: vec![IndirectPart::ZERO; cdt.num_vertices()],
            cdt,
            sites,
        };
        tin.resolve_corners(2.0 * step as f64);
        Some(tin)
    }

    /// Values of the vertices: a site's own; a corner's, extrapolated from the
    /// sites it is joined to by a weighted least-squares plane (exact for light
    /// that varies linearly; weights 1/distance; never below 0) when they all lie
    /// within `reach`, or their inverse-distance mean where they are further,
    /// fewer than 3 or collinear; else from
    /// the corners along the boundary that have one; else the mean of the
    /// chart's sites.
    fn resolve_corners(&mut self, reach: f64) {
        let n = self.cdt.num_vertices();
        let mut known = vec![false; n];
        for v in self.cdt.vertices() {
            if v.data().site != CORNER {
                self.values[v.fix().index()] = self.sites[v.data().site as usize].1;
                known[v.fix().index()] = true;
            }
        }
        for round in 0..4 {
            let mut next = Vec::new();
            for v in self.cdt.vertices() {
                let i = v.fix().index();
                if known[i] {
                    continue;
                }
                let p = v.position();
                // (offset, 1/distance, value) of each joined vertex with a value.
                let joined: Vec<(DVec2, f64, IndirectPart)> = v
                    .out_edges()
                    .filter(|e| {
                        let to = e.to();
                        // Round 0: sites; later: corners along the boundary.
                        known[to.fix().index()] && (to.data().site != CORNER || (round > 0 && e.is_constraint_edge()))
                    })
                    .map(|e| {
                        let q = e.to().position();
                        let d = DVec2::new(q.x - p.x, q.y - p.y);
                        (d, 1.0 / d.length().max(1e-6), self.values[e.to().fix().index()])
                    })
                    .collect();
                // A plane extrapolates no further than `reach`: past it (a corner
                // across a wall from its group's sites) a steep gradient would run
                // away.
                let near = joined.iter().all(|j| j.1 * reach >= 1.0);
                let weights = match round {
                    0 if near => plane_weights(&joined).or_else(|| idw_weights(&joined)),
                    _ => idw_weights(&joined),
                };
                if let Some(w) = weights {
                    let mut p = IndirectPart::blend(w.iter().zip(&joined).map(|(w, j)| (*w as f32, j.2)));
                    p.value = p.value.max(Vec3::ZERO);
                    p.half = p.half.max(Vec3::ZERO);
                    next.push((i, p));
                }
            }
            if next.is_empty() {
                break;
            }
            for (i, p) in next {
                self.values[i] = p;
                known[i] = true;
            }
        }
        let mean = {
            let w = 1.0 / self.sites.len() as f32;
            IndirectPart::blend(self.sites.iter().map(|(_, p)| (w, *p)))
        };
        for (i, k) in known.iter().enumerate() {
            if !k {
                self.values[i] = mean;
            }
        }
    }

    /// The interpolated part at texel-space point `p`: barycentric in the face
    /// holding it (linear along an edge it lies on); the nearest site where the
    /// triangulation does not cover it (a chart whose sites are collinear).
    fn at(&self, p: Vec2) -> Option<IndirectPart> {
        let q = Point2::new(p.x as f64, p.y as f64);
        let value = |h: FixedVertexHandle| self.values[h.index()];
        match self.cdt.locate(q) {
            PositionInTriangulation::OnVertex(v) => return Some(value(v)),
            PositionInTriangulation::OnEdge(e) => {
                let [a, b] = self.cdt.directed_edge(e).vertices();
                let (pa, pb) = (a.position(), b.position());
                let (d, l2) = (
                    (pb.x - pa.x, pb.y - pa.y),
                    (pb.x - pa.x).powi(2) + (pb.y - pa.y).powi(2),
                );
                let t = (((q.x - pa.x) * d.0 + (q.y - pa.y) * d.1) / l2.max(1e-300)).clamp(0.0, 1.0);
                return Some(IndirectPart::blend(
                    [(1.0 - t as f32, value(a.fix())), (t as f32, value(b.fix()))].into_iter(),
                ));
            }
            PositionInTriangulation::OnFace(f) => {
                let face = self.cdt.face(f);
                let w = face.barycentric_interpolation(q).map(|w| w.max(0.0));
                let sum: f64 = w.iter().sum();
                if sum > 0.0 && sum.is_finite() {
                    let vs = face.vertices();
                    return Some(IndirectPart::blend(
                        (0..3).map(|k| ((w[k] / sum) as f32, value(vs[k].fix()))),
                    ));
                }
            }
            _ => {}
        }
        self.sites
            .iter()
            .min_by(|a, b| a.0.distance_squared(p).total_cmp(&b.0.distance_squared(p)))
            .map(|s| s.1)
    }
}

/// Inverse-distance weights of `joined` (None: empty).
fn idw_weights(joined: &[(DVec2, f64, IndirectPart)]) -> Option<Vec<f64>> {
    let sum: f64 = joined.iter().map(|j| j.1).sum();
    (sum > 0.0).then(|| joined.iter().map(|j| j.1 / sum).collect())
}

/// Weights αᵢ whose Σ αᵢ·fᵢ is the value at the origin of the plane fitted to
/// values fᵢ at offsets dᵢ by least squares with weights wᵢ (None: fewer than 3
/// points, or nearly collinear ones): αᵢ = wᵢ · e₀ᵀ(AᵀWA)⁻¹ (1, dᵢ).
fn plane_weights(joined: &[(DVec2, f64, IndirectPart)]) -> Option<Vec<f64>> {
    if joined.len() < 3 {
        return None;
    }
    let mut m = DMat3::ZERO;
    for (d, w, _) in joined {
        let a = DVec3::new(1.0, d.x, d.y);
        m += DMat3::from_cols(a * a.x, a * a.y, a * a.z) * *w;
    }
    // Conditioning: det ≤ the product of the diagonal (Hadamard, m is positive
    // semi-definite), with equality for well-spread points and 0 for collinear.
    let diag = m.x_axis.x * m.y_axis.y * m.z_axis.z;
    // (Not a number fails too.)
    if m.determinant().partial_cmp(&(1e-3 * diag)) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let row = m.inverse().row(0);
    Some(
        joined
            .iter()
            .map(|(d, w, _)| w * row.dot(DVec3::new(1.0, d.x, d.y)))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(v: f32) -> IndirectPart {
        IndirectPart {
            value: Vec3::splat(v),
            half: Vec3::splat(v),
            l1: L1::ZERO,
            err2: 0.0,
        }
    }

    #[test]
    fn site_samples_keep_the_indirect_budget() {
        // spacing²/2 × samples, even: sites and checks (2 per spacing² texels)
        // trace as many indirect paths as every texel would.
        assert_eq!(site_samples(64, 2), 128);
        assert_eq!(site_samples(64, 3), 288);
        assert_eq!(site_samples(1, 3), 6);
        assert_eq!(site_samples(1, 2), 2);
    }

    #[test]
    fn a_linear_field_is_reproduced_inside_a_chart() {
        // A 10×10 square chart, sites on a 3-texel grid carrying v = x + 2y:
        // barycentric interpolation between sites, and corners' plane fits, are
        // exact for it everywhere inside.
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 10.0),
            Vec2::new(0.0, 10.0),
        ];
        let boundary: Vec<[Vec2; 2]> = (0..4).map(|i| [sq[i], sq[(i + 1) % 4]]).collect();
        let f = |p: Vec2| p.x + 2.0 * p.y;
        let mut sites = Vec::new();
        for y in 0..4 {
            for x in 0..4 {
                let p = Vec2::new(0.5 + 3.0 * x as f32, 0.5 + 3.0 * y as f32);
                sites.push((p, part(f(p))));
            }
        }
        let tin = Tin::build(&boundary, sites, 3.0).unwrap();
        for y in 0..10 {
            for x in 0..10 {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let got = tin.at(p).unwrap().value.x;
                // Everywhere: corners extrapolate the plane exactly (f32 rounding).
                assert!((got - f(p)).abs() < 1e-3 * f(p).max(1.0), "{p}: {got} vs {}", f(p));
            }
        }
    }

    #[test]
    fn a_notch_is_not_interpolated_across() {
        // A U-shaped chart: two 2-wide arms (x 0..2 and 8..10, y 0..10) joined by a
        // bar at y 8..10. The left arm's sites hold 1, the right arm's and the
        // bar's 5. A point low in the left arm, right next to the notch, reads
        // only its arm: with the boundary as constraints no face spans the notch.
        let poly = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 8.0),
            Vec2::new(8.0, 8.0),
            Vec2::new(8.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 10.0),
            Vec2::new(0.0, 10.0),
        ];
        let boundary: Vec<[Vec2; 2]> = (0..8).map(|i| [poly[i], poly[(i + 1) % 8]]).collect();
        let mut sites = Vec::new();
        for y in [0.5f32, 3.5, 6.5] {
            sites.push((Vec2::new(0.5, y), part(1.0)));
            sites.push((Vec2::new(1.5, y), part(1.0)));
            sites.push((Vec2::new(8.5, y), part(5.0)));
            sites.push((Vec2::new(9.5, y), part(5.0)));
        }
        for x in [0.5f32, 3.5, 6.5, 9.5] {
            sites.push((Vec2::new(x, 9.5), part(5.0)));
        }
        let tin = Tin::build(&boundary, sites.clone(), 3.0).unwrap();
        for y in [1.0f32, 2.0, 3.0, 4.0] {
            let got = tin.at(Vec2::new(1.9, y)).unwrap().value.x;
            assert!((got - 1.0).abs() < 1e-4, "left arm at y {y}: {got}");
            let got = tin.at(Vec2::new(8.1, y)).unwrap().value.x;
            assert!((got - 5.0).abs() < 1e-4, "right arm at y {y}: {got}");
        }
        // Without the constraints the same sites interpolate across the notch.
        let open = Tin::build(&[], sites, 3.0).unwrap();
        let got = open.at(Vec2::new(1.9, 3.0)).unwrap().value.x;
        assert!(got > 1.1, "unconstrained: {got}");
    }
}
