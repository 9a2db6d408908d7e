#!/usr/bin/env bash
# The GPU training path against the CPU: builds fingereye-policy with a GPU backend and runs its parity
# test (a small policy trained 200 steps: the first 20 losses within 2e-5 of the `flex` CPU run's, the
# 200th within 2 %; see the test for why not all 200 to 1e-4).
#
#   scripts/gpu-parity.sh          wgpu: any Vulkan/Metal/DX12 device; on a machine without a GPU, Mesa's
#                                  lavapipe (scripts/setup.sh installs it), which proves the code path, not
#                                  the speed
#   scripts/gpu-parity.sh cuda     burn's CUDA backend (its build downloads an LLVM bundle: networked
#                                  machines only, see scripts/check-features.sh)
#
# Not part of .ci/run: the GPU backends are a large extra build (see the README's build figures).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fingereye-target}"
backend="${1:-wgpu}"
case "$backend" in
    wgpu | cuda) ;;
    *)
        echo "gpu-parity: unknown backend '$backend' (wgpu or cuda)" >&2
        exit 2
        ;;
esac
start=$(date +%s)
cargo test --release -p fingereye-policy --features "$backend" --test policy -- \
    --exact train::a_gpu_backend_trains_like_the_cpu_for_200_steps --nocapture
echo "gpu-parity: $backend ok in $(( $(date +%s) - start )) s (build included)"
