#!/usr/bin/env python3
"""Anchor for `fingereye bench sim`: steps a MuJoCo model file with MuJoCo's own Python bindings.

Usage: mujoco_steps.py MODEL.xml CONTROL_STEPS SUBSTEPS
Loads the model, sets every actuator's control to its value in the file's reference configuration
(all zero: the hand held at its reference pose), runs CONTROL_STEPS × SUBSTEPS mj_step calls, and
prints one JSON line: {"mujoco": version, "control_steps_per_s": ..., "physics_steps_per_s": ...}.
"""
import json
import sys
import time

import mujoco


def main() -> None:
    path, control_steps, substeps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    model = mujoco.MjModel.from_xml_path(path)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for _ in range(substeps):  # warm-up, as the Rust side does
        mujoco.mj_step(model, data)
    start = time.perf_counter()
    for _ in range(control_steps):
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    elapsed = time.perf_counter() - start
    print(json.dumps({
        "mujoco": mujoco.__version__,
        "control_steps_per_s": control_steps / elapsed,
        "physics_steps_per_s": control_steps * substeps / elapsed,
    }))


if __name__ == "__main__":
    main()
