//! The hardware-neutral interfaces the control loops are written against, their clocks, and the
//! crate's error type.

use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use fingereye_sense::OnsetError;
use nalgebra::Vector3;

/// The driver's own error under a [`DeviceError`].
pub type DeviceCause = Box<dyn std::error::Error + Send + Sync>;

/// What a device call failed with, sorted by what the caller can do about it; the driver's own error is
/// the source.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The device did not answer in time (a retry, a longer timeout or a slower rate may help).
    #[error("timed out: {0}")]
    Timeout(#[source] DeviceCause),
    /// The device answered with something malformed or unexpected (wiring, noise, firmware).
    #[error("protocol error: {0}")]
    Protocol(#[source] DeviceCause),
    /// The device stopped or refused for safety: a controller fault, a limit, a hardware error, an
    /// operator's stop. Do not retry blindly.
    #[error("safety stop: {0}")]
    SafetyStop(#[source] DeviceCause),
    /// The call itself was wrong (a bad length, a non-finite value, a bad configuration).
    #[error("bad request: {0}")]
    BadRequest(#[source] DeviceCause),
    /// The connection or port is gone.
    #[error("disconnected: {0}")]
    Disconnected(#[source] DeviceCause),
    /// Anything else the driver reports.
    #[error(transparent)]
    Other(DeviceCause),
}

impl DeviceError {
    /// A [`DeviceError::BadRequest`] with a message.
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::BadRequest(message.into().into())
    }

    /// A [`DeviceError::SafetyStop`] with a message.
    pub fn safety_stop(message: impl Into<String>) -> Self {
        Self::SafetyStop(message.into().into())
    }

    /// The driver's own error (downcast it to the driver's type for its details).
    pub fn cause(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        match self {
            Self::Timeout(c)
            | Self::Protocol(c)
            | Self::SafetyStop(c)
            | Self::BadRequest(c)
            | Self::Disconnected(c)
            | Self::Other(c) => c.as_ref(),
        }
    }

    /// Whether the device did not answer in time.
    pub fn is_timeout(&self) -> bool {
        matches!(self, Self::Timeout(_))
    }

    /// Whether the device stopped or refused for safety.
    pub fn is_safety_stop(&self) -> bool {
        matches!(self, Self::SafetyStop(_))
    }
}

/// A driver message that fits none of the kinds.
impl From<String> for DeviceError {
    fn from(message: String) -> Self {
        Self::Other(message.into())
    }
}

/// A driver message that fits none of the kinds.
impl From<&str> for DeviceError {
    fn from(message: &str) -> Self {
        Self::Other(message.into())
    }
}

/// A position-controlled multi-joint hand. Joint positions in radians.
pub trait Hand {
    /// Number of joints; command and read slices have this length.
    fn joint_count(&self) -> usize;
    /// The hand's joints by name, in command order (what a recording names its components by). The
    /// default names them `hand_0`, `hand_1`, ...; drivers of a known hand override it.
    fn joint_group(&self) -> crate::JointGroup {
        crate::JointGroup::numbered("hand", "hand_", 0, self.joint_count())
    }
    /// Sends joint position targets.
    fn command_positions(&mut self, positions: &[f64]) -> Result<(), DeviceError>;
    /// Reads the measured joint positions into `out`.
    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), DeviceError>;
    /// Puts the hand in its safe state when a run ends, however it ends. The default holds the
    /// measured pose (targets set to where the joints are, so a half-executed motion goes no further);
    /// drivers with a configured choice (hold or limp) override it.
    fn go_safe(&mut self) -> Result<(), DeviceError> {
        let mut q = vec![0.0; self.joint_count()];
        self.read_positions(&mut q)?;
        self.command_positions(&q)
    }
}

/// An arm under Cartesian velocity control.
pub trait Arm {
    /// Commands a linear velocity of the end effector in the arm base frame, m/s (held until the next
    /// command or [`stop`](Self::stop)).
    fn command_velocity(&mut self, velocity_mps: Vector3<f64>) -> Result<(), DeviceError>;
    /// Stops all motion.
    fn stop(&mut self) -> Result<(), DeviceError>;
    /// Leaves the arm safe when a run ends, however it ends. The default is [`stop`](Self::stop);
    /// drivers whose `stop` only pauses (a zero velocity, ready for the next command) override it with
    /// their controller's stop.
    fn go_safe(&mut self) -> Result<(), DeviceError> {
        self.stop()
    }
}

/// The newest processed frame of one FingerEye module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateReading {
    /// Frame sequence number of the module; a repeated number means no new frame.
    pub seq: u64,
    /// Capture timestamp on the controller's monotonic clock, ns.
    pub timestamp_ns: u64,
    /// Press depth −δz, metres; `None` when the frame gave no valid pose.
    pub press_depth_m: Option<f64>,
}

/// A source of FingerEye readings, one per module (sensor index).
pub trait PlateStream {
    /// Number of modules.
    fn module_count(&self) -> usize;
    /// The newest reading of `module`, `None` before its first frame. Must not block.
    fn latest(&mut self, module: usize) -> Result<Option<PlateReading>, DeviceError>;
}

/// A monotonic time source that can sleep until a deadline.
pub trait Clock {
    /// Now, ns since the clock's origin.
    fn now_ns(&self) -> u64;
    /// Returns no earlier than `deadline_ns` (at once when it is past).
    fn sleep_until(&mut self, deadline_ns: u64);
}

/// Wall-clock time from [`Instant`]; copies share the origin.
#[derive(Clone, Copy, Debug)]
pub struct MonotonicClock {
    origin: Instant,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        let now = self.now_ns();
        if deadline_ns > now {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now));
        }
    }
}

