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
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty())
            && let Err(e) = std::fs::create_dir_all(dir)
        {
            cleanup(i);
            return Err(werr(dir, e));
        }
        if let Err(e) = write_synced(t, bytes) {
            cleanup(i + 1);
            return Err(werr(p, e));
        }
    }
    let _defer = DeferSignals::new();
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
    remove_stale_temps(&parent, dir);
    std::fs::create_dir(&tmp).map_err(|e| werr(&tmp, e))?;
    let result = files
        .iter()
        .try_for_each(|(f, bytes)| write_synced(&tmp.join(f), bytes).map_err(|e| werr(&dir.join(f), e)))
        .and_then(|()| commit_dir(&tmp, dir, files, last, previous));
    if tmp.exists() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

/// Write one file whole and flush it to the device, so a full disk or quota
/// (reported by some file systems only at `fsync`) fails here, before anything
/// is renamed into place, and a rename never exposes a file whose data is not
/// yet on disk.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    let allowed = fault_budget_take(bytes.len());
    f.write_all(&bytes[..allowed])?;
    if allowed < bytes.len() {
        return Err(no_space());
    }
    f.sync_all()
}

/// Fault-injection hook for the tests (tests/faults.rs):
/// `KILN_FAULT_WRITE_BUDGET=N` lets the process write N bytes of output in all,
/// then every write fails as a full disk does (ENOSPC), after writing what fits.
/// Without it, every byte is allowed. Returns how many of `n` bytes may be written.
fn fault_budget_take(n: usize) -> usize {
    use std::sync::atomic::{AtomicI64, Ordering};
    static LEFT: AtomicI64 = AtomicI64::new(i64::MIN);
    static INIT: std::sync::Once = std::sync::Once::new();
    INIT.call_once(|| {
        let budget = std::env::var("KILN_FAULT_WRITE_BUDGET")
            .ok()
            .and_then(|v| v.parse::<i64>().ok())
            .unwrap_or(-1);
        LEFT.store(budget, Ordering::SeqCst);
    });
    // One atomic step: concurrent writers never spend the same bytes twice.
    match LEFT.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |left| {
        (left >= 0).then(|| left - (n as i64).min(left))
    }) {
        Ok(left) => (n as i64).min(left) as usize,
        Err(_) => n, // no budget set
    }
}

fn no_space() -> std::io::Error {
    #[cfg(unix)]
    {
        std::io::Error::from_raw_os_error(libc::ENOSPC)
    }
    #[cfg(not(unix))]
    {
        std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left on device")
    }
}

/// An exclusive claim on an output path for one process: `.<name>.kiln-lock`
/// beside it, created with O_EXCL and holding the owner's pid, removed on drop.
/// A lock whose process is gone (killed) is stale and taken over.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
}

impl OutputLock {
    /// Claim `out`, or fail naming the process that holds it.
    pub fn acquire(out: &Path) -> Result<OutputLock, WriteError> {
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let path = out.with_file_name(format!(".{name}.kiln-lock"));
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| werr(parent, e))?;
        }
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    let _ = write!(f, "{}", std::process::id());
                    return Ok(OutputLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|s| s.trim().parse::<u32>().ok());
                    match owner {
                        Some(pid) if process_alive(pid) => {
                            return Err(werr(
                                out,
                                format!(
                                    "another kiln (pid {pid}) is writing here; wait for it, or remove {} if it is gone",
                                    path.display()
                                ),
                            ));
                        }
                        // Stale (its process is gone) or half-written: take it over.
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => {
                    return Err(werr(
                        out,
                        format!("cannot create the lock file {}: {e}", path.display()),
                    ));
                }
            }
        }
        Err(werr(&path, "could not take the output lock"))
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether process `pid` exists (Linux: /proc/<pid>; elsewhere assumed alive).
fn process_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new(&format!("/proc/{pid}")).exists()
    } else {
        true
    }
}

/// Output swaps in progress (see [`defer_termination_during_writes`]).
static CRITICAL: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
/// A termination signal that arrived during a swap, delivered after it.
static PENDING: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// For a program (the `kiln` CLI): SIGINT, SIGTERM and SIGHUP that arrive while
/// an output directory is being swapped in are delivered when the swap is done,
/// so an interrupted bake leaves its directory as it was or complete, never
/// mixed. Outside a swap they act as before (the default action). A library
/// leaves signals alone unless its program calls this.
pub fn defer_termination_during_writes() {
    #[cfg(unix)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: installs a handler that only touches atomics and calls
            // async-signal-safe functions (signal, raise).
            unsafe {
                for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
                    libc::signal(sig, on_signal as *const () as libc::sighandler_t);
                }
            }
        });
    }
}

