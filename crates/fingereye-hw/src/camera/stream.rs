//! The supervised capture thread: open, read, report, retry, rejoin; newest-frame publishing.

use super::{CameraConfig, CameraError, Frame, FrameSource, SourceOpener};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How a [`CameraStream`] supervises its source.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamConfig {
    /// Time between reconnection attempts after an error (default: 1 s).
    pub retry_interval: Duration,
    /// Frame buffers kept for reuse; more are allocated while consumers hold on to frames
    /// (default: 4).
    pub pool_size: usize,
    /// Most gap ranges kept in [`CameraStatus::gaps`]; older ones are dropped, still counted in
    /// `dropped` (default: 10 000).
    pub max_gaps: usize,
}

impl Default for StreamConfig {
    fn default() -> Self {
        StreamConfig {
            retry_interval: Duration::from_secs(1),
            pool_size: 4,
            max_gaps: 10_000,
        }
    }
}

impl StreamConfig {
    /// The supervision settings of a camera config (its `retry_interval_s`).
    pub fn from_camera(config: &CameraConfig) -> Self {
        StreamConfig {
            retry_interval: config.retry_interval(),
            ..StreamConfig::default()
        }
    }
}

/// What a [`CameraStream`] has seen so far.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CameraStatus {
    /// The stream's name.
    pub name: String,
    /// Whether a source is open and streaming now.
    pub connected: bool,
    /// Frames delivered.
    pub frames: u64,
    /// Frames never delivered: driver drops, bad frames and frames missed while disconnected
    /// (the total length of all gaps, including any trimmed from `gaps`).
    pub dropped: u64,
    /// Frames that arrived but failed to decode (also counted in `dropped`).
    pub decode_errors: u64,
    /// Times a streaming source failed and was closed.
    pub disconnects: u64,
    /// Times a source was opened again after the first.
    pub reconnects: u64,
    /// Failed open attempts.
    pub open_failures: u64,
    /// The newest error, naming the camera and the cause (kept after a rejoin).
    pub last_error: Option<String>,
    /// Inclusive ranges of stream sequence numbers that were never delivered, oldest first.
    pub gaps: Vec<(u64, u64)>,
    /// Sequence number of the newest delivered frame.
    pub last_seq: Option<u64>,
    /// The open source's description, or the last one's.
    pub source: Option<String>,
    /// The source reported the end of its stream; the thread has finished.
    pub ended: bool,
}

struct Shared {
    latest: Option<Arc<Frame>>,
    status: CameraStatus,
    stop: bool,
    subscribers: Vec<SyncSender<Arc<Frame>>>,
}

struct Inner {
    state: Mutex<Shared>,
    changed: Condvar,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A poisoned lock means a panic while holding it; the data is plain values, still usable.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn stopped(&self) -> bool {
        self.lock().stop
    }

    /// Sleeps up to `duration`, waking early on stop; returns whether stop was asked.
    fn sleep_unless_stopped(&self, duration: Duration) -> bool {
        let deadline = Instant::now() + duration;
        let mut guard = self.lock();
        while !guard.stop {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            guard = match self.changed.wait_timeout(guard, deadline - now) {
                Ok((guard, _)) => guard,
                Err(poisoned) => poisoned.into_inner().0,
            };
        }
        true
    }
}

