//! The process's allocator, set for the update loop.

/// Sets glibc's allocator to keep freed memory for reuse instead of handing it back to the kernel
/// (`M_MMAP_THRESHOLD` 32 MiB, glibc's maximum, and `M_TRIM_THRESHOLD` 1 GiB). An update allocates
/// and frees the same few hundred tensors every time; with glibc's defaults the larger ones (over
/// 128 KiB, such as a batch's 256 x 256 activations) are fresh mmap'd pages that the kernel zeroes
/// on every update: about 0.7 ms of system time per LB update on the benchmark machine (BENCHMARKS.md).
/// Process-wide and once per process ([`Sac::new`] calls it); a no-op where the C library is not
/// glibc. Returns whether the allocator took both settings.
pub fn keep_freed_memory() -> bool {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *DONE.get_or_init(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        {
            // SAFETY: mallopt only changes the allocator's thresholds; any value is valid input.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
                    && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
            }
        }
        #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
        {
            false
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_the_allocator_settings() {
        assert!(keep_freed_memory(), "mallopt refused a threshold");
    }
}
