//! `fingereye layout`: print the built-in layout, or check a layout file.

use std::io::Write as _;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_tags::BoardLayout;

use crate::cli::LayoutArgs;
use crate::input_files;

/// Runs `fingereye layout --default` or `fingereye layout --check FILE`.
pub fn run(args: &LayoutArgs) -> Result<ExitCode> {
    if let Some(path) = &args.check {
        let board = input_files::load_board(path)?;
        outln!("{}: ok: {}", path.display(), board.summary());
    } else {
        let text = BoardLayout::fingereye_default().to_toml_string();
        std::io::stdout()
            .lock()
            .write_all(text.as_bytes())
            .context("writing the layout to stdout")?;
    }
    Ok(ExitCode::SUCCESS)
}
