//! Deadline scheduling of a fixed-period loop, and its timing statistics.
//!
//! Ticks start on the grid `start + k·period`. A tick whose work runs past the next deadline is an
//! overrun: the deadlines already passed are skipped (counted), and the loop waits for the next grid
//! point in the future. So ticks never burst to catch up and never start off the grid; a skipped tick
//! delays the motion by one period instead of doubling a step.

use serde::Serialize;

use crate::traits::{Clock, ControlError};

/// Lateness histogram bins per period, and how many periods it spans (later goes to the last bin).
const BINS_PER_PERIOD: u64 = 500;
const HIST_PERIODS: u64 = 2;

/// Timing of a deadline-scheduled loop, seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LoopStats {
    /// The period, s.
    pub period_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose work ran past the next deadline.
    pub overruns: u64,
    /// Deadlines skipped because of overruns.
    pub skipped_ticks: u64,
    /// Mean tick start time after its deadline, s.
    pub lateness_mean_s: f64,
    /// Median lateness, s (histogram bin upper edge, period/500 resolution).
    pub lateness_p50_s: f64,
    /// 95th-percentile lateness, s (same resolution).
    pub lateness_p95_s: f64,
    /// Largest lateness, s.
    pub lateness_max_s: f64,
    /// Mean work time per tick (tick start to the next wait), s.
    pub work_mean_s: f64,
    /// Largest work time per tick, s.
    pub work_max_s: f64,
}

/// One tick handed out by [`DeadlineScheduler::wait`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Ticks run before this one (since the scheduler was made, not reset by statistics).
    pub index: u64,
    /// The grid point this tick belongs to, ns.
    pub deadline_ns: u64,
    /// When it actually started, ns.
    pub start_ns: u64,
}

/// A fixed-period deadline scheduler; allocates only when made.
#[derive(Clone, Debug)]
pub struct DeadlineScheduler {
    period_ns: u64,
    next_ns: u64,
    index: u64,
    open_tick_start: Option<u64>,
    ticks: u64,
    overruns: u64,
    skipped: u64,
    late_sum_ns: u128,
    late_max_ns: u64,
    hist: Box<[u32]>,
    work_sum_ns: u128,
    work_n: u64,
    work_max_ns: u64,
}

