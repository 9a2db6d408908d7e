//! Real-hardware drivers for fingereye, each with a faithful fake used by the tests:
//!
//! - [`xarm`]: a UFACTORY xArm7 client written over `std::net::TcpStream` (the private Modbus-TCP
//!   framing on port 502 and the real-time report streams), with a safety layer (joint/Cartesian
//!   speed limits, joint limits, a workspace box; any controller error or warning stops the arm) and
//!   [`xarm::fake::FakeXArm`], a loopback controller speaking the same framing.
//! - [`dxl`]: Dynamixel Protocol 2.0 (packets, CRC, byte stuffing, ping/read/write/sync read/sync
//!   write) over a small [`dxl::Bus`] trait, the LEAP Hand driver [`dxl::leap::LeapHand`] on top of
//!   it, and [`dxl::fake::FakeBus`], 16 emulated servos with injectable faults.
//!
//! Both implement the control crate's traits: [`fingereye_control::Hand`] for the LEAP Hand and
//! [`fingereye_control::Arm`] for the xArm. SI units inside (rad, m, m/s, A); the xArm's wire
//! millimetres and the servos' ticks are converted at the protocol edge.

pub mod camera;
pub mod dxl;
pub mod fake_rig;
pub mod record;
pub mod resize;
pub mod rig;
pub mod service;
pub mod teleop;
pub mod time;
pub mod xarm;
