//! CPU time of the calling thread, for benchmarks on a shared machine where wall time is inflated by
//! other load (see `research/tag-anchors.md` §0: thread CPU time is the figure to compare).
//!
//! Implementation note: read from Linux's `/proc/thread-self/schedstat` (first field: nanoseconds on
//! CPU), which needs neither `unsafe` nor a new dependency. Reading costs some microseconds, so measure
//! around a batch of repeats, not one short call. Elsewhere the functions return `None`.

/// Nanoseconds this thread has spent on a CPU, or `None` where the kernel does not say.
pub fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Measures `f`'s thread CPU time in seconds (`None` where unavailable) along with its result.
pub fn measure<T>(f: impl FnOnce() -> T) -> (T, Option<f64>) {
    let start = thread_cpu_ns();
    let out = f();
    let end = thread_cpu_ns();
    let cpu = match (start, end) {
        (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 * 1e-9),
        _ => None,
    };
    (out, cpu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn busy_loop_uses_cpu_time() {
        let (sum, cpu) = measure(|| (0..50_000_000u64).map(std::hint::black_box).sum::<u64>());
        assert_eq!(sum, 50_000_000 * 49_999_999 / 2);
        // Linux always says (the module's source). Fifty million additions take tens of milliseconds,
        // several scheduler ticks (the kernel accounts run time at ticks and switches), so never zero.
        if cfg!(target_os = "linux") {
            let cpu = cpu.expect("Linux reports thread CPU time");
            assert!(cpu > 0.0 && cpu < 10.0, "cpu {cpu} s");
        }
    }
}
