//! File I/O every Kiln command shares: the one all-or-nothing writer (a set of
//! files, or a whole output directory), the one EXR RGBA reader and the one GLB
//! JSON-chunk parser. The baker, the CLI and the runtime all go through here.
//!
//! Writes never leave half a result: every file goes to a temporary sibling
//! (`.<name>.kiln-tmp-<pid>`) and is renamed into place only once all of them are
//! written.

use std::path::{Path, PathBuf};

/// A write that failed, naming the path.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct WriteError {
    pub path: PathBuf,
    pub message: String,
}

fn werr(path: &Path, e: impl std::fmt::Display) -> WriteError {
    WriteError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The temporary sibling a file or directory is written to before it is renamed.
pub fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.kiln-tmp-{}", std::process::id()))
}

/// Write several files so that either all appear or none does: each goes to a
/// temporary name beside its target, and all are renamed once all are written.
pub fn write_all_or_nothing(files: &[(PathBuf, Vec<u8>)]) -> Result<(), WriteError> {
    let tmp: Vec<PathBuf> = files.iter().map(|(p, _)| temp_sibling(p)).collect();
    let cleanup = |upto: usize| tmp[..upto].iter().for_each(|t| drop(std::fs::remove_file(t)));
    for (i, ((p, bytes), t)) in files.iter().zip(&tmp).enumerate() {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Err(e) = std::fs::create_dir_all(dir) {
                cleanup(i);
                return Err(werr(dir, e));
            }
        }
        if let Err(e) = std::fs::write(t, bytes) {
            cleanup(i);
            return Err(werr(p, e));
        }
    }
    for ((p, _), t) in files.iter().zip(&tmp) {
        std::fs::rename(t, p).map_err(|e| werr(p, e))?;
    }
    Ok(())
}

/// Replace the output directory `dir` with `files` (names relative to it),
/// all or nothing. `last` (the manifest) is renamed into place after every other
/// file, and the old one is removed before any, so a directory holding `last` is
/// always complete. Files in `dir` that `previous` (the earlier manifest's list)
/// does not name are never overwritten or deleted: a collision is an error before
/// anything changes.
pub fn replace_dir(
    dir: &Path,
    files: &[(String, Vec<u8>)],
    last: &str,
    previous: impl FnOnce() -> Vec<String>,
) -> Result<(), WriteError> {
    if dir.exists() && !dir.is_dir() {
        return Err(werr(dir, "exists and is not a directory"));
    }
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| werr(&parent, e))?;
    let tmp = temp_sibling(&parent.join(dir.file_name().unwrap_or("out".as_ref())));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| werr(&tmp, e))?;
    }
    std::fs::create_dir(&tmp).map_err(|e| werr(&tmp, e))?;
    let result = files
        .iter()
        .try_for_each(|(f, bytes)| std::fs::write(tmp.join(f), bytes).map_err(|e| werr(&tmp.join(f), e)))
        .and_then(|()| commit_dir(&tmp, dir, files, last, previous));
    if tmp.exists() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

/// Move the files of `tmp` into `dir` (see [`replace_dir`]).
fn commit_dir(
    tmp: &Path,
    dir: &Path,
    files: &[(String, Vec<u8>)],
    last: &str,
    previous: impl FnOnce() -> Vec<String>,
) -> Result<(), WriteError> {
    if !dir.exists() {
        return std::fs::rename(tmp, dir).map_err(|e| werr(dir, e));
    }
    let previous = previous();
    let names: Vec<&str> = files.iter().map(|(f, _)| f.as_str()).collect();
    // Refuse before touching anything if a user file would be overwritten.
    for f in &names {
        if dir.join(f).exists() && !previous.iter().any(|p| p == f) {
            return Err(werr(
                &dir.join(f),
                "exists and is not an output of an earlier Kiln bake; refusing to overwrite",
            ));
        }
    }
    // The old manifest goes first so that a half-replaced directory never claims to be complete.
    if dir.join(last).exists() {
        std::fs::remove_file(dir.join(last)).map_err(|e| werr(&dir.join(last), e))?;
    }
    for f in names.iter().filter(|f| **f != last) {
        std::fs::rename(tmp.join(f), dir.join(f)).map_err(|e| werr(&dir.join(f), e))?;
    }
    for old in previous.iter().filter(|f| !names.contains(&f.as_str())) {
        let _ = std::fs::remove_file(dir.join(old));
    }
    std::fs::rename(tmp.join(last), dir.join(last)).map_err(|e| werr(&dir.join(last), e))
}