/// A supervised capture thread: opens, reads, on error reports, retries every `retry_interval`,
/// rejoins.
///
/// Consumers take the newest frame ([`CameraStream::latest`], [`CameraStream::wait_newer`]) or
/// every frame ([`CameraStream::subscribe`]). Frames lost to the driver, to decoding or to a
/// disconnect are never replaced: their sequence numbers are skipped and listed in
/// [`CameraStatus::gaps`].
pub struct CameraStream {
    inner: Arc<Inner>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CameraStream {
    /// Starts the capture thread for `opener`; it first opens the source at once.
    pub fn spawn(name: &str, opener: Box<dyn SourceOpener>, config: StreamConfig) -> Self {
        Self::start(name, opener, config, Vec::new())
    }

    /// Like [`CameraStream::spawn`], with a [`CameraStream::subscribe`] channel that already
    /// exists when the first frame arrives, so it sees every frame.
    pub fn spawn_with_subscriber(
        name: &str,
        opener: Box<dyn SourceOpener>,
        config: StreamConfig,
        capacity: usize,
    ) -> (Self, Receiver<Arc<Frame>>) {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        (Self::start(name, opener, config, vec![tx]), rx)
    }

    fn start(
        name: &str,
        opener: Box<dyn SourceOpener>,
        config: StreamConfig,
        subscribers: Vec<SyncSender<Arc<Frame>>>,
    ) -> Self {
        let inner = Arc::new(Inner {
            state: Mutex::new(Shared {
                latest: None,
                status: CameraStatus {
                    name: name.to_owned(),
                    ..CameraStatus::default()
                },
                stop: false,
                subscribers,
            }),
            changed: Condvar::new(),
        });
        let worker = Worker {
            name: name.to_owned(),
            inner: Arc::clone(&inner),
            config,
            mapper: SeqMapper::default(),
            pool: Vec::new(),
        };
        let thread = std::thread::Builder::new()
            .name(format!("camera-{name}"))
            .spawn(move || worker.run(opener));
        let thread = match thread {
            Ok(handle) => Some(handle),
            Err(e) => {
                let mut guard = inner.lock();
                guard.status.last_error = Some(format!(
                    "camera {name:?}: could not start its capture thread: {e}"
                ));
                guard.status.ended = true;
                None
            }
        };
        CameraStream { inner, thread }
    }

    /// The newest frame, without waiting.
    pub fn latest(&self) -> Option<Arc<Frame>> {
        self.inner.lock().latest.clone()
    }

    /// Waits up to `timeout` for a frame with `seq > after_seq` (any frame when `None`) and
    /// returns the newest such frame; `None` on timeout or when the stream has stopped.
    pub fn wait_newer(&self, after_seq: Option<u64>, timeout: Duration) -> Option<Arc<Frame>> {
        let deadline = Instant::now() + timeout;
        let mut guard = self.inner.lock();
        loop {
            if let Some(frame) = &guard.latest {
                if after_seq.is_none_or(|after| frame.seq > after) {
                    return Some(Arc::clone(frame));
                }
            }
            if guard.stop || guard.status.ended {
                return None;
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            guard = match self.inner.changed.wait_timeout(guard, deadline - now) {
                Ok((guard, _)) => guard,
                Err(poisoned) => poisoned.into_inner().0,
            };
        }
    }

    /// Every frame from now on, through a channel holding up to `capacity` frames; frames that
    /// find it full are not sent (the consumer is too slow), which the status does not count.
    pub fn subscribe(&self, capacity: usize) -> Receiver<Arc<Frame>> {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        self.inner.lock().subscribers.push(tx);
        rx
    }

    /// A snapshot of the stream's counters and errors.
    pub fn status(&self) -> CameraStatus {
        self.inner.lock().status.clone()
    }

    /// Stops the capture thread and waits for it (at most one blocking read, bounded by the
    /// source's read timeout).
    pub fn stop(mut self) {
        self.shutdown();
    }

    /// Asks the capture thread to stop without waiting for it (for a stream shared behind an
    /// `Arc`); dropping the last handle then joins it. Waiters in `wait_newer` return `None`.
    pub fn request_stop(&self) {
        self.inner.lock().stop = true;
        self.inner.changed.notify_all();
    }

    fn shutdown(&mut self) {
        self.request_stop();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                tracing::error!("camera capture thread panicked outside its guarded calls");
            }
        }
    }
}

impl Drop for CameraStream {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Maps each source's sequence numbers onto the stream's, which never restart.
#[derive(Clone, Debug, Default)]
pub(crate) struct SeqMapper {
    last_stream: Option<u64>,
    last_src: Option<u64>,
    last_ts: Option<u64>,
    period_ns: Option<u64>,
}

impl SeqMapper {
    /// A new source starts; `period_ns` is its nominal frame period, if known.
    pub(crate) fn new_session(&mut self, period_ns: Option<u64>) {
        self.last_src = None;
        if period_ns.is_some() {
            self.period_ns = period_ns;
        }
    }

