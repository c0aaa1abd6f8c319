//! Normal maps: from height maps ([`height`]) and from high-poly meshes onto a
//! low-poly's UV layout ([`mesh`]), encoded as [`encode`] describes.

pub mod encode;
pub mod height;
pub mod mesh;
