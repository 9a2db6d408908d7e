//! Files that ship in the source tree rather than in the binary (the default backbone, bench scripts),
//! found at run time.
//!
//! A path baked in at compile time is not enough: cargo reuses a workspace crate's build from another
//! checkout that shares the same `CARGO_TARGET_DIR`, and the baked path then names that checkout, which may
//! be gone.

use std::path::{Path, PathBuf};

/// Environment variable naming a source tree (the folder holding `assets/` and `bench/`) to use first.
pub const SOURCE_TREE_ENV: &str = "FINGEREYE_SOURCE";

/// Where `relative` (a path inside the source tree, e.g. `assets/backbone/x.toml`) is: under
/// `$FINGEREYE_SOURCE` when that is set (whether or not it is there: the user named the tree), else under
/// the nearest folder above the working directory that has it, else under the executable's folders,
/// else under `compiled_root` (the caller's compile-time workspace root, returned even when missing so
/// that the error names a path).
pub fn locate(relative: impl AsRef<Path>, compiled_root: impl AsRef<Path>) -> PathBuf {
    let relative = relative.as_ref();
    if let Some(root) = std::env::var_os(SOURCE_TREE_ENV).filter(|r| !r.is_empty()) {
        return PathBuf::from(root).join(relative);
    }
    let cwd = std::env::current_dir().ok();
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf));
    let found = [cwd, exe_dir]
        .into_iter()
        .flatten()
        .flat_map(|start| ancestors_with(&start, relative))
        .find(|p| p.exists());
    found.unwrap_or_else(|| compiled_root.as_ref().join(relative))
}

/// `dir/relative` for `start` and each folder above it.
fn ancestors_with(start: &Path, relative: &Path) -> Vec<PathBuf> {
    start.ancestors().map(|dir| dir.join(relative)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_file_of_this_tree_above_the_working_directory() {
        // cargo runs unit tests in the package folder, two levels below the workspace root.
        let here = locate("crates/fingereye-data/Cargo.toml", "/nonexistent");
        assert!(here.exists(), "{}", here.display());
        // The working directory, not `CARGO_MANIFEST_DIR`: a test binary reused from another checkout
        // (the case this module exists for) has that checkout's path baked in.
        let package = std::env::current_dir().expect("working directory");
        assert_eq!(
            here.canonicalize().expect("exists"),
            package.join("Cargo.toml").canonicalize().expect("exists")
        );
    }

    #[test]
    fn a_missing_file_names_the_compiled_root() {
        let p = locate("no/such/file.toml", "/compiled/root");
        assert_eq!(p, Path::new("/compiled/root/no/such/file.toml"));
    }
}
