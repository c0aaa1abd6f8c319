//! Texel stages shared by every bake kind, in pipeline order: scene → bake-frame
//! triangles ([`geometry`]), where each instance's texels live ([`placement`]),
//! which texels a triangle covers ([`coverage`]) and where each texel samples
//! ([`raster`], for either UV set), which triangles of its chart cover each
//! light-map texel's square ([`footprint`]), the parallel texel loop
//! ([`driver`]), and gutter filling within charts ([`dilate`]).

pub mod coverage;
pub mod dilate;
pub mod driver;
pub mod footprint;
pub mod geometry;
pub mod placement;
pub mod raster;

/// Largest atlas (or normal-map) side Kiln bakes, in texels.
pub const MAX_RESOLUTION: u32 = 16384;
