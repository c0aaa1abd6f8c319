//! Light-map layout quality, measured on the texels the bake uses.
//!
//! - L2 stretch (Sander, Snyder, Gortler, Hoppe, "Texture Mapping Progressive
//!   Meshes", SIGGRAPH 2001): per triangle, with S_s = ∂q/∂s and S_t = ∂q/∂t of the
//!   map from atlas texels to world space, L2 = √((|S_s|² + |S_t|²)/2). It is
//!   normalised by the layout's mean density, so an isometric layout at any scale
//!   gives 1. `stretch_mean` is Sander's area-weighted RMS over the whole layout,
//!   `stretch_max` the worst triangle.
//! - Density per chart, in texels per world unit: √(texel area / world area).
//!   `density_spread` = max / min over charts.
//! - `padding_texels`: the fewest empty texels between two charts (Chebyshev),
//!   searched up to 8 texels; `overlaps`: texels covered by two charts.

use crate::texel::coverage::texel_coords;
use crate::texel::geometry::{Geometry, UvSet};
use crate::texel::placement::Placement;
use crate::texel::raster::{AtlasRaster, charts_of};

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct LayoutQuality {
    pub charts: u64,
    /// Covered texels / atlas texels, in percent.
    pub utilization_percent: f64,
    pub stretch_mean: f64,
    pub stretch_max: f64,
    /// Texels per world unit over charts: min, max, and their ratio.
    pub density_min: f64,
    pub density_max: f64,
    pub density_spread: f64,
    /// Fewest empty texels between two charts (8 means 8 or more).
    pub padding_texels: u32,
    /// Texels covered by two charts.
    pub overlaps: u64,
}

pub fn measure(
    geom: &Geometry,
    by_instance: &[Vec<u32>],
    placements: &[Placement],
    rasters: &[AtlasRaster],
) -> LayoutQuality {
    let scale = geom.frame.scale;
    let (mut uv_total, mut world_total) = (0.0f64, 0.0f64);
    let mut tris: Vec<(f64, f64, f64)> = Vec::new(); // (world area, texel area, L2² unnormalised)
    let mut chart_area: Vec<(f64, f64)> = Vec::new();
    for pl in placements {
        let r = &rasters[pl.atlas as usize];
        let list = &by_instance[pl.instance as usize];
        let charts = charts_of(geom, UvSet::Lightmap, list);
        let base = chart_area.len();
        let n_charts = charts.iter().copied().max().map_or(0, |m| m as usize + 1);
        chart_area.resize(base + n_charts, (0.0, 0.0));
        for (k, &t) in list.iter().enumerate() {
            let Some(st) = texel_coords(geom, UvSet::Lightmap, t as usize, pl.scale_offset, r.width, r.height) else {
                continue;
            };
            let q = geom.positions[t as usize].map(|p| p.as_dvec3() * scale);
            let (s, tt) = (st.map(|v| v.x as f64), st.map(|v| v.y as f64));
            let a_uv = ((s[1] - s[0]) * (tt[2] - tt[0]) - (s[2] - s[0]) * (tt[1] - tt[0])) / 2.0;
            let a_w = 0.5 * (q[1] - q[0]).cross(q[2] - q[0]).length();
            if a_uv.abs() < 1e-12 || a_w <= 0.0 {
                continue;
            }
            let ss = (q[0] * (tt[1] - tt[2]) + q[1] * (tt[2] - tt[0]) + q[2] * (tt[0] - tt[1])) / (2.0 * a_uv);
            let sv = (q[0] * (s[2] - s[1]) + q[1] * (s[0] - s[2]) + q[2] * (s[1] - s[0])) / (2.0 * a_uv);
            let l2sq = (ss.length_squared() + sv.length_squared()) / 2.0;
            tris.push((a_w, a_uv.abs(), l2sq));
            uv_total += a_uv.abs();
            world_total += a_w;
            let c = &mut chart_area[base + charts[k] as usize];
            c.0 += a_uv.abs();
            c.1 += a_w;
        }
    }
    let mut q = LayoutQuality::default();
    if world_total > 0.0 {
        // Normalise: an isometric map at the mean density has S_s, S_t of length 1/density.
        let norm = uv_total / world_total; // density²
        q.stretch_mean = (tris.iter().map(|(w, _, l)| w * l).sum::<f64>() / world_total * norm).sqrt();
        q.stretch_max = tris.iter().map(|(_, _, l)| (l * norm).sqrt()).fold(0.0, f64::max);
        let d: Vec<f64> = chart_area
            .iter()
            .filter(|c| c.1 > 0.0)
            .map(|(uv, w)| (uv / w).sqrt())
            .collect();
        q.density_min = d.iter().copied().fold(f64::MAX, f64::min);
        q.density_max = d.iter().copied().fold(0.0, f64::max);
        q.density_spread = if q.density_min > 0.0 {
            q.density_max / q.density_min
        } else {
            0.0
        };
    }
    q.charts = chart_area.len() as u64;
    let (mut covered, mut total) = (0u64, 0u64);
    q.padding_texels = 8;
    for r in rasters {
        total += (r.width * r.height) as u64;
        covered += r.texels.iter().filter(|t| t.is_some()).count() as u64;
        q.overlaps += (r.shared_texels + r.overlapping_texels) as u64;
        q.padding_texels = q.padding_texels.min(min_gap(r, 8));
    }
    q.utilization_percent = if total > 0 {
        100.0 * covered as f64 / total as f64
    } else {
        0.0
    };
    q
}

/// Fewest empty texels (Chebyshev) between texels of different charts, up to `limit`.
fn min_gap(r: &AtlasRaster, limit: u32) -> u32 {
    let (w, h) = (r.width as i64, r.height as i64);
    let chart = |x: i64, y: i64| r.texels[(y * w + x) as usize].map(|t| t.chart);
    let mut best = limit;
    for y in 0..h {
        for x in 0..w {
            let Some(c) = chart(x, y) else { continue };
            // Only chart-border texels can be nearest to another chart.
            let inside = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().all(|&(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                nx >= 0 && ny >= 0 && nx < w && ny < h && chart(nx, ny) == Some(c)
            });
            if inside {
                continue;
            }
            // Only look forward (half the window): each pair is seen once.
            for d in 1..=best as i64 {
                let mut hit = false;
                for dy in 0..=d {
                    for dx in -d..=d {
                        if dy.abs().max(dx.abs()) != d || (dy == 0 && dx <= 0) {
                            continue;
                        }
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny >= h || nx >= w {
                            continue;
                        }
                        if chart(nx, ny).is_some_and(|o| o != c) {
                            hit = true;
                        }
                    }
                }
                if hit {
                    best = best.min(d as u32 - 1);
                    break;
                }
            }
        }
    }
    best
}
