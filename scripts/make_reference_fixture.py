#!/usr/bin/env python3
"""Writes the zarr-python 2 fixture that crates/fingereye-interop/tests/reference_zarr2.rs imports.

The existing reference-import test builds its source store with our own Rust code, so a blosc (or any
other) convention that our writer and our reader got wrong in the same way would still pass. This store
is written by zarr-python 2 itself, in the layout of the authors' `RW/pickle2zarr.py` (see
shared/research/reference-impl.md §4.5), so the import is checked against bytes the authors' tools
produce.

Run it from the repository root with a throwaway venv outside the repo:

    python3 -m venv /tmp/zarr2-venv
    /tmp/zarr2-venv/bin/pip install "zarr<3" "numcodecs<0.16" numpy
    /tmp/zarr2-venv/bin/python scripts/make_reference_fixture.py

(The committed fixture was made with zarr 2.18.7, numcodecs 0.15.2, numpy 2.4.6.) It replaces
crates/fingereye-interop/tests/data/reference-zarr2/ with a zarr v2 directory store of 3 episodes
(ends 2, 5, 9; N = 9 frames), 2 finger cameras plus 1 wrist camera of 4x6 pixels:

  data/obs/rgb_images            (9, 2, 3, 4, 6) |u1  chunks (4, ...)  default Blosc  (chunks span episodes;
                                                                                      the last is partial)
  data/obs/rs_rgb_images         (9, 1, 3, 4, 6) |u1  chunks (1, ...)  no compressor  (as pickle2zarr)
  data/obs/all_qpos              (9, 5)          <f4  chunks (1, 5)    default Blosc
  data/obs/current_transforms    (9, 3, 4, 4)    <f4  chunks (4, ...)  default Blosc
  data/obs/abs_tag_transforms    (9, 2, 4, 4)    <f4  zarr's own chunks and compressor (create_dataset(data=))
  data/obs/tag_ori               (9, 2, 60)      <f4  chunks (1, ...)  no compressor  (as pickle2zarr)
  data/obs/rgb_images_radio      (9, 2, 8)       <f4  one chunk        no compressor  (as the RADIO cache)
  data/actions/original_actions  (9, 4)          <f4  chunks (1, 4)    default Blosc
  data/actions/delta_actions     (9, 4)          <f4  zarr's own chunks and compressor
  meta/episode_ends              (3,)            <i8  create_dataset(data=) defaults (Blosc), as pickle2zarr
  meta/rgb_camera_name_list      ["I-tip", "T-root"]      numpy str (<U6), create_dataset(data=) defaults
  meta/rs_camera_name_list       ["D435"]                 <U4, likewise
  meta/link_name_list            ["base", "link_1", "hand"] <U6, likewise

"Default Blosc" is zarr 2's default compressor, Blosc(cname='lz4', clevel=5, shuffle=SHUFFLE,
blocksize=0). The appended arrays are created empty and grown one episode at a time with resize, as
pickle2zarr does. Every value comes from the formulas below (dyadic fractions, exact in float32); the
Rust test repeats them.
"""

import shutil
import sys
from pathlib import Path

import numcodecs
import numpy as np
import zarr

OUT = Path(__file__).resolve().parent.parent / "crates/fingereye-interop/tests/data/reference-zarr2"

ENDS = [2, 5, 9]
N = ENDS[-1]
NCAM, H, W = 2, 4, 6
LINKS = 3
FINGERS = 2

RGB_NAMES = ["I-tip", "T-root"]
RS_NAMES = ["D435"]
LINK_NAMES = ["base", "link_1", "hand"]


# --- the formulas (frame i is the global frame index) -------------------------------------------------


def rgb_px(i, c, ch, y, x):
    return (i * 29 + c * 50 + ch * 80 + y * 6 + x) % 256


def rs_px(i, ch, y, x):
    return (200 + i * 7 + ch * 11 + y * 13 + x * 3) % 256


def qpos(i, k):
    return i * 0.25 + k * 0.5 - 1.0


def action(i, k):
    return -2.0 * i - k + 0.125


def delta(i, k):
    return (i - k) * 0.0625


def link_transform(i, l, r, c):
    eye = 1.0 if r == c else 0.0
    return eye + (i * 0.125 + l * 0.25 + r * 0.03125 if c == 3 and r < 3 else 0.0)


def tag_transform(i, f, r, c):
    eye = 1.0 if r == c else 0.0
    return eye + (f * 0.5 - i * 0.015625 + r * 0.25 if c == 3 and r < 3 else 0.0)


def tag_ori(i, f, k):
    return i + f * 0.5 + k * 0.015625


def radio(i, c, k):
    return i + c * 0.5 + k * 0.25


def build(shape, fn, dtype):
    """An array of `shape` whose element at index (i, ...) is fn(i, ...)."""
    out = np.empty(shape, dtype=dtype)
    for idx in np.ndindex(*shape):
        out[idx] = fn(*idx)
    return out


# --- the store ------------------------------------------------------------------------------------------