    /// The stream sequence number and `dropped_before` of a source frame.
    pub(crate) fn map(&mut self, src_seq: u64, timestamp_ns: u64) -> (u64, u64) {
        let (seq, dropped) = match (self.last_stream, self.last_src) {
            // The first frame ever: frames before it (seq > 0) were lost.
            (None, _) => (src_seq, src_seq),
            // Same source: its own numbering says how many were dropped.
            (Some(last), Some(last_src)) => {
                // A source whose numbering does not advance is taken to mean the next frame.
                let delta = src_seq.saturating_sub(last_src).max(1);
                if let (Some(last_ts), None) = (self.last_ts, self.period_ns) {
                    let dt = timestamp_ns.saturating_sub(last_ts) / delta;
                    if dt > 0 {
                        self.period_ns = Some(dt);
                    }
                }
                (last + delta, delta - 1)
            }
            // A new source after a disconnect: count the frame periods that went by.
            (Some(last), None) => {
                let missed = match (self.last_ts, self.period_ns) {
                    (Some(last_ts), Some(period)) if timestamp_ns > last_ts && period > 0 => {
                        ((timestamp_ns - last_ts + period / 2) / period).saturating_sub(1)
                    }
                    _ => 0,
                };
                (last + missed + 1, missed)
            }
        };
        self.last_stream = Some(seq);
        self.last_src = Some(src_seq);
        self.last_ts = Some(timestamp_ns);
        (seq, dropped)
    }
}

/// Why a session ended.
enum SessionEnd {
    Stop,
    Failed,
    Ended,
}

struct Worker {
    name: String,
    inner: Arc<Inner>,
    config: StreamConfig,
    mapper: SeqMapper,
    /// Published frames kept for reuse once no consumer holds them.
    pool: Vec<Arc<Frame>>,
}

fn panic_message(panic: Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_owned())
}

/// An error and its sources, "outer: inner: innermost", for the status line.
fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// Runs `f`, turning a panic (e.g. inside a driver wrapper) into an error message.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(panic_message)
}

impl Worker {
    fn run(mut self, mut opener: Box<dyn SourceOpener>) {
        let mut sessions = 0u64;
        while !self.inner.stopped() {
            let opened = guarded(|| opener.open());
            let source = match opened {
                Ok(Ok(source)) => source,
                Ok(Err(e)) => {
                    self.report(|s| s.open_failures += 1, &error_chain(&e));
                    if self.inner.sleep_unless_stopped(self.config.retry_interval) {
                        break;
                    }
                    continue;
                }
                Err(panic) => {
                    self.report(
                        |s| s.open_failures += 1,
                        &format!("opening panicked: {panic}"),
                    );
                    if self.inner.sleep_unless_stopped(self.config.retry_interval) {
                        break;
                    }
                    continue;
                }
            };
            sessions += 1;
            let describe = guarded(|| source.describe())
                .unwrap_or_else(|p| format!("(describe panicked: {p})"));
            tracing::info!(camera = %self.name, source = %describe, "camera connected");
            {
                let mut guard = self.inner.lock();
                guard.status.connected = true;
                guard.status.source = Some(describe);
                if sessions > 1 {
                    guard.status.reconnects += 1;
                }
            }
            let end = self.session(source);
            match end {
                SessionEnd::Stop => break,
                SessionEnd::Ended => {
                    self.inner.lock().status.ended = true;
                    self.inner.changed.notify_all();
                    break;
                }
                SessionEnd::Failed => {
                    if self.inner.sleep_unless_stopped(self.config.retry_interval) {
                        break;
                    }
                }
            }
        }
        let mut guard = self.inner.lock();
        guard.status.connected = false;
        guard.subscribers.clear();
        drop(guard);
        self.inner.changed.notify_all();
    }

    /// Records an error in the status (prefixed with the camera name unless it already has it)
    /// and logs it: the one place camera errors are handled.
    fn report(&self, update: impl FnOnce(&mut CameraStatus), message: &str) {
        let message = if message.starts_with("camera ") {
            message.to_owned()
        } else {
            format!("camera {:?}: {message}", self.name)
        };
        let mut guard = self.inner.lock();
        // A camera that stays away fails every retry the same way: log the first one only.
        if guard.status.last_error.as_deref() == Some(message.as_str()) {
            tracing::debug!("{message}");
        } else {
            tracing::warn!("{message}");
        }
        update(&mut guard.status);
        guard.status.last_error = Some(message);
        drop(guard);
        self.inner.changed.notify_all();
    }

