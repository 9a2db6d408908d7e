#!/usr/bin/env bash
# `cargo check` of the binary with each optional feature that the default build and CI leave out, so that
# none of them rots between releases. Run before each release (a cold run takes long: rerun and the GPU
# backends are large), or with one feature after touching its code.
#
#   scripts/check-features.sh                 apriltag, viz, policy-wgpu
#   scripts/check-features.sh policy-cuda     just the named features, one check each
#
# Needs: scripts/setup.sh --apriltag (libapriltag-dev) for `apriltag`. Two features download at build
# time, so they are checked only when named, on a machine with network access: `policy-cuda` (burn's
# CUDA backend pulls tracel-llvm-bundler, whose build script fetches an LLVM bundle: on the project's
# offline machines it fails with "failed to lookup address information") and `policy-tch` (torch-sys
# fetches libtorch unless LIBTORCH points at an installed one).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fingereye-target}"

features=("$@")
if ((${#features[@]} == 0)); then
    features=(apriltag viz policy-wgpu)
fi
failed=()
for f in "${features[@]}"; do
    if [[ "$f" == "policy-tch" && -z "${LIBTORCH:-}" ]]; then
        echo "check-features: policy-tch needs LIBTORCH (an installed libtorch); skipped" >&2
        failed+=("$f (LIBTORCH unset)")
        continue
    fi
    echo "check-features: cargo check --release -p fingereye --features $f"
    start=$(date +%s)
    if cargo check --release -p fingereye --all-targets --features "$f"; then
        echo "check-features: $f ok in $(( $(date +%s) - start )) s"
    else
        failed+=("$f")
    fi
done
if ((${#failed[@]})); then
    echo "check-features: failed: ${failed[*]}" >&2
    exit 1
fi
echo "check-features: ok (${features[*]})"
