//! Vectors whose memory Linux is asked to back with transparent huge pages.
//!
//! The k-d tree's leaf blocks and the exemplar arrays of a large memory are read at random, one
//! cache line here and one there; with 4 KiB pages nearly every such read also misses the TLB
//! once the arrays outgrow its reach (a few MiB). `madvise(MADV_HUGEPAGE)` before the pages are
//! first touched lets the kernel map them with 2 MiB pages instead (where
//! `/sys/kernel/mm/transparent_hugepage/enabled` is `madvise` or `always`). It is only a hint:
//! the contents and validity of the memory do not change, and elsewhere it does nothing.

/// Below this size the hint cannot apply (a huge page is 2 MiB).
const HUGE_PAGE: usize = 2 << 20;

/// `len` copies of `value`, in memory advised for huge pages.
pub(crate) fn huge_vec<T: Clone>(len: usize, value: T) -> Vec<T> {
    let mut v: Vec<T> = Vec::with_capacity(len);
    advise(v.as_mut_ptr().cast(), len * size_of::<T>());
    v.resize(len, value);
    v
}

/// A copy of `data` in memory advised for huge pages, or `data` itself when it is too small
/// for the hint to apply.
pub(crate) fn huge_copy<T: Copy>(data: Vec<T>) -> Vec<T> {
    if data.len() * size_of::<T>() < 2 * HUGE_PAGE {
        return data;
    }
    let mut v: Vec<T> = Vec::with_capacity(data.len());
    advise(v.as_mut_ptr().cast(), data.len() * size_of::<T>());
    v.extend_from_slice(&data);
    v
}

/// `madvise(MADV_HUGEPAGE)` on the whole 4 KiB pages of the `bytes` bytes at `ptr`.
#[cfg(target_os = "linux")]
fn advise(ptr: *mut u8, bytes: usize) {
    const MADV_HUGEPAGE: i32 = 14;
    unsafe extern "C" {
        fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
    }
    let start = (ptr as usize).next_multiple_of(4096);
    let end = (ptr as usize + bytes) & !4095;
    if end >= start + HUGE_PAGE {
        // SAFETY: [start, end) is whole pages of an allocation this process owns, and
        // MADV_HUGEPAGE changes neither its contents nor its validity; the result is ignored
        // because a refused hint changes nothing.
        unsafe { madvise(start as *mut std::ffi::c_void, end - start, MADV_HUGEPAGE) };
    }
}

/// Nothing to advise off Linux.
#[cfg(not(target_os = "linux"))]
fn advise(_ptr: *mut u8, _bytes: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advised_vectors_hold_their_values() {
        let v = huge_vec(3 << 20, 1.5f64);
        assert!(v.len() == 3 << 20 && v.iter().all(|&x| x == 1.5));
        let data: Vec<u32> = (0..2_000_000).collect();
        assert_eq!(huge_copy(data.clone()), data);
        assert_eq!(huge_copy(vec![1u8, 2]), vec![1, 2]);
    }
}