#[cfg(unix)]
extern "C" fn on_signal(sig: libc::c_int) {
    use std::sync::atomic::Ordering;
    if CRITICAL.load(Ordering::SeqCst) > 0 {
        PENDING.store(sig, Ordering::SeqCst);
    } else {
        // SAFETY: async-signal-safe; the default action then ends the process.
        unsafe {
            libc::signal(sig, libc::SIG_DFL);
            libc::raise(sig);
        }
    }
}

/// While alive, termination signals wait (when the program asked for it).
struct DeferSignals;

impl DeferSignals {
    fn new() -> DeferSignals {
        CRITICAL.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        DeferSignals
    }
}

impl Drop for DeferSignals {
    fn drop(&mut self) {
        use std::sync::atomic::Ordering;
        if CRITICAL.fetch_sub(1, Ordering::SeqCst) == 1 {
            let sig = PENDING.swap(0, Ordering::SeqCst);
            #[cfg(unix)]
            if sig != 0 {
                // SAFETY: as in `on_signal`.
                unsafe {
                    libc::signal(sig, libc::SIG_DFL);
                    libc::raise(sig);
                }
            }
            #[cfg(not(unix))]
            let _ = sig;
        }
    }
}

/// Temporary directories of `dir` left by killed processes (`.<name>.kiln-tmp-<pid>`
/// whose pid is gone) are removed.
fn remove_stale_temps(parent: &Path, dir: &Path) {
    let Some(name) = dir.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    let prefix = format!(".{name}.kiln-tmp-");
    for e in std::fs::read_dir(parent).into_iter().flatten().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if let Some(pid) = n.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok())
            && pid != std::process::id()
            && !process_alive(pid)
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Move the files of `tmp` into `dir` (see [`replace_dir`]), with termination
/// signals deferred until it is done.
fn commit_dir(
    tmp: &Path,
    dir: &Path,
    files: &[(String, Vec<u8>)],
    last: &str,
    previous: impl FnOnce() -> Vec<String>,
) -> Result<(), WriteError> {
    let _defer = DeferSignals::new();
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
    // Fault-injection hook for the tests (tests/faults.rs): a pause after each
    // file is moved, so a signal can be sent in the middle of the swap.
    let pause = std::env::var("KILN_FAULT_SWAP_PAUSE_MS")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .map(std::time::Duration::from_millis);
    for f in names.iter().filter(|f| **f != last) {
        std::fs::rename(tmp.join(f), dir.join(f)).map_err(|e| werr(&dir.join(f), e))?;
        if let Some(p) = pause {
            std::thread::sleep(p);
        }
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
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    decode_exr_rgba(&bytes)
}

/// [`read_exr_rgba`] of a file's bytes already in memory.
pub fn decode_exr_rgba(bytes: &[u8]) -> Result<Rgba, String> {
    use exr::prelude::{ReadChannels as _, ReadLayers as _};
    let reader = || std::io::Cursor::new(bytes);
    // The size comes from the file: bound it before the pixels are allocated.
    let meta = exr::meta::MetaData::read_from_buffered(reader(), false).map_err(|e| e.to_string())?;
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
        return decode_exr_luminance(bytes);
    }
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |res, _| (res.width(), res.height(), vec![[0.0f32; 4]; res.width() * res.height()]),
            |img: &mut Rgba, pos, (r, g, b, a): (f32, f32, f32, f32)| {
                let w = img.0;
                img.2[pos.y() * w + pos.x()] = [r, g, b, a];
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(reader())
        .map_err(|e| e.to_string())?;
    Ok(image.layer_data.channel_data.pixels)
}

/// The `Y` channel of an OpenEXR file's first layer as R = G = B, A = 1.
fn decode_exr_luminance(bytes: &[u8]) -> Result<Rgba, String> {
    use exr::prelude::{ReadChannels as _, ReadLayers as _};
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(|e| e.to_string())?;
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
