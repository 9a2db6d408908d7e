"""Shared fixtures: the shared test frames, the `fingereye` CLI, and a dataset it records.

Missing inputs skip a test on a developer's machine and fail it under CI=true, so that CI can never
pass by running nothing.
"""

import json
import os
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
TAGS = ROOT.parent / "shared" / "data" / "tags"


def _missing(what):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{what} is missing (CI=true: a missing input is a failure, not a skip)")
    pytest.skip(f"{what} is missing")


@pytest.fixture(scope="session")
def tags_dir():
    """../shared/data/tags: 50 frames rendered outside the project, with gt.json."""
    if not (TAGS / "gt.json").is_file():
        _missing(f"the shared tag frames ({TAGS})")
    return TAGS


@pytest.fixture(scope="session")
def gt(tags_dir):
    return json.loads((tags_dir / "gt.json").read_text())


@pytest.fixture(scope="session")
def cli():
    """The `fingereye` binary: $FINGEREYE_BIN, else the release build in $CARGO_TARGET_DIR."""
    candidates = []
    if os.environ.get("FINGEREYE_BIN"):
        candidates.append(pathlib.Path(os.environ["FINGEREYE_BIN"]))
    target = os.environ.get("CARGO_TARGET_DIR", str(pathlib.Path.home() / ".cache" / "fingereye-target"))
    candidates.append(pathlib.Path(target) / "release" / "fingereye")
    candidates.append(ROOT / "target" / "release" / "fingereye")
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    found = shutil.which("fingereye")
    if found:
        return pathlib.Path(found)
    _missing("the fingereye binary (cargo build --release -p fingereye, or set FINGEREYE_BIN)")


@pytest.fixture(scope="session")
def recorded_dataset(cli, tmp_path_factory):
    """Two coin demonstrations from the twin (cameras, proprioception, actions, plate ΔL)."""
    out = tmp_path_factory.mktemp("dataset") / "coin"
    subprocess.run(
        [str(cli), "sim", "collect", "--task", "coin", "--episodes", "2", "--seed", "3", "--out", str(out)],
        check=True,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
    )
    return out
