//! Allocator tuning for the tensor-heavy commands (training, inference, the policy bench).

/// Makes glibc's malloc serve large blocks from its heap and keep what is freed for reuse, rather
/// than mapping every large block fresh and unmapping it on free. A training step allocates and frees
/// gigabytes of activations; with fresh mappings each step faults every page of them in again and the
/// kernel zeroes each one, which on a VM whose host reclaims freed guest memory cost two thirds of the
/// step (`bench policy`, paper size, batch 256: 17.5 s a step with fresh mappings, 5.4 s with reuse).
/// The process keeps its peak heap instead.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
pub fn keep_freed_memory() {
    // SAFETY: mallopt only changes malloc's tuning (under malloc's own lock); it takes plain
    // integers and touches no memory of ours.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// Other C libraries keep their own policy.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn keep_freed_memory() {}
