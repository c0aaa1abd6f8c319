//! Which neighbouring texels of a chart see each other, and the regions they
//! form: the light map's own notion of "the same surface, the same side of every
//! wall", read by the radiance cache ([`super::cache`]) and the denoiser
//! ([`super::denoise`]) before they mix texels.
//!
//! A chart is not enough: a floor that runs under a wall thinner than a texel is
//! one chart, and its texels just inside and just outside the wall are
//! neighbours. So each texel's sample point (after unocclusion, lifted off the
//! surface by [`LIFT`] of a texel) is joined by one ray to each of its 8
//! neighbours' in the same chart (4 rays per texel: each pair once), and a
//! region is a connected set of valid texels joined by clear rays (union–find;
//! Godot's and Unity's bakers rely on seams and texel validity alone, and leak
//! light along such walls).

use super::integrate::TexelResult;
use crate::texel::raster::AtlasRaster;
use crate::trace::Tracer;
use glam::Vec3;
use rayon::prelude::*;

/// Sample points are lifted off their surface by this fraction of a texel before
/// the rays between them: robust on curved charts (a chord between two texels of
/// a sphere dips below it by d²/8R), low enough that a wall standing on a floor
/// still cuts the ray.
pub const LIFT: f32 = 0.05;

/// A traced texel's sample point lifted off its surface by [`LIFT`] of its
/// texel size `texel_size` (along its shading normal).
pub fn lifted(x: &TexelResult, texel_size: f32) -> Vec3 {
    let (p, n) = x.point();
    p + n * (LIFT * texel_size)
}

/// Link bits of a texel to the neighbours that follow it in texel order.
pub const RIGHT: u8 = 1;
pub const DOWN_LEFT: u8 = 2;
pub const DOWN: u8 = 4;
pub const DOWN_RIGHT: u8 = 8;

/// Marks a texel that belongs to no region (not covered, or invalid).
pub const NO_REGION: u32 = u32::MAX;

/// One atlas's links.
pub struct AtlasLinks {
    pub width: u32,
    /// Each texel's lifted sample point.
    pub points: Vec<Vec3>,
    /// RIGHT | DOWN_LEFT | DOWN | DOWN_RIGHT: the following neighbours it sees.
    pub bits: Vec<u8>,
    /// Region of each valid texel (the smallest texel index in it), [`NO_REGION`]
    /// elsewhere.
    pub regions: Vec<u32>,
}

/// The links of every atlas.
pub struct TexelLinks {
    pub atlases: Vec<AtlasLinks>,
    /// Rays traced to build them.
    pub rays: u64,
}

impl TexelLinks {
    /// Link the texels of `rasters` by their traced results' sample points.
    pub fn build(rasters: &[AtlasRaster], results: &[Vec<Option<TexelResult>>], tracer: &Tracer) -> TexelLinks {
        let mut rays = 0;
        let atlases = rasters
            .iter()
            .zip(results)
            .map(|(r, res)| {
                let points: Vec<Vec3> = r
                    .texels
                    .iter()
                    .zip(res)
                    .map(|(t, x)| match (t, x) {
                        (Some(t), Some(x)) => lifted(x, t.texel_size),
                        _ => Vec3::ZERO,
                    })
                    .collect();
                let (bits, n) = link_bits(r, &points, tracer);
                rays += n;
                let regions = regions(r, res, &bits);
                AtlasLinks {
                    width: r.width,
                    points,
                    bits,
                    regions,
                }
            })
            .collect();
        TexelLinks { atlases, rays }
    }
}

impl AtlasLinks {
    /// Whether the sample points of neighbouring texels a and b, (x, y) each, see
    /// each other.
    pub fn linked(&self, a: (i64, i64), b: (i64, i64)) -> bool {
        // The earlier texel in texel order holds the bit.
        let (first, second) = if (a.1, a.0) < (b.1, b.0) { (a, b) } else { (b, a) };
        let bit = match (second.0 - first.0, second.1 - first.1) {
            (1, 0) => RIGHT,
            (-1, 1) => DOWN_LEFT,
            (0, 1) => DOWN,
            (1, 1) => DOWN_RIGHT,
            _ => return false,
        };
        self.bits[(first.1 as usize) * self.width as usize + first.0 as usize] & bit != 0
    }
}

