//! What both bake kinds write with: the typed [`manifest`], image encoding
//! ([`image`]), the lightmapped glTF rewritten from the input ([`gltf_rewrite`]) or
//! written afresh ([`gltf_fresh`]). Every write is all or nothing, through
//! [`kiln_scene::io`]. This module depends on the shared texel stages only, never
//! on a bake kind: each kind's output writer (`lightmap::output`, `normal`) calls in.

pub mod compact;
pub mod gltf_fresh;
pub mod gltf_rewrite;
pub mod image;
pub mod manifest;

use crate::BakeError;
use std::path::{Path, PathBuf};

pub(crate) fn out_err(path: &Path, e: impl std::fmt::Display) -> BakeError {
    BakeError::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Write several files so that either all appear or none does.
pub fn write_all_or_nothing(files: &[(PathBuf, Vec<u8>)]) -> Result<(), BakeError> {
    kiln_scene::io::write_all_or_nothing(files).map_err(|e| out_err(&e.path, e.message))
}
