#!/usr/bin/env bash
# The crate boundaries (ARCHITECTURE.md, each crate's README) as a check: the sensing core builds without
# the heavy stacks, so that a user embedding tag detection or plate sensing does not pull a GPU renderer,
# a video driver, a physics engine or a deep-learning framework, and no crate reaches up a layer.
# Exits 1 naming each forbidden edge it finds, with the path that brings it in.
#
#   scripts/check-boundaries.sh
set -euo pipefail
cd "$(dirname "$0")/.."

# crate: the packages it must not depend on (normal and build dependencies, transitively).
heavy="wgpu v4l mujoco-rs burn"
rules=(
    # The camera model sits at the bottom: nothing of ours, no heavy stack.
    "fingereye-camera: $heavy image fingereye-tags fingereye-sense fingereye-data"
    "fingereye-tags: $heavy fingereye-sense fingereye-render fingereye-sim fingereye-policy fingereye-hw"
    "fingereye-sense: $heavy fingereye-render fingereye-sim fingereye-policy fingereye-hw"
    "fingereye-data: $heavy fingereye-tags fingereye-sense fingereye-policy"
    "fingereye-control: $heavy fingereye-data fingereye-render fingereye-sim fingereye-hw"
    "fingereye-backbone: $heavy fingereye-render fingereye-sim fingereye-hw"
    "fingereye-interop: $heavy fingereye-render fingereye-sim fingereye-hw"
    "fingereye-policy: wgpu v4l mujoco-rs fingereye-render fingereye-sim fingereye-hw"
    "fingereye-render: v4l mujoco-rs burn fingereye-sense fingereye-sim fingereye-hw"
    "fingereye-sim: v4l burn fingereye-hw"
    "fingereye-hw: wgpu mujoco-rs burn fingereye-render fingereye-sim"
    "fingereye-experiment: wgpu v4l mujoco-rs fingereye-render fingereye-sim fingereye-hw"
    # The Python wheel carries sensing and dataset reading only: no GPU, camera, physics or learning stack.
    "fingereye-py: $heavy fingereye-render fingereye-sim fingereye-policy fingereye-hw fingereye-backbone"
)

failed=0
for rule in "${rules[@]}"; do
    crate="${rule%%:*}"
    forbidden="${rule#*: }"
    deps="$(cargo tree -p "$crate" -e normal,build --prefix none --offline 2>/dev/null | awk '{print $1}' | sort -u)" || {
        echo "check-boundaries: cargo tree failed for $crate" >&2
        exit 2
    }
    for f in $forbidden; do
        if grep -qx "$f" <<<"$deps"; then
            echo "check-boundaries: $crate depends on $f" >&2
            cargo tree -p "$crate" -e normal,build --offline -i "$f" >&2 || true
            failed=1
        fi
    done
done
if ((failed)); then exit 1; fi
echo "check-boundaries: ok (${#rules[@]} crates)"
