//! Embeds an rpath to the MuJoCo library directory (set by `.cargo/config.toml`, filled by
//! `scripts/setup.sh`), so tests and binaries find libmujoco without LD_LIBRARY_PATH.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
