#!/usr/bin/env bash
# Installs what fingereye's build and tests need on a fresh Debian machine; safe to run again.
#
#   scripts/setup.sh              the default build (pure Rust: only a C linker and pkg-config)
#   scripts/setup.sh --apriltag   also libapriltag-dev, for `--features apriltag` (the bench anchor)
#
# Uses apt-get only (cargo fetches crates from crates.io during the build). A Rust toolchain
# (cargo, rustc >= 1.85) must already be installed.
set -euo pipefail

want=(pkg-config)
command -v cc >/dev/null 2>&1 || want+=(gcc libc6-dev)
if [[ "${1:-}" == "--apriltag" || "${FINGEREYE_APRILTAG:-0}" == "1" ]]; then
    want+=(libapriltag-dev)
fi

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

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found: install a Rust toolchain (rustc >= 1.85) first" >&2
    exit 1
fi
echo "setup: ok ($(cargo --version))"
