#!/usr/bin/env python3
"""Anchor for `fingereye bench cache`: the same ONNX backbone through onnxruntime's Python package.

Usage: backbone_ort.py MODEL.onnx INPUT.f32 IMAGES BATCH THREADS [OUTPUT]

INPUT.f32 is one preprocessed image as raw little-endian float32 in the model's input layout
(written by `fingereye bench cache`, so both runtimes see identical inputs). The script runs IMAGES
images in batches of BATCH (the input repeated) with THREADS intra-op threads, after one warm-up batch,
fetching output OUTPUT (default: the model's first output), and prints one JSON line: {"onnxruntime": version, "images_per_s": ..., "threads": ..., "batch": ...,
"summary0": [that output for the first image]}.

On first use it creates a virtual environment with onnxruntime and numpy from PyPI
(in $FINGEREYE_BENCH_VENV, default ~/.cache/fingereye/bench-venv) and re-runs itself there. It is a
benchmark helper only: nothing in the build or the tests uses it.
"""
import json
import os
import subprocess
import sys
import time

VENV = os.environ.get(
    "FINGEREYE_BENCH_VENV", os.path.join(os.path.expanduser("~"), ".cache", "fingereye", "bench-venv")
)
PACKAGES = ["onnxruntime==1.32.0", "numpy"]


def ensure_venv() -> None:
    try:
        import numpy  # noqa: F401
        import onnxruntime  # noqa: F401
        return
    except ImportError:
        pass
    py = os.path.join(VENV, "bin", "python")
    if os.path.abspath(sys.executable) == os.path.abspath(py):
        sys.exit("onnxruntime is not importable even inside " + VENV)
    if not os.path.exists(py):
        print(f"backbone_ort.py: creating {VENV} with {' '.join(PACKAGES)}", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
        subprocess.run([py, "-m", "pip", "install", "--quiet", *PACKAGES], check=True,
                       stdout=sys.stderr)
    os.execv(py, [py, *sys.argv])


def main() -> None:
    ensure_venv()
    import numpy as np
    import onnxruntime as ort

    model, input_path = sys.argv[1], sys.argv[2]
    images, batch, threads = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    one = np.fromfile(input_path, dtype="<f4").reshape(shape)
    x = np.repeat(one, batch, axis=0)
    names = [o.name for o in sess.get_outputs()]
    outputs = [sys.argv[6] if len(sys.argv) > 6 and sys.argv[6] in names else names[0]]
    first = sess.run(outputs, {inp.name: x})[0]  # warm-up
    done = 0
    start = time.perf_counter()
    while done < images:
        n = min(batch, images - done)
        sess.run(outputs, {inp.name: x[:n]})
        done += n
    elapsed = time.perf_counter() - start
    print(json.dumps({
        "onnxruntime": ort.__version__,
        "images_per_s": images / elapsed,
        "threads": threads,
        "batch": batch,
        "summary0": [float(v) for v in first[0].reshape(-1)],
    }))


if __name__ == "__main__":
    main()
