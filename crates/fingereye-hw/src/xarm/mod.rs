//! The UFACTORY xArm7 over its TCP protocol, written here over `std::net`:
//!
//! - [`protocol`]: the private Modbus-TCP-style framing of the command port (502);
//! - [`report`]: the report streams (30001 normal, 30002 rich, 30003 "real");
//! - [`config`]: limits and addresses (TOML, validated);
//! - [`client`]: [`client::XArm`], the commands with the safety layer, and the
//!   [`fingereye_control::Arm`] implementation;
//! - [`fake`]: a loopback controller speaking the same framing, for tests.

pub mod client;
pub mod config;
pub mod fake;
pub mod protocol;
pub mod report;

pub use client::{XArm, XArmError};
pub use config::{XArmConfig, XArmConfigError};
