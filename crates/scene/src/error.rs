//! Typed import errors. Every variant names the file and, where it applies, the
//! mesh, primitive and accessor, so a technical artist can find the problem.

use std::path::PathBuf;

/// Where in a scene file a problem sits.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    pub file: PathBuf,
    /// Mesh index and name, if the problem is inside a mesh.
    pub mesh: Option<(usize, String)>,
    pub primitive: Option<usize>,
    /// Accessor index and the attribute it feeds (`POSITION`, `indices`, …).
    pub accessor: Option<(usize, String)>,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((i, name)) = &self.mesh {
            if name.is_empty() {
                write!(f, ": mesh {i}")?;
            } else {
                write!(f, ": mesh {i} '{name}'")?;
            }
        }
        if let Some(p) = self.primitive {
            write!(f, ", primitive {p}")?;
        }
        if let Some((a, attr)) = &self.accessor {
            write!(f, ", accessor {a} ({attr})")?;
        }
        Ok(())
    }
}

/// Errors from reading a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The file could not be opened or read.
    #[error("{path}: cannot read: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// The file extension is not one Kiln reads.
    #[error("{0}: unsupported scene format (expected .gltf, .glb or .obj)")]
    UnsupportedFormat(PathBuf),
    /// The glTF JSON or binary container is malformed.
    #[error("{path}: malformed glTF: {message}")]
    Gltf { path: PathBuf, message: String },
    /// The OBJ or its MTL is malformed.
    #[error("{path}: malformed OBJ: {message}")]
    Obj { path: PathBuf, message: String },
    /// Vertex or index data that cannot be baked (NaN, Inf, out-of-range index, …).
    #[error("{at}: {problem}")]
    /// (`at` is boxed: it is most of the error's size, and every `Result` of
    /// the import carries the largest variant.)
    BadData { at: Box<Location>, problem: String },
    /// An image referenced by a material could not be decoded.
    #[error("{path}: cannot decode image: {message}")]
    Image { path: PathBuf, message: String },
}
