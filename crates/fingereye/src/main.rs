//! The `fingereye` command line. All the work is in the `fingereye` library crate beside this file;
//! `main` only sets up logging, parses the arguments, dispatches and reports errors.

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    fingereye::allocator::keep_freed_memory();
    // Mesa's Vulkan driver probes Wayland at start-up and prints an "error" when XDG_RUNTIME_DIR is
    // unset (headless machines, CI); a private runtime folder keeps that noise out of the output.
    // Set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let dir = std::env::temp_dir().join("fingereye-xdg-runtime");
        if std::fs::create_dir_all(&dir).is_ok() {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
    // Logs go to stderr so that `sense --json` keeps stdout to one JSON object per line.
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal, and not when NO_COLOR is set (no-color.org): a log file
        // or CI output gets plain text.
        .with_ansi(
            std::io::IsTerminal::is_terminal(&std::io::stderr())
                && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty()),
        )
        .init();
    let cli = fingereye::cli::Cli::parse();
    match fingereye::cmd::run(cli) {
        Ok(code) => code,
        // A closed stdout (`fingereye ... | head`) ends the run quietly, as for other Unix tools.
        Err(err) if is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", fingereye::error_line(&err));
            ExitCode::from(2)
        }
    }
}

/// Whether the error comes from writing to a closed pipe.
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain()
        .filter_map(|e| e.downcast_ref::<std::io::Error>())
        .any(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
}
