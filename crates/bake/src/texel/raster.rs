//! UV-space rasterization: which triangle, and where on it, each texel samples,
//! for any UV set (light maps read TEXCOORD_1, normal maps TEXCOORD_0).
//!
//! Every texel a triangle covers ([`super::coverage`], conservative) is baked. The
//! sample point is the texel centre when it lies inside the triangle, otherwise
//! the closest point of the triangle to the centre, so it always lies on the
//! surface. Where several triangles cover one texel, one whose interior holds the
//! centre wins, else the nearest; ties go to the earlier triangle, so the result
//! is deterministic.
//!
//! Material UVs (TEXCOORD_0) repeat, as glTF's default sampler wraps them: a
//! triangle whose uvs lie outside [0, 1]² (DamagedHelmet's v runs 1..2) is
//! rasterized once per whole tile it overlaps, shifted into the map, so every
//! texel the runtime samples through the wrap is baked. Light-map UVs do not
//! repeat (authored layouts outside [0, 1] are moved, see `lightmap::authored`).

use super::coverage::{closest_point_barycentric, for_each_covered_texel, texel_coords};
use super::geometry::{Geometry, UvSet};
use super::placement::Placement;
use glam::Vec2;

/// Where one texel samples the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TexelSample {
    pub tri: u32,
    pub b1: f32,
    pub b2: f32,
    /// Chart (UV island) id, unique within the atlas.
    pub chart: u32,
    /// World (bake-frame) length of one texel edge on this triangle.
    pub texel_size: f32,
    /// The whole-tile offset the triangle's uvs were shifted by to land on this
    /// texel (material UVs repeat; always (0, 0) for light maps): the texel samples
    /// uv − tile.
    pub tile: [i32; 2],
    /// Squared texel-space distance from the texel centre to the sample point (0 = inside).
    dist2: f32,
}

impl TexelSample {
    /// The sample point is the texel's centre (inside the triangle).
    pub fn at_centre(&self) -> bool {
        self.dist2 == 0.0
    }

    /// A texel sample on triangle `tri` of `chart`, for tests of later stages.
    #[cfg(test)]
    pub(crate) fn synthetic(tri: u32, chart: u32, texel_size: f32) -> TexelSample {
        TexelSample {
            tri,
            b1: 1.0 / 3.0,
            b2: 1.0 / 3.0,
            chart,
            texel_size,
            tile: [0, 0],
            dist2: 0.0,
        }
    }
}

/// The rasterized texels of one atlas.
pub struct AtlasRaster {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<Option<TexelSample>>,
    pub charts: u32,
    /// Texels whose centre lies inside triangles of two different charts: overlapping UVs.
    pub overlapping_texels: usize,
    /// Texels touched (conservatively) by triangles of two different charts: charts
    /// closer than a texel. Zero for every layout Kiln generates.
    pub shared_texels: usize,
    /// Every triangle placed in this atlas, in placement order (the radiance
    /// cache finds a hit's texels by it).
    pub triangles: Vec<PlacedTriangle>,
}

/// One triangle as the rasterizer placed it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedTriangle {
    pub tri: u32,
    pub chart: u32,
    /// Texel-space coordinates of its vertices (before any material-UV tile shift).
    pub tc: [Vec2; 3],
    /// World (bake-frame) length of one texel edge on it.
    pub texel_size: f32,
}

