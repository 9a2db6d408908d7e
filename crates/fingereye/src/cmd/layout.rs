//! `fingereye layout`: print the built-in layout, or check a layout file (tags, or with `--markers`
//! a keyline-marker plate).

use std::io::Write as _;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_tags::{BoardLayout, MarkerLayout};

use crate::cli::LayoutArgs;
use crate::input_files;

/// Runs `fingereye layout --default` or `fingereye layout --check FILE`.
pub fn run(args: &LayoutArgs) -> Result<ExitCode> {
    if let Some(path) = &args.check {
        if args.markers {
            let m = MarkerLayout::load(path)
                .with_context(|| format!("checking the marker layout {}", path.display()))?;
            outln!(
                "{}: ok: {} keyline markers, {:.2} mm dots in {:.2} mm rings",
                path.display(),
                m.markers.len(),
                m.diameter * 1e3,
                m.ring * 1e3
            );
        } else {
            let board = input_files::load_board(path)?;
            outln!("{}: ok: {}", path.display(), board.summary());
        }
    } else {
        let text = if args.markers {
            MarkerLayout::keyline_default().to_toml_string()
        } else {
            BoardLayout::fingereye_default().to_toml_string()
        };
        std::io::stdout()
            .lock()
            .write_all(text.as_bytes())
            .context("writing the layout to stdout")?;
    }
    Ok(ExitCode::SUCCESS)
}
