//! The `fingereye` command line as a library: argument definitions, one module per subcommand, and the
//! reusable pieces behind them (loading and validating the input files, the `sense` JSON lines, the
//! benchmark against the ground truth of `shared/data/tags`, the simulated press demo and its plots).
//!
//! The binary (`src/main.rs`) only parses [`cli::Cli`] and calls [`cmd::run`]; integration and property
//! tests call the functions here directly. Units follow `design.md`: SI inside, mm / µm / mrad in reports.

pub mod anchor;
pub mod bench;
pub mod calibration;
pub mod cli;
pub mod cmd;

pub mod allocator;
pub mod cputime;
pub mod input_files;
pub mod plot;
pub mod sense_output;
pub mod sense_session;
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

/// An error and its causes as the one line the binary prints after `error: `: causes joined by `: `,
/// a cause left out when the text so far already holds it (error types that print their source), and
/// multi-line messages (TOML's snippet with a caret) folded into the line without their gutter.
pub fn error_line(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = fold_lines(&cause.to_string());
        if text.is_empty() || line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

/// One line from a multi-line message: each line trimmed, gutter-only lines (`|`, `^`) dropped, the
/// rest joined by spaces.
fn fold_lines(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| l.chars().any(|c| !matches!(c, '|' | '^' | ' ')))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod error_line_tests {
    use super::*;

    /// An error that prints its source and also returns it from `source()`.
    #[derive(Debug)]
    struct Repeats {
        path: String,
        source: std::io::Error,
    }

    impl std::fmt::Display for Repeats {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "reading {}: {}", self.path, self.source)
        }
    }

    impl std::error::Error for Repeats {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.source)
        }
    }

    #[test]
    fn a_cause_the_message_already_holds_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(Repeats {
            path: "a.toml".into(),
            source: io,
        })
        .context("loading the layout");
        assert_eq!(
            error_line(&err),
            "loading the layout: reading a.toml: no such file"
        );
    }

    #[test]
    fn multi_line_messages_fold_into_one_line() {
        let toml_err = toml::from_str::<toml::Table>("a = [1").expect_err("invalid");
        let err = anyhow::Error::new(toml_err).context("bad.toml");
        let line = error_line(&err);
        assert!(!line.contains('\n'), "{line}");
        assert!(
            line.starts_with("bad.toml: TOML parse error at line 1"),
            "{line}"
        );
        assert!(line.contains("a = [1"), "the snippet stays: {line}");
    }
}
