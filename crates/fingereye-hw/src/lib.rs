//! Real-hardware drivers and the rig-level loops for fingereye, each with a faithful fake used by
//! the tests:
//!
//! - [`camera`]: UVC capture through V4L2 (MJPEG decoded with zune-jpeg), devices found by USB port
//!   path or serial, a supervised capture thread per device that reports, retries and rejoins an
//!   unplugged camera and lists the frames it never delivered; FingerEye stereo splitting; a fake
//!   camera replaying MJPEG with injectable drops and unplugs.
//! - [`xarm`]: a UFACTORY xArm7 client written over `std::net::TcpStream` (the private Modbus-TCP
//!   framing on port 502 and the real-time report streams), with a safety layer (joint/Cartesian
//!   speed limits, joint limits, a workspace box; any controller error or warning stops the arm) and
//!   [`xarm::fake::FakeXArm`], a loopback controller speaking the same framing.
//! - [`dxl`]: Dynamixel Protocol 2.0: our packet layer (the fakes' side and the parser fuzz tests),
//!   the `dynamixel2` client for the real rig ([`dxl::Dynamixel2Client`]), the LEAP Hand driver
//!   [`dxl::leap::LeapHand`] over either, and emulated servos in process ([`dxl::fake::FakeBus`]) or
//!   on a pseudo-terminal ([`dxl::pty::PtyFakeBus`]) with injectable faults.
//! - [`teleop`]: the authors' ZeroMQ leader–follower protocol, both ends, validated.
//! - [`sensing_service`]: the live sensing service (one pipeline thread per module).
//! - [`record`]: the deadline-scheduled 10 Hz loop shared by recording and deployment.
//! - [`rig`]: the rig file (`RIG.toml`) and [`fake_rig`], the whole rig made of fakes.
//!
//! The drivers implement the control crate's traits: [`fingereye_control::Hand`] for the LEAP Hand
//! and [`fingereye_control::Arm`] for the xArm. SI units inside (rad, m, m/s, A); the xArm's wire
//! millimetres and the servos' ticks are converted at the protocol edge. Every stream is stamped on
//! `CLOCK_MONOTONIC` ([`clock`]).
//!
//! # Quick start
//!
//! Drive the LEAP Hand driver against sixteen emulated servos in process (on the rig the same driver
//! takes a serial port), through the control crate's [`fingereye_control::Hand`] trait:
//!
//! ```rust
//! use fingereye_control::Hand;
//! use fingereye_hw::dxl::fake::{addr, FakeBus};
//! use fingereye_hw::dxl::leap::{LeapConfig, LeapHand};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let bus = FakeBus::leap();
//! let mut hand = LeapHand::new(bus.clone(), LeapConfig::default())?;
//! hand.initialize()?; // current-based position mode, the authors' gains and current limit, torque on
//! let target: Vec<f64> = (0..16).map(|j| 0.1 * (j % 5) as f64 - 0.1).collect();
//! hand.command_positions(&target)?;
//! // Motor zero is joint −π: joint 3 at 0.2 rad is servo 3 at round((0.2 + π) · 4096 / 2π) = 2178 ticks.
//! // `bus.state()` locks the emulated servos: read what is needed and let go within one statement.
//! let goal = i32::from_le_bytes(bus.state().servos[3].table[addr::GOAL_POSITION..][..4].try_into()?);
//! assert_eq!(goal, 2178);
//! let mut measured = vec![0.0; hand.joint_count()];
//! hand.read_positions(&mut measured)?;
//! for (q, want) in measured.iter().zip(&target) {
//!     assert!((q - want).abs() <= std::f64::consts::PI / 4096.0 + 1e-12); // within half a tick
//! }
//! # Ok(())
//! # }
//! ```

pub mod camera;
pub mod clock;
pub mod dxl;
pub mod fake_rig;
pub mod record;
pub mod resize;
pub mod rig;
pub mod safety;
pub mod sensing_service;
pub mod teleop;
pub mod xarm;

// What a rig program needs, at the crate root; the modules hold the rest.
pub use camera::{CameraConfig, CameraStream};
pub use dxl::leap::{LeapConfig, LeapError, LeapHand};
pub use fake_rig::{FakeRig, FakeRigOptions};
pub use rig::{RigConfig, RigError, RigStreams};
pub use sensing_service::{ModuleReading, SensingService};
pub use teleop::{LeaderClient, LeaderServer, TeleopConfig, TeleopError};
pub use xarm::{XArm, XArmConfig, XArmError};
