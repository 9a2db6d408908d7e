//! The pieces of the rig's recording loop that belong to the hardware: the loop settings (TOML
//! `[record]`), the camera feeds as they are recorded, the follower arm under joint servo control and
//! the teleoperation leader's actions. The loop itself (observation, action sources, deadline
//! scheduling, recording) is `fingereye_episode::rig`, shared with the twin.

use std::sync::Arc;

use fingereye_control::DeviceError;
use fingereye_data::{CameraModel, CameraRole};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraStream, StereoSplit};
use crate::teleop::{LeaderClient, ARM_JOINTS, LEAP_JOINTS};

/// Loop settings (TOML `[record]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Tick rate, Hz (the authors record at 10 Hz).
    pub rate_hz: f64,
    /// Largest age of any stream's sample at the tick before the step is rejected, s.
    pub max_skew_s: f64,
    /// Recorded image size (w, h) (the authors' 256 × 192).
    pub image_size: (u32, u32),
    /// Consecutive failed action requests (e.g. teleop timeouts) tolerated before the loop stops.
    pub max_action_failures: u32,
    /// The last part of each wait is a busy wait, for a tight deadline, s.
    pub spin_s: f64,
    /// What becomes of the open episode when a fault, a signal or a panic ends the loop.
    pub on_fault: OpenEpisode,
}

/// What becomes of the open episode when the loop is ended by a fault (TOML `on_fault`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OpenEpisode {
    /// Commit what it holds, marked with `ended_by` (nothing recorded is lost).
    Commit,
    /// Discard it.
    Discard,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            max_skew_s: 0.1,
            image_size: (256, 192),
            max_action_failures: 10,
            spin_s: 0.001,
            on_fault: OpenEpisode::Commit,
        }
    }
}

impl LoopConfig {
    /// Checks the settings, naming the offending field.
    pub fn validate(&self) -> Result<(), RecordError> {
        let bad =
            |field: &'static str, message: String| Err(RecordError::Config { field, message });
        if !(self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return bad(
                "rate_hz",
                format!("{} Hz must be in (0, 1000]", self.rate_hz),
            );
        }
        if !(self.max_skew_s > 0.0) || !self.max_skew_s.is_finite() {
            return bad(
                "max_skew_s",
                format!("{} s must be positive", self.max_skew_s),
            );
        }
        if self.image_size.0 == 0 || self.image_size.1 == 0 {
            return bad("image_size", "must be positive".into());
        }
        if !(self.spin_s >= 0.0) || self.spin_s * self.rate_hz >= 0.5 {
            return bad(
                "spin_s",
                format!("{} s is negative or over half a period", self.spin_s),
            );
        }
        Ok(())
    }
}

/// What the loop can fail with.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A setting is unusable.
    #[error("record config: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why.
        message: String,
    },
    /// A camera's frames cannot be recorded as configured.
    #[error("camera {camera:?}: {message}")]
    Camera {
        /// The camera.
        camera: String,
        /// Why.
        message: String,
    },
    /// A camera's frame could not be cut into the module's two eyes.
    #[error("camera {camera:?}: splitting the frame into its eyes")]
    Split {
        /// The module.
        camera: String,
        /// The camera layer's reason.
        #[source]
        source: Box<crate::camera::CameraError>,
    },
    /// The dataset refused a write.
    #[error("dataset: {0}")]
    Data(#[from] fingereye_data::DataError),
}

/// One camera stream as the loop records it.
#[derive(Clone)]
pub struct CameraFeed {
    /// The stream.
    pub stream: Arc<CameraStream>,
    /// Side-by-side FingerEye module or a single camera.
    pub kind: FeedKind,
    /// The lens of each eye (tip, root) or of the camera, at the capture resolution.
    pub intrinsics: Vec<CameraModel>,
}

/// How a feed's frames become recorded images.
#[derive(Clone)]
pub enum FeedKind {
    /// A FingerEye module: recorded as `<module>_tip` and `<module>_root`.
    Stereo {
        /// Module name (e.g. `index`).
        module: String,
        /// The split.
        split: StereoSplit,
        /// Eye size (px).
        eye_size: (u32, u32),
    },
    /// Any other camera (the wrist camera), recorded under its name.
    Mono {
        /// Recorded name.
        name: String,
        /// Role in the dataset.
        role: CameraRole,
        /// Frame size (px).
        size: (u32, u32),
    },
}

/// A joint-space action for the follower.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action {
    /// Hand joint targets, rad.
    pub hand: [f64; LEAP_JOINTS],
    /// Arm joint targets, rad (None: the arm holds).
    pub arm: Option<[f64; ARM_JOINTS]>,
}

/// The teleoperation leader's actions: hand only, or arm and hand.
pub struct TeleopActions {
    /// The follower's client of the leader.
    pub client: LeaderClient,
    /// Whether the leader's arm drives the follower's arm (`get_all_joint_values`).
    pub with_arm: bool,
}

impl TeleopActions {
    /// The leader's joints now, as the follower's targets.
    pub fn act(&mut self) -> Result<Action, DeviceError> {
        if self.with_arm {
            let a = self.client.all_angles()?;
            Ok(Action {
                hand: a.hand,
                arm: a.arm,
            })
        } else {
            Ok(Action {
                hand: self.client.leap_angles()?,
                arm: None,
            })
        }
    }
}

/// A follower arm under joint servo control.
pub trait FollowerArm {
    /// The arm's joints by name, base first (what a recording names its components by).
    fn joint_group(&self) -> fingereye_control::JointGroup {
        fingereye_control::JointGroup::xarm7()
    }
    /// Measured joints, rad.
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError>;
    /// Streams a joint target (the arm's own safety layer checks it).
    fn servo_joints(&mut self, target: &[f64; ARM_JOINTS]) -> Result<(), DeviceError>;
    /// Stops all motion.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

impl FollowerArm for crate::xarm::XArm {
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError> {
        Ok(self.joint_positions()?)
    }

    fn servo_joints(&mut self, target: &[f64; ARM_JOINTS]) -> Result<(), DeviceError> {
        Ok(crate::xarm::XArm::servo_joints(self, target)?)
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(self.stop_arm()?)
    }
}
