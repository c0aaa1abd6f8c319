//! Shards: one light-map bake split over processes (`--shard I/N`), merged bit for
//! bit (`kiln merge`).
//!
//! A texel's samples depend only on the seed, its atlas and its position (the
//! sampler is seeded per texel), so any split of the texels gives the same
//! results as one process. The split: every atlas is cut into [`TILE`]² tiles;
//! the tiles, in atlas and row order, go one by one to the shard with the least
//! estimated cost so far (its covered texels: each is traced with the same
//! paths), the lowest index on ties. Neighbouring tiles go to different shards,
//! so a bright corner of the scene is spread over all of them, and the shards'
//! costs differ by at most one tile. The partition depends on the layout and N
//! alone: the same on any thread count and in every process.
//!
//! What a shard traces (its [`Scope`]): the last pass over its own texels, fixed
//! or the adaptive pilot. What crosses shard borders runs elsewhere:
//! - the radiance cache's earlier passes (`--estimator cache`) read every texel
//!   of the pass before, so every shard traces them whole (by default their
//!   paths are 3/16 of the last pass's: [`super::cache::CACHE_SAMPLE_FRACTION`]);
//! - adaptive sampling's rounds weigh every texel's error against the whole
//!   bake's (Neyman's c, [`super::adaptive`]), so the merge runs them from the
//!   shards' pilots;
//! - texel links, denoising, dilation, statistics and writing read neighbours
//!   across tiles: the merge runs them as a single bake does.

use super::integrate::TexelResult;
use crate::BakeError;
use crate::texel::driver::TexelAt;
use crate::texel::raster::AtlasRaster;

