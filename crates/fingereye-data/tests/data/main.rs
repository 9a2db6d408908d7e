//! Integration tests of the dataset layer: recording, sampling, derived arrays, legacy layouts, crashes.
//!
//! One test binary for the crate's integration tests (each file a module), so the dependencies are
//! linked once instead of once per file.

mod common;
mod crash;
mod dataset;
mod derived;
mod legacy_layout;
mod sampler;
