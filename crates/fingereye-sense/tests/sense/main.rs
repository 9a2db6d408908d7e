//! Integration tests of the sensing pipeline: the shared frames, tracking, contact onset.
//!
//! One test binary for the crate's integration tests (each file a module), so the dependencies are
//! linked once instead of once per file.

mod baseline;
mod onset;
mod shared_data;
mod tracking;
