//! Integration tests of the conversions: LeRobot export and import, the reference-zarr import.
//!
//! One test binary for the crate's integration tests (each file a module), so the dependencies are
//! linked once instead of once per file.

mod lerobot;
mod reference;
mod reference_zarr2;
