//! Integration tests of the `fingereye` binary and its library path, built as one test binary.

mod bad_input;
mod calibrate;
mod cli;
mod dataset;
mod eval;
mod experiment;
mod fuzz;
