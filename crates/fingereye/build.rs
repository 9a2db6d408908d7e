//! Build script: with the `apriltag` feature, also link Debian's `libapriltag-utils`, which holds the
//! `image_u8_*` functions that Debian's `libapriltag.so` does not export (`research/tag-anchors.md` §0).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_APRILTAG").is_some() {
        println!("cargo:rustc-link-lib=apriltag-utils");
    }
}
