#!/usr/bin/env python3
"""Anchor for `fingereye bench render`: MuJoCo's own renderer on the same MJCF, five free cameras per
set (standing in for the four FingerEye views and the wrist view), shadows off, at the policy size.

Usage: MUJOCO_GL=egl python3 bench/mujoco_render.py SCENE.xml [--frames N] [--width W] [--height H]
Prints one JSON line: {"sets_per_s": ..., "ms_per_view": ...}.
"""
import argparse
import json
import time

import mujoco


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("xml")
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=192)
    a = ap.parse_args()
    model = mujoco.MjModel.from_xml_path(a.xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = mujoco.Renderer(model, a.height, a.width)
    cams = []
    for k in range(5):
        c = mujoco.MjvCamera()
        c.type = mujoco.mjtCamera.mjCAMERA_FREE
        c.lookat[:] = [0.05, 0.0, 0.08]
        c.distance = 0.08 + 0.04 * k
        c.azimuth = 30.0 * k
        c.elevation = -35.0
        cams.append(c)

    def frame():
        for c in cams:
            r.update_scene(data, camera=c)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.render()

    for _ in range(3):
        frame()
    t = time.perf_counter()
    for _ in range(a.frames):
        frame()
    dt = time.perf_counter() - t
    print(json.dumps({"sets_per_s": a.frames / dt, "ms_per_view": dt / a.frames / 5 * 1e3}))


if __name__ == "__main__":
    main()