def append_array(root, name, data, chunk0, compressor):
    """Creates `name` empty with chunks (chunk0, ...) and appends `data` one episode at a time."""
    kwargs = {} if compressor == "default" else {"compressor": compressor}
    z = root.create_dataset(
        name,
        shape=(0, *data.shape[1:]),
        chunks=(chunk0, *data.shape[1:]),
        dtype=data.dtype,
        **kwargs,
    )
    start = 0
    for end in ENDS:
        z.resize((end, *z.shape[1:]))
        z[start:end] = data[start:end]
        start = end
    return z


def blosc_flags(path):
    """(memcpyed, byte-shuffled) from a blosc chunk's header, or None when the bytes are not blosc."""
    b = path.read_bytes()
    if len(b) < 16:
        return None
    flags = b[2]
    return bool(flags & 0x02), bool(flags & 0x01)


def main():
    if zarr.__version__.split(".")[0] != "2":
        sys.exit(f"zarr-python 2 is needed (found {zarr.__version__})")
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.parent.mkdir(parents=True, exist_ok=True)

    rgb = build((N, NCAM, 3, H, W), rgb_px, np.uint8)
    rs = build((N, 1, 3, H, W), lambda i, _s, ch, y, x: rs_px(i, ch, y, x), np.uint8)
    q = build((N, 5), qpos, np.float32)
    act = build((N, 4), action, np.float32)
    dlt = build((N, 4), delta, np.float32)
    links = build((N, LINKS, 4, 4), link_transform, np.float32)
    tags = build((N, FINGERS, 4, 4), tag_transform, np.float32)
    ori = build((N, FINGERS, 60), tag_ori, np.float32)
    rad = build((N, NCAM, 8), radio, np.float32)

    root = zarr.open(str(OUT), mode="w")
    append_array(root, "data/obs/rgb_images", rgb, 4, "default")
    append_array(root, "data/obs/rs_rgb_images", rs, 1, None)
    append_array(root, "data/obs/all_qpos", q, 1, "default")
    append_array(root, "data/obs/current_transforms", links, 4, "default")
    root.create_dataset("data/obs/abs_tag_transforms", data=tags)
    append_array(root, "data/obs/tag_ori", ori, 1, None)
    root.create_dataset(
        "data/obs/rgb_images_radio", data=rad, chunks=rad.shape, compressor=None
    )
    append_array(root, "data/actions/original_actions", act, 1, "default")
    root.create_dataset("data/actions/delta_actions", data=dlt)
    root.create_dataset("meta/rgb_camera_name_list", data=np.asarray(RGB_NAMES, dtype=str))
    root.create_dataset("meta/rs_camera_name_list", data=np.asarray(RS_NAMES, dtype=str))
    root.create_dataset("meta/link_name_list", data=np.asarray(LINK_NAMES, dtype=str))
    root.create_dataset("meta/episode_ends", data=np.asarray(ENDS, dtype=np.int64))

    # Read everything back through zarr and check it against the formulas.
    back = zarr.open(str(OUT), mode="r")
    for key, want in [
        ("data/obs/rgb_images", rgb),
        ("data/obs/rs_rgb_images", rs),
        ("data/obs/all_qpos", q),
        ("data/obs/current_transforms", links),
        ("data/obs/abs_tag_transforms", tags),
        ("data/obs/tag_ori", ori),
        ("data/obs/rgb_images_radio", rad),
        ("data/actions/original_actions", act),
        ("data/actions/delta_actions", dlt),
    ]:
        got = back[key][:]
        assert got.dtype == want.dtype and np.array_equal(got, want), key
    assert back["meta/episode_ends"][:].tolist() == ENDS
    assert back["meta/rgb_camera_name_list"][:].tolist() == RGB_NAMES

    # The blosc chunks must include real lz4 + byte-shuffle output, not only memcpyed frames.
    default = zarr.storage.default_compressor
    assert isinstance(default, numcodecs.Blosc) and default.cname == "lz4", default
    compressed = 0
    for zarray in sorted(OUT.rglob(".zarray")):
        a = back[str(zarray.parent.relative_to(OUT))]
        kinds = []
        for chunk in sorted(p for p in zarray.parent.iterdir() if not p.name.startswith(".")):
            if a.compressor is None:
                kinds.append("raw")
                continue
            memcpy, shuffle = blosc_flags(chunk)
            kinds.append(("memcpy" if memcpy else "lz4") + ("+shuffle" if shuffle else ""))
            compressed += not memcpy and shuffle
        print(
            f"{a.path:32} {str(a.dtype):5} shape {a.shape} chunks {a.chunks} "
            f"compressor {a.compressor}: {', '.join(sorted(set(kinds)))}"
        )
    assert compressed > 0, "no chunk was really compressed; enlarge the fixture"
    total = sum(p.stat().st_size for p in OUT.rglob("*") if p.is_file())
    print(f"wrote {OUT} ({total} bytes in files)")


if __name__ == "__main__":
    main()
