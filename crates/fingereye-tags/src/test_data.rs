//! The shared test data folder (`../shared/data/tags`, beside the repository) for unit tests.

use std::path::{Path, PathBuf};

/// The path of `name` in the shared data folder, or `None` (with a note) when it is absent, so that a
/// test depending on it skips instead of failing on a checkout without the data.
pub(crate) fn shared_file(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/tags")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        println!("note: {} is absent; skipping", p.display());
        None
    }
}
