#!/usr/bin/env bash
# The long tests that `cargo test` leaves out (#[ignore]): each scripted expert's success rate over
# 64 randomised episodes of its task, asserted against the twin's 80 % target (52 of 64). The peg
# expert's 64 episodes (target 90 %) run in every `cargo test`; they are not repeated here.
#
#   scripts/long-tests.sh            coin and nut experts (fingereye-sim)
#   scripts/long-tests.sh --rig      also the real-camera test (needs a UVC camera; FINGEREYE_CAMERA_PORT=3-8)
#
# Run before a release and after any change to the twin's tasks or experts. The ignored PnP timing
# loop in fingereye-sense is a measurement, not a test: `fingereye bench sense` reports the same.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fingereye-target}"

rig=0
for arg in "$@"; do
    case "$arg" in
        --rig) rig=1 ;;
        *) echo "long-tests: unknown option $arg" >&2; exit 2 ;;
    esac
done

start=$(date +%s)
for t in task_coin task_nut; do
    cargo test --release -p fingereye-sim --test sim -- --ignored --nocapture "$t::"
done
if ((rig)); then
    cargo test --release -p fingereye-hw --test camera -- --ignored --nocapture
fi
echo "long-tests: passed in $(( $(date +%s) - start )) s"
