//! CPU time of the calling thread, for benchmarks on a shared machine where wall time is inflated by
//! other load (see `research/tag-anchors.md` §0: thread CPU time is the figure to compare).
//!
//! Implementation note: read with `clock_gettime(CLOCK_THREAD_CPUTIME_ID)`, which the kernel brings up
//! to date at the call. `/proc/thread-self/schedstat` (read here before) only advances at scheduler
//! ticks and switches: on this kind of machine a 1.5 ms busy loop read as 0 or 4 ms, so per-frame
//! readings were useless and a whole method had to be read at once. One reading is a system call
//! (about a microsecond), small beside a frame's run.

/// Nanoseconds this thread has spent on a CPU, or `None` where the system does not say.
#[cfg(unix)]
pub fn thread_cpu_ns() -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call, and
    // CLOCK_THREAD_CPUTIME_ID needs nothing else.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return None;
    }
    Some(u64::try_from(ts.tv_sec).ok()? * 1_000_000_000 + u64::try_from(ts.tv_nsec).ok()?)
}

/// Nanoseconds this thread has spent on a CPU: not available off Unix.
#[cfg(not(unix))]
pub fn thread_cpu_ns() -> Option<u64> {
    None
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
        if cfg!(unix) {
            let cpu = cpu.expect("Unix reports thread CPU time");
            assert!(cpu > 0.0 && cpu < 10.0, "cpu {cpu} s");
        }
    }

    /// The reason for `clock_gettime`: a piece of work of about a millisecond reads as such, not as 0
    /// or a whole scheduler tick (4 ms), so one frame's run can be timed on its own. Fixed work, not a
    /// wall-clock spin, so that other load on the machine cannot change the reading.
    #[test]
    fn a_millisecond_of_work_reads_as_about_a_millisecond() {
        if !cfg!(unix) {
            return;
        }
        let mut ms: Vec<f64> = (0..15)
            .map(|_| {
                let (_, cpu) = measure(|| (0..1_000_000u64).map(std::hint::black_box).sum::<u64>());
                cpu.unwrap_or(0.0) * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        // A million black-boxed additions take 0.3–2 ms on any machine the project targets; a tick
        // counter would read 0 or 4.
        let median = ms[ms.len() / 2];
        assert!(
            median > 0.05 && median < 3.5,
            "median {median} ms of {ms:?}"
        );
    }
}
