//! The one clock every hardware stream is stamped with: Linux `CLOCK_MONOTONIC`, the clock V4L2
//! drivers stamp their buffers with, so camera frames, servo reads and arm reports compare directly.

/// Now on `CLOCK_MONOTONIC`, nanoseconds since an arbitrary origin (boot).
pub fn monotonic_ns() -> u64 {
    let now = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    let secs = u64::try_from(now.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(now.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

/// Converts a V4L2/`timeval`-style (seconds, microseconds) stamp on the same clock to nanoseconds.
pub fn timeval_ns(secs: i64, micros: i64) -> u64 {
    let secs = u64::try_from(secs).unwrap_or(0);
    let micros = u64::try_from(micros).unwrap_or(0);
    secs.saturating_mul(1_000_000_000)
        .saturating_add(micros.saturating_mul(1_000))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_moves_forward_with_std_sleep() {
        let a = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let b = monotonic_ns();
        assert!(b >= a + 5_000_000, "{a} -> {b}");
    }

    #[test]
    fn timeval_conversion() {
        assert_eq!(timeval_ns(2, 500), 2_000_500_000);
        assert_eq!(timeval_ns(-1, 0), 0);
    }
}
