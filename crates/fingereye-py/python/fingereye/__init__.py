"""FingerEye vision-tactile fingertip sensing from Python.

The classes are the Rust library's own, so their numbers are those of the ``fingereye`` CLI:

- ``PlateSensor(camera, layout=None, config=None)``: the sensing pipeline of one camera (TOML files as
  the CLI takes them); ``tare(images)``, then ``process(image) -> Reading`` per frame.
- ``Reading``: pose (4×4, metres), ``rvec``/``tvec``, ``delta_l`` (m, rad), ``press_depth``, validity,
  per-tag ``tag_ids`` and ``corners`` (N×4×2 px).
- ``WrenchModel.load(path).wrench(delta_l)``: F = [fx, fy, fz, τx, τy, τz] (N, N·m).
- ``Dataset(path)``: a recorded dataset's spec, episodes and arrays as NumPy.
- ``load_gray(path)``: an image file as the CLI reads it, (H, W) uint8.

Errors from the library raise ``FingerEyeError``; malformed arguments raise ``ValueError``.
"""

from ._native import (
    Dataset,
    FingerEyeError,
    PlateSensor,
    Reading,
    WrenchModel,
    __version__,
    load_gray,
)

__all__ = [
    "Dataset",
    "FingerEyeError",
    "PlateSensor",
    "Reading",
    "WrenchModel",
    "__version__",
    "load_gray",
]