impl DeadlineScheduler {
    /// A scheduler of period `period_s` whose first deadline is `start_ns`.
    pub fn new(period_s: f64, start_ns: u64) -> Result<Self, ControlError> {
        // At least a microsecond, so the histogram bins are at least 2 ns wide.
        if !(1e-6..=3600.0).contains(&period_s) {
            return Err(ControlError::config(
                "period_s",
                period_s,
                "must be within [1e-6, 3600] s",
            ));
        }
        Ok(Self {
            period_ns: (period_s * 1e9).round() as u64,
            next_ns: start_ns,
            index: 0,
            open_tick_start: None,
            ticks: 0,
            overruns: 0,
            skipped: 0,
            late_sum_ns: 0,
            late_max_ns: 0,
            hist: vec![0; (BINS_PER_PERIOD * HIST_PERIODS) as usize + 1].into_boxed_slice(),
            work_sum_ns: 0,
            work_n: 0,
            work_max_ns: 0,
        })
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline of the next tick, ns.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Ends the current tick (if any), handles an overrun, sleeps to the next deadline and starts the
    /// next tick.
    pub fn wait(&mut self, clock: &mut dyn Clock) -> Tick {
        let now = clock.now_ns();
        self.close_tick(now);
        // The first tick only sets the grid: starting late is lateness, not an overrun.
        if now > self.next_ns && self.index > 0 {
            // `now` is past `next_ns`: skip it and every later deadline not in the future.
            let missed = (now - self.next_ns) / self.period_ns + 1;
            self.overruns += 1;
            self.skipped += missed;
            self.next_ns += missed * self.period_ns;
        }
        clock.sleep_until(self.next_ns);
        let start = clock.now_ns();
        let late = start.saturating_sub(self.next_ns);
        self.late_sum_ns += u128::from(late);
        self.late_max_ns = self.late_max_ns.max(late);
        let bin = (late * BINS_PER_PERIOD / self.period_ns).min(self.hist.len() as u64 - 1);
        self.hist[bin as usize] += 1;
        self.ticks += 1;
        let tick = Tick {
            index: self.index,
            deadline_ns: self.next_ns,
            start_ns: start,
        };
        self.index += 1;
        self.next_ns += self.period_ns;
        self.open_tick_start = Some(start);
        tick
    }

    fn close_tick(&mut self, now_ns: u64) {
        if let Some(start) = self.open_tick_start.take() {
            let work = now_ns.saturating_sub(start);
            self.work_sum_ns += u128::from(work);
            self.work_n += 1;
            self.work_max_ns = self.work_max_ns.max(work);
        }
    }

    /// The statistics since the scheduler was made or last taken (the current tick's work not yet
    /// counted).
    pub fn stats(&self) -> LoopStats {
        let s = |ns: f64| ns * 1e-9;
        let bin_s = s(self.period_ns as f64 / BINS_PER_PERIOD as f64);
        let quantile = |q: f64| {
            let want = (q * self.ticks as f64).ceil().max(1.0) as u64;
            let mut cum = 0u64;
            for (i, &c) in self.hist.iter().enumerate() {
                cum += u64::from(c);
                if cum >= want {
                    return ((i + 1) as f64 * bin_s).min(s(self.late_max_ns as f64));
                }
            }
            s(self.late_max_ns as f64)
        };
        let mean = |sum: u128, n: u64| {
            if n == 0 {
                0.0
            } else {
                s(sum as f64 / n as f64)
            }
        };
        LoopStats {
            period_s: s(self.period_ns as f64),
            ticks: self.ticks,
            overruns: self.overruns,
            skipped_ticks: self.skipped,
            lateness_mean_s: mean(self.late_sum_ns, self.ticks),
            lateness_p50_s: if self.ticks == 0 { 0.0 } else { quantile(0.5) },
            lateness_p95_s: if self.ticks == 0 { 0.0 } else { quantile(0.95) },
            lateness_max_s: s(self.late_max_ns as f64),
            work_mean_s: mean(self.work_sum_ns, self.work_n),
            work_max_s: s(self.work_max_ns as f64),
        }
    }

    /// Closes the current tick at `now_ns`, returns the statistics and starts new ones; the grid is
    /// kept.
    pub fn take_stats(&mut self, now_ns: u64) -> LoopStats {
        self.close_tick(now_ns);
        let out = self.stats();
        self.ticks = 0;
        self.overruns = 0;
        self.skipped = 0;
        self.late_sum_ns = 0;
        self.late_max_ns = 0;
        self.hist.fill(0);
        self.work_sum_ns = 0;
        self.work_n = 0;
        self.work_max_ns = 0;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traits::SimClock;

    const MS: u64 = 1_000_000;

    #[test]
    fn overruns_skip_missed_deadlines_and_return_to_the_grid() {
        let mut clock = SimClock::new(5 * MS);
        let mut s = DeadlineScheduler::new(0.02, 5 * MS).unwrap();
        // Work per tick, ms: on time, 30 (one deadline missed), 65 (three missed), exactly 20 (the
        // deadline is met, not passed), then on time.
        let work = [3, 30, 4, 65, 1, 20, 2, 2];
        let mut starts = Vec::new();
        for w in work {
            let t = s.wait(&mut clock);
            assert_eq!(t.start_ns, t.deadline_ns, "a simulated sleep is exact");
            starts.push((t.start_ns - 5 * MS) / MS);
            clock.advance(w * MS);
        }
        assert_eq!(starts, [0, 20, 60, 80, 160, 180, 200, 220]);
        let st = s.take_stats(clock.now_ns());
        assert_eq!((st.ticks, st.overruns, st.skipped_ticks), (8, 2, 4));
        assert_eq!(st.lateness_max_s, 0.0);
        assert!((st.work_max_s - 0.065).abs() < 1e-12);
        assert!((st.work_mean_s - 127e-3 / 8.0).abs() < 1e-12);
        assert_eq!(s.stats().ticks, 0, "taken stats restart");
    }

    #[test]
    fn a_late_first_tick_is_late_not_an_overrun() {
        let mut clock = SimClock::new(3 * MS);
        let mut s = DeadlineScheduler::new(0.02, 0).unwrap();
        assert_eq!(s.wait(&mut clock).start_ns, 3 * MS);
        assert_eq!(s.wait(&mut clock).start_ns, 20 * MS);
        let st = s.stats();
        assert_eq!((st.ticks, st.overruns, st.skipped_ticks), (2, 0, 0));
        assert!((st.lateness_max_s - 0.003).abs() < 1e-12);
    }

    #[test]
    fn lateness_quantiles_come_from_the_histogram() {
        // A clock that wakes up late by a scripted amount.
        struct Late {
            now: u64,
            late: Vec<u64>,
        }
        impl Clock for Late {
            fn now_ns(&self) -> u64 {
                self.now
            }
            fn sleep_until(&mut self, d: u64) {
                self.now = self.now.max(d) + self.late.pop().unwrap_or(0);
            }
        }
        // 100 ticks: 90 late by 0.1 ms, 10 late by 2 ms (popped from the end).
        let mut late = vec![100_000u64; 90];
        late.extend([2 * MS; 10]);
        late.reverse();
        let mut clock = Late { now: 0, late };
        let mut s = DeadlineScheduler::new(0.02, 0).unwrap();
        for _ in 0..100 {
            s.wait(&mut clock);
        }
        let st = s.stats();
        assert_eq!((st.ticks, st.overruns), (100, 0));
        let bin = 0.02 / 500.0;
        assert!(st.lateness_p50_s > 1e-4 - 1e-12 && st.lateness_p50_s <= 1e-4 + bin);
        assert!(st.lateness_p95_s > 2e-3 - 1e-12 && st.lateness_p95_s <= 2e-3 + 1e-12);
        assert!((st.lateness_max_s - 2e-3).abs() < 1e-12);
        assert!((st.lateness_mean_s - (90.0 * 1e-4 + 10.0 * 2e-3) / 100.0).abs() < 1e-12);
        assert!(DeadlineScheduler::new(0.0, 0).is_err());
        assert!(DeadlineScheduler::new(f64::NAN, 0).is_err());
    }
}
