//! A record of the rays a bake traces (feature `ray-log`), so that a benchmark
//! can replay exactly those rays through the tracer alone and compare the
//! bake's throughput with the tracer's on the same rays (`kiln-replay`).
//!
//! Off until [`start`]: each query then pays one relaxed atomic load. Each
//! thread appends to its own buffer; [`take`] gathers them (the caller's and
//! those of every worker of the rayon pool it runs in: bake in that pool), so
//! the gathered order follows the threads, not the texels: the record is for
//! timing, never for results.

use glam::Vec3;
use std::cell::RefCell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// One traced query, as the tracer was called.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoggedRay {
    pub origin: Vec3,
    pub dir: Vec3,
    pub tmax: f32,
    /// An occlusion query ([`super::Tracer::occluded`]), else a closest hit.
    pub occlusion: bool,
    /// What it found: blocked, or the hit triangle (`u32::MAX` for a miss).
    pub answer: u32,
}

static ON: AtomicBool = AtomicBool::new(false);
static GATHERED: Mutex<Vec<LoggedRay>> = Mutex::new(Vec::new());

thread_local! {
    static BUFFER: RefCell<Vec<LoggedRay>> = const { RefCell::new(Vec::new()) };
}

/// Start recording (clearing anything recorded before).
pub fn start() {
    take();
    ON.store(true, Ordering::Relaxed);
}

/// Stop recording and return what was recorded since [`start`].
pub fn take() -> Vec<LoggedRay> {
    ON.store(false, Ordering::Relaxed);
    rayon::broadcast(|_| flush());
    flush();
    std::mem::take(&mut *GATHERED.lock().unwrap_or_else(|e| e.into_inner()))
}

fn flush() {
    BUFFER.with(|b| {
        let mut b = b.borrow_mut();
        if !b.is_empty() {
            GATHERED.lock().unwrap_or_else(|e| e.into_inner()).append(&mut b);
        }
    });
}

#[inline]
pub(super) fn record(ray: impl FnOnce() -> LoggedRay) {
    if ON.load(Ordering::Relaxed) {
        BUFFER.with(|b| b.borrow_mut().push(ray()));
    }
}
