//! Dilation: every texel without a valid sample (gutters, invalid texels) takes
//! the value of the nearest valid texel of its own chart, so bilinear filtering
//! never pulls black or a neighbouring chart's light across a chart border.
//!
//! 1. Each gutter texel joins the chart of its nearest covered texel.
//! 2. Each texel without a valid value copies the nearest valid texel of its chart.
//!
//! "Nearest" is Euclidean, found by propagating nearest-source coordinates in
//! forward and backward raster sweeps (Grevera, "The 'dead reckoning' signed
//! distance transform", CVIU 95, 2004) repeated until nothing changes; a texel
//! only takes a neighbour's source inside the same region, so propagation never
//! jumps a chart.

/// For every texel, the index of the nearest texel for which `is_source` holds,
/// reached through texels of the same region (`region(i) == region(j)`).
/// `u32::MAX` where no source is reachable.
pub fn nearest_source(
    w: usize,
    h: usize,
    is_source: impl Fn(usize) -> bool,
    region: impl Fn(usize) -> u32,
) -> Vec<u32> {
    // Sources as (x, y), so the sweeps compare distances without dividing
    // indices by the width (four divisions per neighbour were most of the
    // stage's time; one per texel that is not a source remains).
    const NONE: (i32, i32) = (i32::MIN, i32::MIN);
    let n = w * h;
    let mut src: Vec<(i32, i32)> = (0..n)
        .map(|i| {
            if is_source(i) {
                ((i % w) as i32, (i / w) as i32)
            } else {
                NONE
            }
        })
        .collect();
    let regions: Vec<u32> = (0..n).map(region).collect();
    // Each texel's squared distance to its source so far (0 at sources, MAX
    // with none), kept beside it so a candidate is compared without
    // recomputing the incumbent's distance, and sources, which nothing can
    // beat, are passed over.
    let mut best: Vec<i64> = src.iter().map(|&s| if s == NONE { i64::MAX } else { 0 }).collect();
    let forward: [(i64, i64); 4] = [(-1, -1), (0, -1), (1, -1), (-1, 0)];
    let backward: [(i64, i64); 4] = [(1, 1), (0, 1), (-1, 1), (1, 0)];
    let (wi, hi) = (w as i64, h as i64);
    // Bounded: each pass pair fixes sources for convex regions; odd shapes need a few more.
    for _ in 0..64 {
        let mut changed = false;
        for (offsets, rev) in [(&forward, false), (&backward, true)] {
            for k in 0..n {
                let i = if rev { n - 1 - k } else { k };
                if best[i] == 0 {
                    continue;
                }
                let (x, y) = ((i % w) as i64, (i / w) as i64);
                let r = regions[i];
                for &(dx, dy) in offsets.iter() {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= wi || ny >= hi {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    let s = src[j];
                    if s == NONE || regions[j] != r {
                        continue;
                    }
                    let (ex, ey) = (x - s.0 as i64, y - s.1 as i64);
                    let d = ex * ex + ey * ey;
                    if d < best[i] {
                        best[i] = d;
                        src[i] = s;
                        changed = true;
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    src.iter()
        .map(|&s| {
            if s == NONE {
                u32::MAX
            } else {
                s.1 as u32 * w as u32 + s.0 as u32
            }
        })
        .collect()
}

/// Fill texels that have no valid value. `chart[i]` is the texel's chart (`None` in
/// gutters), `valid[i]` whether it holds a valid sample. Returns, per texel, the
/// index of the texel whose value it shows (itself when valid; `u32::MAX` when its
/// chart has no valid texel at all).
pub fn dilate(w: usize, h: usize, chart: &[Option<u32>], valid: &[bool]) -> Vec<u32> {
    const GUTTER: u32 = u32::MAX;
    // 1. Gutter texels join the nearest covered texel's chart (one region: the whole atlas).
    let nearest_covered = nearest_source(w, h, |i| chart[i].is_some(), |_| 0);
    let region: Vec<u32> = (0..w * h)
        .map(|i| match chart[i] {
            Some(c) => c,
            None => match nearest_covered[i] {
                u32::MAX => GUTTER,
                j => chart[j as usize].unwrap_or(GUTTER),
            },
        })
        .collect();
    // 2. Nearest valid texel within the same chart region.
    nearest_source(w, h, |i| valid[i], |i| region[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gutters_take_their_own_charts_value() {
        // Two charts, columns 0–1 (chart 0) and 5–6 (chart 1), in a 8×3 atlas.
        let (w, h) = (8, 3);
        let chart: Vec<Option<u32>> = (0..w * h)
            .map(|i| match i % w {
                0 | 1 => Some(0),
                5 | 6 => Some(1),
                _ => None,
            })
            .collect();
        let valid: Vec<bool> = chart.iter().map(|c| c.is_some()).collect();
        let src = dilate(w, h, &chart, &valid);
        for y in 0..h {
            // Column 2 is nearest chart 0, columns 3..4 nearest chart 1 (4 is at distance 1
            // from column 5, 3 is at distance 2 from both: goes to the first found).
            assert_eq!(src[y * w + 2] as usize % w, 1);
            assert_eq!(src[y * w + 4] as usize % w, 5);
            assert_eq!(src[y * w + 7] as usize % w, 6);
        }
    }

    #[test]
    fn invalid_texels_never_borrow_across_charts() {
        // Chart 0 = column 0 (valid), chart 1 = columns 1–3 with only column 3 valid.
        let (w, h) = (4, 2);
        let chart: Vec<Option<u32>> = (0..w * h).map(|i| Some(if i % w == 0 { 0 } else { 1 })).collect();
        let valid: Vec<bool> = (0..w * h).map(|i| i % w == 0 || i % w == 3).collect();
        let src = dilate(w, h, &chart, &valid);
        // Column 1 is next to chart 0's valid texel but must copy column 3.
        assert_eq!(src[1] as usize % w, 3);
        assert_eq!(src[w + 1] as usize % w, 3);
    }

    #[test]
    fn chart_without_valid_texels_stays_unfilled() {
        let chart = vec![Some(0), Some(1)];
        let src = dilate(2, 1, &chart, &[true, false]);
        assert_eq!(src, vec![0, u32::MAX]);
    }

    #[test]
    fn nearest_is_euclidean() {
        // One source in a 9×9 grid: every texel points at it.
        let src = nearest_source(9, 9, |i| i == 40, |_| 0);
        assert!(src.iter().all(|&s| s == 40));
    }
}