/// An RGBA f32 image, top row first.
pub type Rgba = (usize, usize, Vec<[f32; 4]>);

/// Read the first RGBA layer of an OpenEXR file (missing channels as the exr
/// crate fills them: RGB 0, A 1); a file with a luminance channel `Y` and no
/// colour (greyscale height maps) reads as R = G = B = Y, A = 1. Non-finite
/// texels are returned as they are; callers decide what they mean.
pub fn read_exr_rgba(path: &Path) -> Result<Rgba, String> {
    if !path.exists() {
        return Err(std::io::Error::from(std::io::ErrorKind::NotFound).to_string());
    }
    // The size comes from the file: bound it before the pixels are allocated.
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| e.to_string())?;
    for h in &meta.headers {
        let size = h.layer_size;
        crate::texture::check_image_size(size.width() as u64, size.height() as u64)?;
    }
    let has = |name: &str| {
        meta.headers
            .first()
            .is_some_and(|h| h.channels.list.iter().any(|c| c.name.eq_case_insensitive(name)))
    };
    if has("Y") && !has("R") && !has("G") && !has("B") {
        return read_exr_luminance(path);
    }
    let image = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), res.height(), vec![[0.0f32; 4]; res.width() * res.height()]),
        |img: &mut Rgba, pos, (r, g, b, a): (f32, f32, f32, f32)| {
            let w = img.0;
            img.2[pos.y() * w + pos.x()] = [r, g, b, a];
        },
    )
    .map_err(|e| e.to_string())?;
    Ok(image.layer_data.channel_data.pixels)
}

/// The `Y` channel of an OpenEXR file's first layer as R = G = B, A = 1.
fn read_exr_luminance(path: &Path) -> Result<Rgba, String> {
    let image = exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| e.to_string())?;
    let layer = &image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let y = layer
        .channel_data
        .list
        .iter()
        .find(|c| c.name.eq_case_insensitive("Y"))
        .ok_or("no Y channel")?;
    let values: Vec<f32> = y.sample_data.values_as_f32().collect();
    if values.len() != w * h {
        return Err(format!("Y channel has {} samples for {w}×{h} texels", values.len()));
    }
    Ok((w, h, values.into_iter().map(|v| [v, v, v, 1.0]).collect()))
}

/// The JSON chunk of a GLB container (an error when `bytes` is not a valid GLB).
pub fn glb_json(bytes: &[u8]) -> Result<std::borrow::Cow<'_, [u8]>, String> {
    gltf::binary::Glb::from_slice(bytes)
        .map(|glb| glb.json)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_luminance_only_exr_reads_as_grey() {
        // A Y-only EXR (what greyscale height-map tools write) was refused as
        // having no RGBA layer; it reads as R = G = B = Y, A = 1.
        use exr::prelude::*;
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("y.exr");
        let (w, h) = (5usize, 3usize);
        let values: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.25).collect();
        let y = AnyChannel::new("Y", FlatSamples::F32(values.clone()));
        let layer = Layer::new(
            (w, h),
            LayerAttributes::named("height"),
            Encoding::default(),
            AnyChannels::sort(SmallVec::from_vec(vec![y])),
        );
        Image::from_layer(layer).write().to_file(&p).unwrap();
        let (rw, rh, texels) = read_exr_rgba(&p).unwrap();
        assert_eq!((rw, rh), (w, h));
        for (t, v) in texels.iter().zip(&values) {
            assert_eq!(*t, [*v, *v, *v, 1.0]);
        }
    }
}
