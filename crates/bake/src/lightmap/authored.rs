//! Light-map atlas layout from authored TEXCOORD_1.
//!
//! The authored layout is kept exactly: the first instance of each mesh lands in
//! atlas 0 with the identity `scale_offset`. A mesh drawn by several nodes needs one
//! region per instance, so each further instance — and any mesh whose authored
//! texels collide with another mesh's — gets a copy of its layout moved by a whole
//! number of texels (same density, identical texel coverage) into free space of
//! atlas 0 or of further atlases. `scale_offset` maps TEXCOORD_1 into the atlas:
//! atlas uv = TEXCOORD_1 × (sx, sy) + (ox, oy).

use crate::BakeError;
use crate::texel::coverage::{for_each_covered_texel, texel_coords};
use crate::texel::geometry::{Geometry, UvSet};
use crate::texel::placement::{IDENTITY, Placement};
use glam::Vec2;
use kiln_scene::Scene;

pub struct Layout {
    pub placements: Vec<Placement>,
    pub atlases: u32,
    /// Instances whose layout was copied to a new region.
    pub relocated: usize,
    /// Instances whose authored layout had to move but is larger than an atlas
    /// with padding (they get no placement; the caller repacks them).
    pub unplaced: Vec<u32>,
}

struct Page {
    occupied: Vec<bool>,
}

/// Lay out every instance that has triangles. `by_instance[i]` lists instance `i`'s
/// bake triangles; every one of them has TEXCOORD_1 (meshes without it are
/// unwrapped first, see [`super::unwrap`]).
pub fn layout(
    scene: &Scene,
    geom: &Geometry,
    by_instance: &[Vec<u32>],
    res: u32,
    padding: u32,
) -> Result<Layout, BakeError> {
    let n = (res * res) as usize;
    let mut pages = vec![Page {
        occupied: vec![false; n],
    }];
    let mut first_of_mesh = vec![true; scene.meshes.len()];
    let mut placements = Vec::new();
    let mut relocated = 0;
    let mut unplaced = Vec::new();
    for (ii, tris) in by_instance.iter().enumerate() {
        if tris.is_empty() {
            continue;
        }
        let mesh = scene.instances[ii].mesh;
        let Some((mask, outside)) = identity_mask(geom, tris, res) else {
            // Wider than a page: it cannot be placed whole (and is repacked).
            first_of_mesh[mesh] = false;
            unplaced.push(ii as u32);
            continue;
        };
        if mask.is_empty() {
            continue;
        }
        let identity_ok = first_of_mesh[mesh]
            && !outside
            && mask
                .iter()
                .all(|&(x, y)| !pages[0].occupied[(y * res as i64 + x) as usize]);
        first_of_mesh[mesh] = false;
        let (atlas, dx, dy) = if identity_ok {
            (0u32, 0i64, 0i64)
        } else {
            relocated += 1;
            match free_region(&mut pages, &mask, res, padding) {
                Some(r) => r,
                None => {
                    unplaced.push(ii as u32);
                    continue;
                }
            }
        };
        let page = &mut pages[atlas as usize];
        for &(x, y) in &mask {
            let (x, y) = (x + dx, y + dy);
            if (0..res as i64).contains(&x) && (0..res as i64).contains(&y) {
                page.occupied[(y * res as i64 + x) as usize] = true;
            }
        }
        placements.push(Placement {
            instance: ii as u32,
            atlas,
            scale_offset: [1.0, 1.0, dx as f32 / res as f32, dy as f32 / res as f32],
        });
    }
    Ok(Layout {
        placements,
        atlases: pages.len() as u32,
        relocated,
        unplaced,
    })
}