/// The following neighbours in texel order, with their link bits.
const FOLLOWING: [(i64, i64, u8); 4] = [(1, 0, RIGHT), (-1, 1, DOWN_LEFT), (0, 1, DOWN), (1, 1, DOWN_RIGHT)];

/// The link bits of every texel of an atlas, and the rays traced: one from its
/// sample point to each following neighbour's in the same chart.
fn link_bits(r: &AtlasRaster, points: &[Vec3], tracer: &Tracer) -> (Vec<u8>, u64) {
    let (w, h) = (r.width as i64, r.height as i64);
    let linked: Vec<(u8, u64)> = (0..r.texels.len())
        .into_par_iter()
        .with_max_len(r.width.max(1) as usize)
        .map(|i| {
            let Some(t) = r.texels[i] else { return (0, 0) };
            let (x, y) = ((i as i64) % w, (i as i64) / w);
            let (mut bits, mut rays) = (0, 0);
            for (dx, dy, bit) in FOLLOWING {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || nx >= w || ny >= h {
                    continue;
                }
                let j = (ny * w + nx) as usize;
                if r.texels[j].is_some_and(|u| u.chart == t.chart) {
                    rays += 1;
                    if !tracer.occluded(points[i], points[j] - points[i], 1.0) {
                        bits |= bit;
                    }
                }
            }
            (bits, rays)
        })
        .collect();
    (linked.iter().map(|l| l.0).collect(), linked.iter().map(|l| l.1).sum())
}

/// Regions: valid texels joined by links (union–find, roots the smallest index,
/// so the labels do not depend on the order of unions).
fn regions(r: &AtlasRaster, res: &[Option<TexelResult>], bits: &[u8]) -> Vec<u32> {
    let w = r.width as i64;
    let valid: Vec<bool> = res.iter().map(|x| x.is_some_and(|x| x.valid)).collect();
    let mut parent: Vec<u32> = (0..res.len() as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    for i in 0..res.len() {
        if !valid[i] {
            continue;
        }
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        for (dx, dy, bit) in FOLLOWING {
            if bits[i] & bit == 0 {
                continue;
            }
            let j = ((y + dy) * w + x + dx) as usize;
            if valid[j] {
                let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    (0..res.len())
        .map(|i| {
            if valid[i] {
                find(&mut parent, i as u32)
            } else {
                NO_REGION
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texel::raster::TexelSample;

    /// A 6×1 strip of one chart, texels 1 apart on a plane, with a wall (a large
    /// triangle at x = 2.9) between texels 2 and 3.
    #[test]
    fn a_wall_between_texels_splits_their_chart_into_two_regions() {
        let texels: Vec<Option<TexelSample>> = (0..6).map(|_| Some(TexelSample::synthetic(0, 0, 1.0))).collect();
        let raster = AtlasRaster {
            width: 6,
            height: 1,
            texels,
            charts: 1,
            overlapping_texels: 0,
            shared_texels: 0,
            triangles: Vec::new(),
        };
        let results: Vec<Option<TexelResult>> = (0..6)
            .map(|x| {
                let p = Vec3::new(x as f32 + 0.5, 0.0, 0.0);
                Some(TexelResult::synthetic(Vec3::ONE, Vec3::ONE, 2, p, Vec3::Z, true))
            })
            .collect();
        let wall = [[
            Vec3::new(2.9, -100.0, -100.0),
            Vec3::new(2.9, 100.0, -100.0),
            Vec3::new(2.9, 0.0, 100.0),
        ]];
        for (tracer, expected) in [
            (Tracer::build_subset(&wall, |_| true), vec![0, 0, 0, 3, 3, 3]),
            (Tracer::build_subset(&[], |_| true), vec![0; 6]),
        ] {
            let links = TexelLinks::build(std::slice::from_ref(&raster), std::slice::from_ref(&results), &tracer);
            assert_eq!(links.atlases[0].regions, expected);
            assert_eq!(links.rays, 5, "one ray per neighbouring pair");
            assert_eq!(links.atlases[0].linked((2, 0), (3, 0)), expected[2] == expected[3]);
        }
    }
}
