//! The shared test data folder (`../shared/data/tags`, beside the repository) for unit tests.

use std::path::{Path, PathBuf};

/// The path of `name` in the shared data folder, or `None` (with a note) when it is absent, so that a
/// test depending on it skips on a checkout without the data; under `CI=true` absence is a failure.
pub(crate) fn shared_file(name: &str) -> Option<PathBuf> {
    let p = Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../../shared/data/tags")
    .join(name);
    if p.exists() {
        Some(p)
    } else {
        // Under CI a skip would be a silent pass.
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "{} is missing and CI=true: the shared-data test must run in CI",
            p.display()
        );
        println!("note: {} is absent; skipping", p.display());
        None
    }
}
