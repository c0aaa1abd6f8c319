//! Texel footprints: which triangles of its own chart cover each texel's square,
//! so that a bake can spread its samples over the texel instead of tracing them
//! all from one point (Cycles' bake does the same). A texel then holds the mean
//! over the part of its square its chart covers: a box filter, so contact edges
//! and shadow boundaries are antialiased instead of point-sampled (the lecture's
//! supersampling against aliasing).
//!
//! Layout: compressed rows, `start[i]..start[i + 1]` into `tris`, each entry an
//! index into the raster's [`AtlasRaster::triangles`]. Only light-map rasters
//! are footprinted (their UVs do not repeat, so every placed triangle's texel
//! coordinates are where it lies).

use super::coverage::for_each_covered_texel;
use super::raster::AtlasRaster;
use glam::Vec2;

/// The covering triangles of every texel of one atlas.
pub struct Footprint {
    width: u32,
    start: Vec<u32>,
    tris: Vec<u32>,
    /// Texel-space vertices of each placed triangle, and its geometry id.
    placed: Vec<(u32, [Vec2; 3])>,
}

impl Footprint {
    /// The footprints of `raster`'s texels: every placed triangle of the texel's
    /// chart (the chart of the triangle the texel samples) that overlaps its
    /// square with positive area, in placement order.
    pub fn build(raster: &AtlasRaster) -> Footprint {
        let (w, h) = (raster.width, raster.height);
        let n = raster.texels.len();
        let mut count = vec![0u32; n + 1];
        let each = |f: &mut dyn FnMut(usize, usize)| {
            for (k, pt) in raster.triangles.iter().enumerate() {
                for_each_covered_texel(pt.tc, w, h, |x, y| {
                    let i = (y * w + x) as usize;
                    if raster.texels[i].is_some_and(|t| t.chart == pt.chart) {
                        f(i, k);
                    }
                });
            }
        };
        each(&mut |i, _| count[i + 1] += 1);
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut tris = vec![0u32; count[n] as usize];
        each(&mut |i, k| {
            tris[fill[i] as usize] = k as u32;
            fill[i] += 1;
        });
        Footprint {
            width: w,
            start: count,
            tris,
            placed: raster.triangles.iter().map(|t| (t.tri, t.tc)).collect(),
        }
    }

    /// The triangle (geometry id) and barycentrics (b1, b2) under the point
    /// (x + u₀, y + u₁) of texel (x, y), among the texel's footprint; None where
    /// the point lies outside its chart.
    #[inline]
    pub fn locate(&self, x: u32, y: u32, u: [f32; 2]) -> Option<(u32, f32, f32)> {
        let i = (y * self.width + x) as usize;
        let q = Vec2::new(x as f32 + u[0], y as f32 + u[1]);
        for &k in &self.tris[self.start[i] as usize..self.start[i + 1] as usize] {
            let (tri, t) = self.placed[k as usize];
            // Barycentrics from signed areas; inside when all three are ≥ 0.
            let area = (t[1] - t[0]).perp_dot(t[2] - t[0]);
            if area == 0.0 {
                continue;
            }
            let d = q - t[0];
            let b1 = d.perp_dot(t[2] - t[0]) / area;
            let b2 = (t[1] - t[0]).perp_dot(d) / area;
            if b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 {
                return Some((tri, b1, b2));
            }
        }
        None
    }
}
