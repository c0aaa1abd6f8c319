//! Typed bake errors.

use kiln_scene::{Location, SceneError};
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BakeError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A lightmapped primitive has no TEXCOORD_1.
    #[error(
        "{at}: no light-map UVs (TEXCOORD_1). Kiln bakes into authored TEXCOORD_1 layouts; \
         generating light-map UVs is not supported yet, so add a second UV set in your DCC tool"
    )]
    MissingLightmapUvs { at: Location },
    /// The authored layout cannot be placed into atlases of the requested resolution.
    #[error("light-map layout: {0}")]
    Layout(String),
    /// The scene has nothing to bake.
    #[error("{0}: the scene has no triangles to bake")]
    Empty(PathBuf),
    /// Settings out of range.
    #[error("invalid setting: {0}")]
    Settings(String),
    /// A sky map could not be read.
    #[error("{path}: cannot read sky map: {message}")]
    SkyMap { path: PathBuf, message: String },
    /// An input file (height map, mesh) is unreadable or holds unusable data.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// Writing results failed.
    #[error("{path}: {message}")]
    Output { path: PathBuf, message: String },
}