/// Simulated time that only moves when someone sleeps; clones share the same time, so a simulated
/// device holding a clone can inject a delay by sleeping. Deterministic.
#[derive(Clone, Debug, Default)]
pub struct SimClock {
    now: Rc<Cell<u64>>,
}

impl SimClock {
    /// A clock at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now: Rc::new(Cell::new(start_ns)),
        }
    }

    /// Moves time forward by `dt_ns` (a processing delay).
    pub fn advance(&self, dt_ns: u64) {
        self.now.set(self.now.get() + dt_ns);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.now.get()
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        self.now.set(self.now.get().max(deadline_ns));
    }
}

/// Which device a [`ControlError::Device`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceKind {
    /// The hand.
    Hand,
    /// The arm.
    Arm,
    /// The FingerEye stream.
    Stream,
}

impl std::fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Hand => "hand",
            Self::Arm => "arm",
            Self::Stream => "FingerEye stream",
        })
    }
}

/// Anything that stops a control loop.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// A configuration value is out of range.
    #[error("invalid grasp configuration: `{field}` = {value}: {rule}")]
    Config {
        /// The offending field, dotted path.
        field: String,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
    /// An onset detector or preset is invalid.
    #[error(transparent)]
    Onset(#[from] OnsetError),
    /// The hardware does not match the configuration.
    #[error("the {device} has {got} {what}, the configuration needs {need}")]
    Mismatch {
        /// Which device.
        device: DeviceKind,
        /// What is counted (joints, modules).
        what: &'static str,
        /// What the device has.
        got: usize,
        /// What the configuration needs.
        need: usize,
    },
    /// The hand is not at the initial pose, so the first interpolated command would jump.
    #[error(
        "hand joint {joint} is at {measured_rad:.4} rad, {:.4} rad from the initial pose \
         (tolerance {tolerance_rad:.4} rad)", (measured_rad - initial_rad).abs()
    )]
    NotAtInitialPose {
        /// The joint.
        joint: usize,
        /// Its measured position, rad.
        measured_rad: f64,
        /// The configured initial position, rad.
        initial_rad: f64,
        /// The accepted difference, rad.
        tolerance_rad: f64,
    },
    /// A sensed module delivered no new frame within the sensor timeout; the hand was frozen at its
    /// last command and the arm stopped.
    #[error(
        "FingerEye module {module} (finger `{finger}`) delivered no new frame for {last_frame_age_s:.3} s \
         (timeout {timeout_s:.3} s); hand frozen at its last command, arm stopped"
    )]
    SensorStalled {
        /// The module index.
        module: usize,
        /// The finger it senses.
        finger: String,
        /// Time since its last new frame (or since the start, if none came), s.
        last_frame_age_s: f64,
        /// The configured timeout, s.
        timeout_s: f64,
    },
    /// A sensed module delivered frames but no valid press depth within the sensor timeout (e.g. the
    /// plate left the view); the hand was frozen and the arm stopped.
    #[error(
        "FingerEye module {module} (finger `{finger}`) gave no valid press depth for {invalid_for_s:.3} s \
         (timeout {timeout_s:.3} s); hand frozen at its last command, arm stopped"
    )]
    SensorInvalid {
        /// The module index.
        module: usize,
        /// The finger it senses.
        finger: String,
        /// Time since its last valid frame (or since the start), s.
        invalid_for_s: f64,
        /// The configured timeout, s.
        timeout_s: f64,
    },
    /// A device call failed.
    #[error("{device}: {action} failed: {source}")]
    Device {
        /// Which device.
        device: DeviceKind,
        /// What was being done.
        action: &'static str,
        /// What the device said.
        #[source]
        source: DeviceError,
    },
}

impl ControlError {
    /// Builds a [`ControlError::Config`].
    pub fn config(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        rule: &'static str,
    ) -> Self {
        Self::Config {
            field: field.into(),
            value: value.to_string(),
            rule,
        }
    }
}

/// Adds device context to a device call's result.
pub(crate) fn dev<T>(
    r: Result<T, DeviceError>,
    device: DeviceKind,
    action: &'static str,
) -> Result<T, ControlError> {
    r.map_err(|source| ControlError::Device {
        device,
        action,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_clones_share_time_and_never_go_back() {
        let mut a = SimClock::new(5);
        let b = a.clone();
        a.sleep_until(100);
        assert_eq!(b.now_ns(), 100);
        b.advance(7);
        a.sleep_until(50); // already past: returns at once
        assert_eq!(a.now_ns(), 107);
        let m = MonotonicClock::new();
        let (t0, t1) = (m.now_ns(), m.now_ns());
        assert!(t1 >= t0);
    }

    #[test]
    fn errors_carry_their_context() {
        let e = dev::<()>(
            Err("bus timeout on id 3".into()),
            DeviceKind::Hand,
            "commanding joint positions",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "hand: commanding joint positions failed: bus timeout on id 3"
        );
    }
}
