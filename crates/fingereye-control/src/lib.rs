//! Contact-aware control loops over hardware-neutral traits.
//!
//! The loops are written against small traits for a hand ([`Hand`]), an arm ([`Arm`]), the FingerEye
//! readings ([`PlateStream`]) and time ([`Clock`]), so the simulator ([`sim`]) and real robots plug in
//! alike. [`DelicateGrasp`] is the paper's contact-onset stop-and-lift; [`DeadlineScheduler`] paces
//! the loops and reports their timing. SI units inside (rad, m, s, N).
//!
//! # Quick start
//!
//! Close one sensed finger on a simulated egg with the paper's eggshell preset: it stops within a frame
//! of the first frame whose true press depth passes the preset's threshold, nothing breaks, and the arm
//! lifts.
//!
//! ```rust
//! use fingereye_control::sim::{SimConfig, SimFinger, SimObject, SimWorld};
//! use fingereye_control::{DelicateGrasp, DelicateGraspConfig, FingerConfig, GraspOutcome};
//! use fingereye_control::{SimClock, StopPolicy};
//! use fingereye_sense::OnsetPresets;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (initial, target) = (vec![0.0; 2], vec![0.16, 0.12]); // 0.2 rad of closing, 10 mm of tip travel
//! let egg = SimObject { contact_at_m: 3.1e-3, stiffness_n_per_m: 300.0, break_force_n: 0.15 };
//! let finger = SimFinger { joints: vec![0, 1], module: Some(0), lever_arm_m: 0.05, object: Some(egg) };
//! let sim = SimConfig::new(initial.clone(), target.clone(), vec![finger]);
//! let thumb = FingerConfig { name: "thumb".into(), joints: vec![0, 1], module: Some(0), onset: None };
//! let eggshell = OnsetPresets::builtin().get("eggshell")?.clone();
//! let cfg = DelicateGraspConfig::new(initial, target, vec![thumb], StopPolicy::PerFinger, &eggshell);
//! let crossing = sim.crossing_frame(0, eggshell.threshold_mm * 1e-3, cfg.total_frames).ok_or("no contact")?;
//!
//! let clock = SimClock::new(0);
//! let world = SimWorld::new(sim, Box::new(clock.clone()))?;
//! let (mut hand, mut arm, mut stream) = (world.hand(), world.arm(), world.stream());
//! let report = DelicateGrasp::new(cfg)?.run(&mut hand, &mut arm, &mut stream, &mut clock.clone())?;
//! assert_eq!(report.outcome, GraspOutcome::Lifted);
//! let stop = report.fingers[0].stop_frame.ok_or("the finger never stopped")?;
//! assert!(stop == crossing || stop == crossing + 1, "stopped at frame {stop}, crossing at {crossing}");
//! assert!(!world.any_broken() && world.arm_position_m().z > 0.05);
//! # Ok(())
//! # }
//! ```

pub mod grasp;
pub mod layout;
pub mod safe;
pub mod schedule;
pub mod sim;
pub mod traits;

pub use grasp::{
    leap_fingers, DelicateGrasp, DelicateGraspConfig, FingerConfig, FingerReport, GraspOutcome,
    GraspReport, StopHold, StopPolicy,
};
pub use layout::{JointGroup, JointLayout, LayoutMismatch};
pub use safe::SafeFollower;
pub use schedule::{DeadlineScheduler, LoopStats, Tick};
pub use traits::{
    Arm, Clock, ControlError, DeviceCause, DeviceError, DeviceKind, Hand, MonotonicClock,
    PlateReading, PlateStream, SimClock,
};