/// Texels an instance covers with the identity transform (of the unclipped
/// layout, in a frame large enough for any offset), sorted, and whether any of
/// its uvs lie outside [0, 1]. None when the layout spans more than a page: it
/// cannot be placed whole, and is not rasterised (a stray uv of 10⁶ would
/// otherwise cover 10¹⁵ texels).
fn identity_mask(geom: &Geometry, tris: &[u32], res: u32) -> Option<(Vec<(i64, i64)>, bool)> {
    let mut mask = Vec::new();
    let mut outside = false;
    let (mut span_lo, mut span_hi) = (Vec2::splat(f32::MAX), Vec2::splat(f32::MIN));
    for &t in tris {
        let uv = geom.uv1[t as usize].expect("authored layouts have TEXCOORD_1");
        outside |= uv.iter().any(|u| u.x < 0.0 || u.y < 0.0 || u.x > 1.0 || u.y > 1.0);
        let tc = texel_coords(geom, UvSet::Lightmap, t as usize, IDENTITY, res, res)
            .expect("authored layouts have TEXCOORD_1");
        span_lo = span_lo.min(tc[0].min(tc[1]).min(tc[2]));
        span_hi = span_hi.max(tc[0].max(tc[1]).max(tc[2]));
        if (span_hi - span_lo).max_element() > res as f32 + 2.0 || !(span_hi - span_lo).is_finite() {
            return None;
        }
        let lo = tc[0].min(tc[1]).min(tc[2]).floor();
        let shifted = tc.map(|v| v - lo);
        let hi = shifted[0].max(shifted[1]).max(shifted[2]).ceil();
        for_each_covered_texel(shifted, hi.x as u32 + 1, hi.y as u32 + 1, |x, y| {
            mask.push((x as i64 + lo.x as i64, y as i64 + lo.y as i64));
        });
    }
    mask.sort_unstable();
    mask.dedup();
    Some((mask, outside))
}

/// A free region for a moved copy of `mask` with `padding` around it, in the first
/// page that has one (a new page when none has): (page, dx, dy). None when the
/// layout with its padding is larger than a page.
fn free_region(pages: &mut Vec<Page>, mask: &[(i64, i64)], res: u32, padding: u32) -> Option<(u32, i64, i64)> {
    let (x0, y0) = mask
        .iter()
        .fold((i64::MAX, i64::MAX), |(a, b), &(x, y)| (a.min(x), b.min(y)));
    let (x1, y1) = mask
        .iter()
        .fold((i64::MIN, i64::MIN), |(a, b), &(x, y)| (a.max(x), b.max(y)));
    let (rw, rh) = ((x1 - x0 + 1) as u32 + 2 * padding, (y1 - y0 + 1) as u32 + 2 * padding);
    if rw > res || rh > res {
        return None;
    }
    let found = pages
        .iter()
        .enumerate()
        .find_map(|(pi, page)| find_free(&page.occupied, res, rw, rh).map(|(px, py)| (pi, px, py)));
    let (pi, px, py) = found.unwrap_or_else(|| {
        pages.push(Page {
            occupied: vec![false; (res * res) as usize],
        });
        (pages.len() - 1, 0, 0)
    });
    Some((
        pi as u32,
        px as i64 + padding as i64 - x0,
        py as i64 + padding as i64 - y0,
    ))
}

/// First (row-major) position where a `rw`×`rh` rectangle is entirely free, using a
/// summed-area table of the occupancy.
fn find_free(occ: &[bool], res: u32, rw: u32, rh: u32) -> Option<(u32, u32)> {
    let r = res as usize;
    let s = r + 1;
    let mut sat = vec![0u32; s * s];
    for y in 0..r {
        let mut row = 0u32;
        for x in 0..r {
            row += occ[y * r + x] as u32;
            sat[(y + 1) * s + x + 1] = sat[y * s + x + 1] + row;
        }
    }
    let (rw, rh) = (rw as usize, rh as usize);
    for y in 0..=(r - rh) {
        for x in 0..=(r - rw) {
            let sum = sat[(y + rh) * s + x + rw] + sat[y * s + x] - sat[y * s + x + rw] - sat[(y + rh) * s + x];
            if sum == 0 {
                return Some((x as u32, y as u32));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_space_search_skips_occupied_texels() {
        let res = 8u32;
        let mut occ = vec![false; 64];
        for y in 0..4 {
            for x in 0..4 {
                occ[y * 8 + x] = true;
            }
        }
        assert_eq!(find_free(&occ, res, 4, 4), Some((4, 0)));
        assert_eq!(find_free(&occ, res, 8, 4), Some((0, 4)));
        assert_eq!(find_free(&occ, res, 8, 5), None);
    }
}
