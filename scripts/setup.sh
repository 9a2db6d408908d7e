#!/usr/bin/env bash
# Installs what fingereye's build and tests need on a fresh Debian machine; safe to run again.
#
#   scripts/setup.sh              the default build: a C linker, pkg-config, Vulkan (lavapipe), the MuJoCo library,
#                                 the ONNX Runtime library (for backbones with runtime = "onnxruntime")
#   scripts/setup.sh --apriltag   also libapriltag-dev, for `--features apriltag` (the bench anchor)
#   scripts/setup.sh --python     also MuJoCo's Python bindings (same version), for `fingereye bench sim`
#   scripts/setup.sh --python-bindings
#                                 also builds fingereye's own Python package (crates/fingereye-py, an abi3
#                                 wheel through maturin) and installs it with numpy, pytest and zarr into a venv,
#                                 $FINGEREYE_PY_VENV (default ~/.cache/fingereye-py-venv)
#
# Uses apt-get and pip (cargo fetches crates from crates.io during the build). A Rust toolchain
# (cargo, rustc >= 1.95) and python3 with pip must already be installed.
#
# MuJoCo: the digital twin links libmujoco dynamically through the `mujoco-rs` crate, whose version is
# pinned to one MuJoCo release. The library is taken from the PyPI wheel of exactly that release (the
# only source reachable here) into third_party/mujoco/lib/; .cargo/config.toml points the build there
# and the binaries carry an rpath to it, so nothing needs exporting.
#
# ONNX Runtime: the backbone's faster engine, loaded at run time by the `ort` crate (load-dynamic), so the
# build needs nothing; the library comes from the onnxruntime PyPI wheel into third_party/onnxruntime/lib/.
set -euo pipefail

# mesa-vulkan-drivers + libvulkan1: the simulated cameras render through wgpu on Vulkan (lavapipe on a CPU
# machine; a GPU's own driver replaces it where there is one).
# (libzmq needs no package: the `zmq` crate's zmq-sys 0.12 builds it from source with the C++ compiler.)
# libclang-dev: the `v4l` crate (UVC cameras) generates its V4L2 bindings with bindgen at build time.
# ffmpeg: the LeRobot export encodes camera streams as MP4 through it (its test runs in CI).
want=(pkg-config mesa-vulkan-drivers libvulkan1 libclang-dev ffmpeg)
command -v cc >/dev/null 2>&1 || want+=(gcc libc6-dev)
command -v c++ >/dev/null 2>&1 || want+=(g++)
mujoco_python=0
fingereye_python=0
for arg in "$@"; do
    case "$arg" in
        --apriltag) want+=(libapriltag-dev) ;;
        --python) mujoco_python=1 ;;
        --python-bindings)
            fingereye_python=1
            # Debian's python3 keeps venv (and its pip) in a package of its own.
            python3 -c "import ensurepip, venv" 2>/dev/null || want+=(python3-venv)
            ;;
        *) echo "setup: unknown option $arg" >&2; exit 2 ;;
    esac
done
if [[ "${FINGEREYE_APRILTAG:-0}" == "1" ]]; then want+=(libapriltag-dev); fi

missing=()
for pkg in "${want[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$pkg")
    fi
done

if ((${#missing[@]})); then
    sudo=""
    if [[ "$(id -u)" -ne 0 ]]; then sudo="sudo"; fi
    echo "setup: installing ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

root="$(cd "$(dirname "$0")/.." && pwd)"

# wheel_library PACKAGE VERSION MEMBER DIR: the shared library MEMBER (a path inside PACKAGE==VERSION's wheel,
# ending in .so.VERSION) into DIR, with the unversioned .so link beside it; nothing done when both are there.
wheel_library() {
    local package="$1" version="$2" member="$3" dir="$4"
    local file="${member##*/}"
    local link="${file%".$version"}"
    if [[ -f "$dir/$file" && -e "$dir/$link" ]]; then return 0; fi
    command -v python3 >/dev/null 2>&1 || { echo "setup: python3 (with pip) is needed to fetch $package" >&2; exit 1; }
    echo "setup: fetching $file from the $package $version PyPI wheel"
    local wheels
    wheels="$(mktemp -d)"
    python3 -m pip download -q "$package==$version" --no-deps --only-binary=:all: -d "$wheels"
    mkdir -p "$dir"
    python3 - "$wheels" "$package" "$version" "$member" "$dir/$file" <<'PY'
import pathlib, sys, zipfile
wheels, package, version, member, out = sys.argv[1:]
wheel = next(pathlib.Path(wheels).glob(f"{package}-{version}-*.whl"))
with zipfile.ZipFile(wheel) as z:
    pathlib.Path(out).write_bytes(z.read(member))
PY
    rm -rf "$wheels"
    ln -sf "$file" "$dir/$link"
}

# Keep in step with the `mujoco-rs = "=7.0.0"` pin in Cargo.toml (its version suffix is +mj-3.17.0).
MUJOCO_VERSION=3.17.0
wheel_library mujoco "$MUJOCO_VERSION" "mujoco/libmujoco.so.$MUJOCO_VERSION" "$root/third_party/mujoco/lib"
# Keep in step with the `ort` pin in Cargo.toml (2.0.0-rc.15 needs ONNX Runtime 1.31 or newer) and with
# bench/backbone_ort.py, the Python anchor, so that both sides of `bench cache` run one build of it.
ORT_VERSION=1.32.0
wheel_library onnxruntime "$ORT_VERSION" "onnxruntime/capi/libonnxruntime.so.$ORT_VERSION" \
    "$root/third_party/onnxruntime/lib"

if ((mujoco_python)); then
    if ! python3 -c "import mujoco, sys; sys.exit(mujoco.__version__ != '$MUJOCO_VERSION')" 2>/dev/null; then
        echo "setup: installing MuJoCo $MUJOCO_VERSION Python bindings"
        python3 -m pip install -q "mujoco==$MUJOCO_VERSION"
    fi
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found: install a Rust toolchain (rustc >= 1.95) first" >&2
    exit 1
fi

if ((fingereye_python)); then
    venv="${FINGEREYE_PY_VENV:-$HOME/.cache/fingereye-py-venv}"
    [[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
    # zarr: the package's tests compare its dataset reads with zarr-python's.
    "$venv/bin/python" -m pip install -q "maturin>=1.9,<2" "numpy>=1.21" "pytest>=7" "zarr>=3,<4"
    wheel_dir="$(mktemp -d)"
    echo "setup: building the fingereye Python wheel (crates/fingereye-py)"
    # The same target folder as cargo's (CARGO_TARGET_DIR when set), so the libraries are not rebuilt.
    "$venv/bin/maturin" build --release --quiet -m "$root/crates/fingereye-py/Cargo.toml" \
        -i "$venv/bin/python" --out "$wheel_dir"
    "$venv/bin/python" -m pip install -q --force-reinstall --no-deps "$wheel_dir"/fingereye-*.whl
    rm -rf "$wheel_dir"
    echo "setup: the fingereye Python package is in $venv (pytest crates/fingereye-py/tests with $venv/bin/python)"
fi

echo "setup: ok ($(cargo --version); MuJoCo $MUJOCO_VERSION in third_party/mujoco/lib, ONNX Runtime $ORT_VERSION in third_party/onnxruntime/lib)"
