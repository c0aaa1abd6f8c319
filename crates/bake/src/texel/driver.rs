//! The texel driver: owns the parallel loop over texels and the progress report,
//! for every bake kind (pbrt-v4's split: `ImageTileIntegrator::Render` owns the
//! loop, an integrator supplies one pixel; here a bake supplies one texel).
//!
//! Rows run in parallel (rayon); each texel's result depends only on its own
//! inputs and lands in its own slot of the output, in texel order, so a bake is
//! bit-identical on any thread count.
//!
//! Rows are one job each (`with_max_len(1)`): rayon's adaptive split otherwise
//! stops at pieces of about an eighth of an atlas on two threads, and rows differ
//! in cost (empty gutter rows, dense charts), so one thread sat idle at the end
//! of every pass: the demo's last pass ran 1.65× faster on two threads than on
//! one, and 1.91× with a row a job. The bake's other per-texel parallel loops
//! split as finely (a row of texels at most), for the same reason.

use super::raster::AtlasRaster;
use rayon::prelude::*;

/// Progress of the long stages; implemented by the CLI's progress bar.
pub trait Progress: Sync {
    /// A stage of `total` texels begins.
    fn stage(&self, _name: &str, _total: u64) {}
    /// `n` more texels are done.
    fn advance(&self, _n: u64) {}
    fn finish_stage(&self) {}
}

/// Reports nothing.
pub struct NoProgress;
impl Progress for NoProgress {}

/// One texel of one atlas, as the driver hands it to a bake.
#[derive(Debug, Clone, Copy)]
pub struct TexelAt {
    pub atlas: u32,
    pub x: u32,
    pub y: u32,
    /// Row-major index within the atlas (`y · width + x`).
    pub index: usize,
}

/// Texels that get a result, over all atlases (the progress total).
pub fn covered_texels(rasters: &[AtlasRaster]) -> u64 {
    rasters
        .iter()
        .map(|r| r.texels.iter().filter(|t| t.is_some()).count() as u64)
        .sum()
}

/// Run `f` on every texel of every atlas (rows in parallel) and collect its
/// results per atlas in texel order. A stage named `stage` of `total` texels is
/// reported to `progress`, advanced by the texels that returned a result.
pub fn run<R: Send>(
    rasters: &[AtlasRaster],
    stage: &str,
    total: u64,
    progress: &dyn Progress,
    f: impl Fn(TexelAt) -> Option<R> + Sync,
) -> Vec<Vec<Option<R>>> {
    progress.stage(stage, total);
    // Each row fills its slice of the atlas's one vector in place: no per-row
    // vectors to collect and copy into it (which, with results of a few hundred
    // bytes, was 4 % of a demo bake in memmove and page faults).
    let out = rasters
        .iter()
        .enumerate()
        .map(|(a, r)| {
            let mut texels: Vec<Option<R>> = Vec::with_capacity(r.texels.len());
            texels.resize_with(r.texels.len(), || None);
            texels
                .par_chunks_mut(r.width.max(1) as usize)
                .enumerate()
                // One row a job (see the module docs).
                .with_max_len(1)
                .for_each(|(y, row)| {
                    let y = y as u32;
                    let mut done = 0;
                    for (x, slot) in row.iter_mut().enumerate() {
                        let x = x as u32;
                        let index = (y * r.width + x) as usize;
                        *slot = f(TexelAt {
                            atlas: a as u32,
                            x,
                            y,
                            index,
                        });
                        done += slot.is_some() as u64;
                    }
                    progress.advance(done);
                });
            texels
        })
        .collect();
    progress.finish_stage();
    out
}
