//! Contact-aware control loops over hardware-neutral traits.
//!
//! The loops are written against small traits for a hand ([`Hand`]), an arm ([`Arm`]), the FingerEye
//! readings ([`PlateStream`]) and time ([`Clock`]), so the simulator ([`sim`]) and real robots plug in
//! alike. [`DelicateGrasp`] is the paper's contact-onset stop-and-lift; [`DeadlineScheduler`] paces
//! the loops and reports their timing. SI units inside (rad, m, s, N).

pub mod grasp;
pub mod safe;
pub mod schedule;
pub mod sim;
pub mod traits;

pub use grasp::{
    leap_fingers, DelicateGrasp, DelicateGraspConfig, FingerConfig, FingerReport, GraspOutcome,
    GraspReport, StopPolicy,
};
pub use safe::SafeFollower;
pub use schedule::{DeadlineScheduler, LoopStats, Tick};
pub use traits::{
    Arm, Clock, ControlError, DeviceError, DeviceKind, Hand, MonotonicClock, PlateReading,
    PlateStream, SimClock,
};