    fn take_buffer(&mut self) -> Arc<Frame> {
        if let Some(i) = self.pool.iter().position(|f| Arc::strong_count(f) == 1) {
            return self.pool.swap_remove(i);
        }
        Arc::new(Frame::empty())
    }

    fn session(&mut self, mut source: Box<dyn FrameSource>) -> SessionEnd {
        let period = guarded(|| source.nominal_period_ns()).ok().flatten();
        self.mapper.new_session(period);
        let end = loop {
            if self.inner.stopped() {
                break SessionEnd::Stop;
            }
            let mut frame = self.take_buffer();
            let Some(slot) = Arc::get_mut(&mut frame) else {
                continue;
            };
            match guarded(|| source.next_frame_into(slot)) {
                Ok(Ok(())) => self.publish(frame),
                Ok(Err(e)) if e.is_frame_error() => {
                    self.pool.push(frame);
                    self.report(|s| s.decode_errors += 1, &error_chain(&e));
                }
                Ok(Err(e @ CameraError::EndOfStream { .. })) => {
                    self.report(|s| s.connected = false, &error_chain(&e));
                    break SessionEnd::Ended;
                }
                Ok(Err(e)) => {
                    self.report(
                        |s| {
                            s.connected = false;
                            s.disconnects += 1;
                        },
                        &error_chain(&e),
                    );
                    break SessionEnd::Failed;
                }
                Err(panic) => {
                    self.report(
                        |s| {
                            s.connected = false;
                            s.disconnects += 1;
                        },
                        &format!("reading panicked: {panic}"),
                    );
                    break SessionEnd::Failed;
                }
            }
        };
        if let Err(panic) = guarded(move || drop(source)) {
            self.report(|_| {}, &format!("closing panicked: {panic}"));
        }
        end
    }

    fn publish(&mut self, mut frame: Arc<Frame>) {
        let Some(slot) = Arc::get_mut(&mut frame) else {
            return;
        };
        let (seq, dropped) = self.mapper.map(slot.seq, slot.timestamp_ns);
        slot.seq = seq;
        slot.dropped_before = dropped;
        let mut guard = self.inner.lock();
        let status = &mut guard.status;
        status.frames += 1;
        status.last_seq = Some(seq);
        if dropped > 0 {
            status.dropped += dropped;
            status.gaps.push((seq - dropped, seq - 1));
            if status.gaps.len() > self.config.max_gaps {
                let excess = status.gaps.len() - self.config.max_gaps;
                status.gaps.drain(..excess);
            }
        }
        guard
            .subscribers
            .retain(|tx| match tx.try_send(Arc::clone(&frame)) {
                Ok(()) | Err(TrySendError::Full(_)) => true,
                Err(TrySendError::Disconnected(_)) => false,
            });
        guard.latest = Some(Arc::clone(&frame));
        drop(guard);
        self.inner.changed.notify_all();
        self.pool.push(frame);
        if self.pool.len() > self.config.pool_size.max(2) {
            self.pool.remove(0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_mapper_counts_drops_and_disconnect_gaps() {
        let mut m = SeqMapper::default();
        m.new_session(Some(40));
        assert_eq!(m.map(0, 1000), (0, 0));
        assert_eq!(m.map(1, 1040), (1, 0));
        assert_eq!(m.map(3, 1120), (3, 1), "source seq jump of 2 is one drop");
        // A new source restarts its numbering at 0; 5 periods passed → 4 frames missed.
        m.new_session(None);
        assert_eq!(m.map(0, 1320), (8, 4));
        assert_eq!(m.map(1, 1360), (9, 0));
    }

    #[test]
    fn seq_mapper_without_period_learns_it() {
        let mut m = SeqMapper::default();
        m.new_session(None);
        assert_eq!(m.map(5, 100), (5, 5), "frames before the first are lost");
        assert_eq!(m.map(6, 110), (6, 0));
        m.new_session(None);
        assert_eq!(m.map(0, 140), (9, 2));
    }
}