/// Union–find over a placement's triangles: two triangles belong to one chart when
/// they share an edge whose two `set` UV endpoints are identical.
pub fn charts_of(geom: &Geometry, set: UvSet, tris: &[u32]) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..tris.len() as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    let mut edges: std::collections::HashMap<(u32, [u32; 2], [u32; 2]), u32> = std::collections::HashMap::new();
    for (k, &t) in tris.iter().enumerate() {
        let Some(uv) = geom.uv(set, t as usize) else {
            continue;
        };
        let prim = geom.source[t as usize].primitive;
        for e in 0..3 {
            let a = [uv[e].x.to_bits(), uv[e].y.to_bits()];
            let b = [uv[(e + 1) % 3].x.to_bits(), uv[(e + 1) % 3].y.to_bits()];
            let key = if a < b { (prim, a, b) } else { (prim, b, a) };
            match edges.get(&key) {
                Some(&other) => {
                    let (ra, rb) = (find(&mut parent, k as u32), find(&mut parent, other));
                    if ra != rb {
                        parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
                None => {
                    edges.insert(key, k as u32);
                }
            }
        }
    }
    // Dense chart ids in order of first appearance.
    let mut remap = std::collections::HashMap::new();
    (0..tris.len() as u32)
        .map(|k| {
            let r = find(&mut parent, k);
            let n = remap.len() as u32;
            *remap.entry(r).or_insert(n)
        })
        .collect()
}

/// Most tiles one triangle is repeated over (a triangle spanning more than this
/// many whole uv tiles per axis is clipped to the first ones).
const MAX_TILES: i32 = 8;

/// The whole-tile offsets at which a triangle (in texel coordinates of a `w`×`h`
/// map) overlaps the map: just (0, 0) for light-map UVs, every tile its bounds
/// touch for material UVs (they repeat).
fn tiles(set: UvSet, tc: [Vec2; 3], w: u32, h: u32) -> Vec<[i32; 2]> {
    if set == UvSet::Lightmap {
        return vec![[0, 0]];
    }
    let lo = tc[0].min(tc[1]).min(tc[2]) / Vec2::new(w as f32, h as f32);
    let hi = tc[0].max(tc[1]).max(tc[2]) / Vec2::new(w as f32, h as f32);
    if !(lo.is_finite() && hi.is_finite()) {
        return Vec::new();
    }
    let range = |l: f32, h: f32| {
        let a = l.floor() as i32;
        let b = ((h.ceil() as i32) - 1).max(a).min(a + MAX_TILES - 1);
        a..=b
    };
    range(lo.y, hi.y)
        .flat_map(|ty| range(lo.x, hi.x).map(move |tx| [tx, ty]))
        .collect()
}

/// Rasterize every triangle placed into atlas `atlas`, by its `set` UVs.
pub fn rasterize(
    geom: &Geometry,
    set: UvSet,
    by_instance: &[Vec<u32>],
    placements: &[Placement],
    atlas: u32,
    w: u32,
    h: u32,
) -> AtlasRaster {
    let mut texels: Vec<Option<TexelSample>> = vec![None; (w * h) as usize];
    let mut chart_base = 0u32;
    let mut overlapping = vec![false; (w * h) as usize];
    let mut first_chart = vec![u32::MAX; (w * h) as usize];
    let mut shared = vec![false; (w * h) as usize];
    let mut triangles = Vec::new();
    for pl in placements.iter().filter(|p| p.atlas == atlas) {
        let tris = &by_instance[pl.instance as usize];
        let charts = charts_of(geom, set, tris);
        let n_charts = charts.iter().copied().max().map_or(0, |m| m + 1);
        for (k, &tri) in tris.iter().enumerate() {
            let Some(tc) = texel_coords(geom, set, tri as usize, pl.scale_offset, w, h) else {
                continue;
            };
            let texel_area = 0.5 * (tc[1] - tc[0]).perp_dot(tc[2] - tc[0]).abs();
            let texel_size = (geom.area[tri as usize] / texel_area).sqrt();
            let chart = chart_base + charts[k];
            triangles.push(PlacedTriangle {
                tri,
                chart,
                tc,
                texel_size,
            });
            for tile in tiles(set, tc, w, h) {
                let tc = tc.map(|v| v - Vec2::new((tile[0] * w as i32) as f32, (tile[1] * h as i32) as f32));
                for_each_covered_texel(tc, w, h, |x, y| {
                    let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                    let (b1, b2, dist2) = closest_point_barycentric(tc, centre);
                    let i = (y * w + x) as usize;
                    match first_chart[i] {
                        u32::MAX => first_chart[i] = chart,
                        c if c != chart => shared[i] = true,
                        _ => {}
                    }
                    let cand = TexelSample {
                        tri,
                        b1,
                        b2,
                        chart,
                        texel_size,
                        tile,
                        dist2,
                    };
                    match &texels[i] {
                        Some(cur) if cur.dist2 <= dist2 => {
                            if cur.dist2 == 0.0 && dist2 == 0.0 && cur.chart != chart {
                                overlapping[i] = true;
                            }
                        }
                        _ => texels[i] = Some(cand),
                    }
                });
            }
        }
        chart_base += n_charts;
    }
    let overlapping_texels = overlapping.iter().filter(|&&o| o).count();
    let shared_texels = shared.iter().filter(|&&o| o).count();
    AtlasRaster {
        width: w,
        height: h,
        texels,
        charts: chart_base,
        overlapping_texels,
        shared_texels,
        triangles,
    }
}
