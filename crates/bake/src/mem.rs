//! Memory hints for the bake's largest arrays.
//!
//! A BVH over a few hundred thousand triangles and their shading data span tens
//! of megabytes read at random by every ray: with 4 KiB pages most node reads
//! also miss the TLB, and first touching the arrays takes a page fault per
//! 4 KiB. On Linux, where transparent huge pages are commonly left to
//! `madvise` (`/sys/kernel/mm/transparent_hugepage/enabled`), the arrays ask
//! for 2 MiB pages before they are written. A hint only: contents and results
//! are the same either way, and elsewhere it does nothing.

/// Below this many bytes an array keeps ordinary pages (a huge page is 2 MiB).
const MIN_BYTES: usize = 4 << 20;

/// Ask for huge pages under `v`'s whole capacity. Call it right after
/// reserving, before the elements are written, so the first touch maps huge
/// pages directly.
pub(crate) fn huge_pages<T>(v: &Vec<T>) {
    let bytes = v.capacity().saturating_mul(size_of::<T>());
    if bytes < MIN_BYTES {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let start = v.as_ptr() as usize;
        let (lo, hi) = (start.next_multiple_of(PAGE), (start + bytes) & !(PAGE - 1));
        if hi > lo {
            // SAFETY: [lo, hi) lies inside `v`'s allocation, which stays alive
            // for the call; MADV_HUGEPAGE changes how the range is backed, never
            // its contents. An error (no THP in this kernel) leaves it as it was.
            unsafe {
                libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
}
