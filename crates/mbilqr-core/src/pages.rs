//! Vectors whose memory Linux is asked to back with transparent huge pages.
//!
//! The k-d tree's leaf blocks and the exemplar arrays of a large memory are read at random, one
//! cache line here and one there; with 4 KiB pages nearly every such read also misses the TLB
//! once the arrays outgrow its reach (a few MiB). `madvise(MADV_HUGEPAGE)` before the pages are
//! first touched lets the kernel map them with 2 MiB pages instead (where
//! `/sys/kernel/mm/transparent_hugepage/enabled` is `madvise` or `always`); memory already
//! touched is collapsed in place (`MADV_COLLAPSE`, Linux 6.1), so that a large array is never
//! copied for the hint, unless the kernel refuses both. It is only a hint: the contents and
//! validity of the memory do not change, and elsewhere it does nothing.

use rayon::prelude::*;

/// Below this size the hint cannot apply (a huge page is 2 MiB).
const HUGE_PAGE: usize = 2 << 20;

/// The values of one task of [`huge_copy_of`] (2 MiB of `f64`).
const COPY_CHUNK: usize = HUGE_PAGE / size_of::<f64>();

/// An empty vector with room for `len` values, in memory advised for huge pages.
pub(crate) fn huge_with_capacity<T>(len: usize) -> Vec<T> {
    let mut v: Vec<T> = Vec::with_capacity(len);
    advise(v.as_mut_ptr().cast(), len * size_of::<T>());
    v
}

/// `len` zeros in memory advised for huge pages and not yet touched (it comes zeroed from
/// the allocator, as `calloc`), so that the pages are first touched, and mapped, where the
/// caller writes them: by several threads, if it writes in parallel.
pub(crate) fn huge_zeros(len: usize) -> Vec<f64> {
    let mut v = vec![0.0; len];
    advise(v.as_mut_ptr().cast(), len * size_of::<f64>());
    v
}

/// A copy of `data`, in memory advised for huge pages where it spans more than one (else a
/// plain copy): written by the threads of the current rayon pool, 2 MiB each, so that they
/// share its first touch. For arrays that are to become a [`crate::Memory`]'s, which then
/// keeps them as they are rather than collapse their pages (`MADV_COLLAPSE`, a second copy,
/// in the kernel).
pub fn huge_copy_of(data: &[f64]) -> Vec<f64> {
    if data.len() <= COPY_CHUNK {
        return data.to_vec();
    }
    let mut v = huge_zeros(data.len());
    v.par_chunks_mut(COPY_CHUNK)
        .zip(data.par_chunks(COPY_CHUNK))
        .for_each(|(to, from)| to.copy_from_slice(from));
    v
}

/// `data` on huge pages where the kernel can give them: `data` itself when it is too small
/// for the hint, when every anonymous mapping gets huge pages anyway (THP `always`) or when
/// its pages collapse in place; a copy in advised memory only where none of these holds.
pub(crate) fn huge_copy<T: Copy>(data: Vec<T>) -> Vec<T> {
    let bytes = data.len() * size_of::<T>();
    if bytes < 2 * HUGE_PAGE || thp_always() || collapse(data.as_ptr().cast(), bytes) {
        return data;
    }
    let mut v = huge_with_capacity(data.len());
    v.extend_from_slice(&data);
    v
}

#[cfg(target_os = "linux")]
mod sys {
    use super::HUGE_PAGE;

    pub const MADV_HUGEPAGE: i32 = 14;
    pub const MADV_COLLAPSE: i32 = 25;
    unsafe extern "C" {
        pub fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
    }

    /// The whole 4 KiB pages of the `bytes` bytes at `ptr`, if they span at least a huge page.
    pub fn whole_pages(ptr: *const u8, bytes: usize) -> Option<(usize, usize)> {
        let start = (ptr as usize).next_multiple_of(4096);
        let end = (ptr as usize + bytes) & !4095;
        (end >= start + HUGE_PAGE).then_some((start, end - start))
    }

    /// `madvise(advice)` on the whole pages of the `bytes` bytes at `ptr`; true on success.
    pub fn madvise_pages(ptr: *const u8, bytes: usize, advice: i32) -> bool {
        let Some((start, len)) = whole_pages(ptr, bytes) else {
            return false;
        };
        // SAFETY: [start, start + len) is whole pages of an allocation this process owns, and
        // neither MADV_HUGEPAGE nor MADV_COLLAPSE changes its contents or its validity.
        unsafe { madvise(start as *mut std::ffi::c_void, len, advice) == 0 }
    }
}

/// `madvise(MADV_HUGEPAGE)` on the whole 4 KiB pages of the `bytes` bytes at `ptr` (a refused
/// hint changes nothing, so the result is ignored).
#[cfg(target_os = "linux")]
fn advise(ptr: *mut u8, bytes: usize) {
    sys::madvise_pages(ptr, bytes, sys::MADV_HUGEPAGE);
}

/// Collapses the pages of the `bytes` bytes at `ptr` into huge pages now; true if the kernel
/// did (or they already were).
#[cfg(target_os = "linux")]
fn collapse(ptr: *const u8, bytes: usize) -> bool {
    sys::madvise_pages(ptr, bytes, sys::MADV_HUGEPAGE)
        && sys::madvise_pages(ptr, bytes, sys::MADV_COLLAPSE)
}

/// Whether the kernel backs every large anonymous mapping with huge pages (read once).
#[cfg(target_os = "linux")]
fn thp_always() -> bool {
    static ALWAYS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ALWAYS.get_or_init(|| {
        std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled")
            .is_ok_and(|s| s.contains("[always]"))
    })
}

/// Nothing to advise off Linux.
#[cfg(not(target_os = "linux"))]
fn advise(_ptr: *mut u8, _bytes: usize) {}

/// Nothing to collapse off Linux: the data stay where they are.
#[cfg(not(target_os = "linux"))]
fn collapse(_ptr: *const u8, _bytes: usize) -> bool {
    true
}

/// No huge pages to hope for off Linux.
#[cfg(not(target_os = "linux"))]
fn thp_always() -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advised_vectors_hold_their_values() {
        let mut v = huge_zeros(3 << 20);
        assert!(v.len() == 3 << 20 && v.iter().all(|&x| x == 0.0));
        v.fill(1.5);
        assert!(v.iter().all(|&x| x == 1.5));
        let data: Vec<u32> = (0..2_000_000).collect();
        assert_eq!(huge_copy(data.clone()), data);
        assert_eq!(huge_copy(vec![1u8, 2]), vec![1, 2]);
        assert!(huge_with_capacity::<f64>(5).capacity() >= 5);
        for len in [3, COPY_CHUNK, COPY_CHUNK + 1, 5 * COPY_CHUNK - 7] {
            let data: Vec<f64> = (0..len).map(|i| i as f64 * 0.5).collect();
            assert_eq!(huge_copy_of(&data), data);
        }
    }

    #[test]
    fn large_vectors_are_not_copied_where_the_kernel_backs_them() {
        let data = vec![2.0f64; 1 << 20];
        let at = data.as_ptr();
        let out = huge_copy(data);
        assert!(out.iter().all(|&x| x == 2.0));
        if thp_always() {
            assert_eq!(out.as_ptr(), at);
        }
    }
}
