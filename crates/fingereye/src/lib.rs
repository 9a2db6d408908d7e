//! The `fingereye` command line as a library: argument definitions, one module per subcommand, and the
//! reusable pieces behind them (loading and validating the input files, the `sense` JSON lines, the
//! benchmark against the ground truth of `shared/data/tags`, the simulated press demo and its plots).
//!
//! The binary (`src/main.rs`) only parses [`cli::Cli`] and calls [`cmd::run`]; integration and property
//! tests call the functions here directly. Units follow `design.md`: SI inside, mm / µm / mrad in reports.

pub mod anchor;
pub mod bench;
pub mod calibration;
pub mod calibsim;
pub mod cli;
pub mod cmd;

pub mod cputime;
pub mod demo;
pub mod groundtruth;
pub mod load;
pub mod memory;
pub mod plot;
pub mod report;
pub mod sensing;
#[cfg(feature = "viz")]
pub mod viz;

/// A file of the source tree (`bench/...`, `assets/...`), found at run time
/// ([`fingereye_data::source_tree::locate`]) rather than where this binary was compiled.
pub fn source_file(relative: &str) -> std::path::PathBuf {
    fingereye_data::source_tree::locate(
        relative,
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
    )
}