/// Side of a partition tile in texels: large enough that a tile's rows stay in
/// cache, small enough that a 256² atlas gives 256 tiles to balance.
pub const TILE: u32 = 16;
/// Most shards of one bake.
pub const MAX_SHARDS: u32 = 4096;

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// A shard, checked: 1 ≤ count ≤ [`MAX_SHARDS`], index < count.
    pub fn new(index: u32, count: u32) -> Result<Shard, BakeError> {
        if count == 0 || count > MAX_SHARDS {
            return Err(BakeError::setting(
                "shard",
                format!("count must be 1..={MAX_SHARDS}, got {count}"),
            ));
        }
        if index >= count {
            return Err(BakeError::setting(
                "shard",
                format!("index must be below the count (0-based), got {index}/{count}"),
            ));
        }
        Ok(Shard { index, count })
    }

    /// Parse `I/N`.
    pub fn parse(s: &str) -> Result<Shard, BakeError> {
        let bad = || BakeError::setting("shard", format!("expected I/N (e.g. 0/4), got '{s}'"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let i = i.trim().parse::<u32>().map_err(|_| bad())?;
        let n = n.trim().parse::<u32>().map_err(|_| bad())?;
        Shard::new(i, n)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Which shard owns each tile of each atlas (see the module docs).
#[derive(Debug, Clone)]
pub struct Partition {
    count: u32,
    /// Per atlas: tiles per row, and the owner of each tile (row-major).
    atlases: Vec<(u32, Vec<u32>)>,
    /// Covered texels per shard.
    pub texels: Vec<u64>,
}

impl Partition {
    /// Split the covered texels of `rasters` into `count` parts.
    pub fn new(rasters: &[AtlasRaster], count: u32) -> Partition {
        let count = count.max(1);
        let mut texels = vec![0u64; count as usize];
        let atlases = rasters
            .iter()
            .map(|r| {
                let (tw, th) = (r.width.div_ceil(TILE), r.height.div_ceil(TILE));
                let owners = (0..tw * th)
                    .map(|t| {
                        let (x0, y0) = ((t % tw) * TILE, (t / tw) * TILE);
                        let cost = covered_in(r, x0, y0);
                        // The least loaded shard, the lowest index on ties.
                        let (s, _) = texels
                            .iter()
                            .enumerate()
                            .min_by_key(|(i, n)| (**n, *i))
                            .unwrap_or((0, &0));
                        if cost > 0 {
                            texels[s] += cost;
                        }
                        s as u32
                    })
                    .collect();
                (tw, owners)
            })
            .collect();
        Partition { count, atlases, texels }
    }

    /// The shard that owns texel (x, y) of `atlas`.
    pub fn owner(&self, atlas: u32, x: u32, y: u32) -> u32 {
        let (tw, owners) = &self.atlases[atlas as usize];
        owners[((y / TILE) * tw + x / TILE) as usize]
    }

    pub fn count(&self) -> u32 {
        self.count
    }
}

/// Covered texels of the tile at (x0, y0).
fn covered_in(r: &AtlasRaster, x0: u32, y0: u32) -> u64 {
    let mut n = 0;
    for y in y0..(y0 + TILE).min(r.height) {
        for x in x0..(x0 + TILE).min(r.width) {
            n += r.texels[(y * r.width + x) as usize].is_some() as u64;
        }
    }
    n
}

/// Which texels stage 5 traces, and how far.
pub enum Scope<'a> {
    /// A whole bake: every texel, every round.
    All,
    /// One shard: the last pass (or the adaptive pilot) of the texels it owns.
    Shard(&'a Partition, u32),
    /// A merge of an adaptive bake: the adaptive rounds, from the pilots the
    /// shards traced (every texel's, in texel order).
    Refine(Vec<Vec<Option<TexelResult>>>),
}

impl Scope<'_> {
    /// Whether the last pass traces texel `at`.
    pub fn owns(&self, at: TexelAt) -> bool {
        match self {
            Scope::Shard(p, s) => p.owner(at.atlas, at.x, at.y) == *s,
            _ => true,
        }
    }

    /// Covered texels the last pass traces (its progress total).
    pub fn total(&self, rasters: &[AtlasRaster]) -> u64 {
        match self {
            Scope::Shard(p, s) => p.texels[*s as usize],
            _ => crate::texel::driver::covered_texels(rasters),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texel::raster::TexelSample;

    fn raster(w: u32, h: u32, covered: impl Fn(u32, u32) -> bool) -> AtlasRaster {
        AtlasRaster {
            width: w,
            height: h,
            texels: (0..w * h)
                .map(|i| covered(i % w, i / w).then(|| TexelSample::synthetic(0, 0, 1.0)))
                .collect(),
            charts: 1,
            overlapping_texels: 0,
            shared_texels: 0,
            triangles: Vec::new(),
        }
    }

    #[test]
    fn parse_checks_index_and_count() {
        assert_eq!(Shard::parse("2/7").unwrap(), Shard { index: 2, count: 7 });
        for bad in ["7/7", "0/0", "1", "a/3", "-1/3", "0/5000"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn every_covered_texel_has_one_owner_and_the_parts_are_balanced() {
        // A disc: uneven tiles at its edge.
        let r = raster(200, 150, |x, y| (x as f32 - 90.0).hypot(y as f32 - 70.0) < 60.0);
        let covered = r.texels.iter().filter(|t| t.is_some()).count() as u64;
        for n in [1, 2, 3, 7] {
            let p = Partition::new(std::slice::from_ref(&r), n);
            let mut counted = vec![0u64; n as usize];
            for y in 0..r.height {
                for x in 0..r.width {
                    if r.texels[(y * r.width + x) as usize].is_some() {
                        counted[p.owner(0, x, y) as usize] += 1;
                    }
                }
            }
            assert_eq!(counted, p.texels, "{n} shards");
            assert_eq!(counted.iter().sum::<u64>(), covered);
            // Greedy assignment: no two parts differ by more than one tile.
            let (lo, hi) = (counted.iter().min().unwrap(), counted.iter().max().unwrap());
            assert!(hi - lo <= (TILE * TILE) as u64, "{n} shards: {counted:?}");
        }
    }
}
