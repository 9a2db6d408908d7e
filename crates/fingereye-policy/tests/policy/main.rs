//! Integration tests of the policy library: model, presets, dataset windows, training, diagnostics.
//!
//! One test binary for the crate's integration tests (each file a module), so the dependencies are
//! linked once instead of once per file.

mod common;
mod dataset;
mod diagnostics;
mod model;
mod presets;
mod train;
