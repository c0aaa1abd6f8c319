//! Typed bake errors.

use kiln_scene::SceneError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BakeError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The authored layout cannot be placed into atlases of the requested resolution.
    #[error("light-map layout: {0}")]
    Layout(String),
    /// The scene has nothing to bake.
    #[error("{0}: the scene has no triangles to bake")]
    Empty(PathBuf),
    /// A setting is out of range. `field` names the settings struct's field
    /// (`resolution`, `target_error`, …); a front end maps it to its own name for
    /// it (the CLI: `--resolution`, `--target-error`).
    #[error("invalid setting: {field} {message}")]
    Setting { field: &'static str, message: String },
    /// A sky map could not be read.
    #[error("{path}: cannot read sky map: {message}")]
    SkyMap { path: PathBuf, message: String },
    /// An input file (height map, mesh) is unreadable or holds unusable data.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// Partial bakes that are not one bake's shards (see [`crate::lightmap::part`]).
    #[error("cannot merge: {0}")]
    Merge(String),
    /// Writing results failed.
    #[error("{path}: {message}")]
    Output { path: PathBuf, message: String },
}

impl BakeError {
    /// A [`BakeError::Setting`].
    pub fn setting(field: &'static str, message: impl Into<String>) -> BakeError {
        BakeError::Setting {
            field,
            message: message.into(),
        }
    }
}
