"""Dataset against zarr-python reading the same store: every array, every episode boundary."""

import json

import numpy as np
import pytest
import zarr  # the independent reader; scripts/setup.sh --python-bindings installs it

import fingereye as fe


def test_every_array_equals_what_zarr_python_reads(recorded_dataset):
    ds = fe.Dataset(recorded_dataset)
    root = zarr.open_group(str(recorded_dataset), mode="r")
    ends = root["meta/episode_ends"][:]
    assert ds.num_episodes == len(ends) == 2
    starts = np.concatenate([[0], ends[:-1]])
    assert ds.episodes == [(int(a), int(b)) for a, b in zip(starts, ends)]
    assert len(ds) == int(ends[-1])

    spec = ds.spec
    assert spec["task"].startswith("coin")
    keys = ds.keys
    assert "timestamp_ns" in keys and "action" in keys
    assert {a["key"] for a in spec["arrays"]} | {"timestamp_ns"} == set(keys)
    dtypes = {"u8": np.uint8, "u16": np.uint16, "i64": np.int64, "f32": np.float32, "f64": np.float64}
    for key in keys:
        want = root["data/" + key][:]
        got = ds.read(key)
        assert got.dtype == want.dtype, key
        assert got.shape == want.shape, key
        assert np.array_equal(got, want), key
        arr = next((a for a in spec["arrays"] if a["key"] == key), None)
        if arr is not None:
            assert got.dtype == dtypes[arr["dtype"]], key
            assert list(got.shape[1:]) == arr["shape"], key
        for i, (a, b) in enumerate(ds.episodes):
            assert np.array_equal(ds.read(key, episode=i), want[a:b]), (key, i)


def test_episode_metadata_and_errors(recorded_dataset):
    ds = fe.Dataset(recorded_dataset)
    for i, (a, b) in enumerate(ds.episodes):
        meta = ds.episode_meta(i)
        assert (meta["start"], meta["end"]) == (a, b)
        ts = ds.read("timestamp_ns", episode=i)
        assert (meta["first_timestamp_ns"], meta["last_timestamp_ns"]) == (ts[0], ts[-1])
        assert np.all(np.diff(ts) > 0)
    json.dumps(ds.spec)  # a plain dict
    with pytest.raises(ValueError, match="episode 2"):
        ds.episode_meta(2)
    with pytest.raises(fe.FingerEyeError):
        ds.read("no/such/key")
    with pytest.raises(fe.FingerEyeError):
        ds.read("action", episode=5)


def test_not_a_dataset(tmp_path):
    with pytest.raises(fe.FingerEyeError):
        fe.Dataset(tmp_path)
