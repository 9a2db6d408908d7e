#!/usr/bin/env bash
# Interop check with the real Python clients, on a freshly collected dataset. A venv outside the repo gets
# lerobot 0.4.4 (the newest that installs on Python 3.11) and zarr-python 3 from PyPI; then:
#
#   collect          fingereye sim collect --task coin (2 episodes) into DIR/demos.zarr
#   export           fingereye dataset export --format lerobot into DIR/lerobot
#   zarr             zarr-python walks the whole hierarchy, reads every array (data/*, meta/episode_ends)
#                    in full, checks frame counts against meta/episode_ends; its warnings are printed, and
#                    one about a file that is not a zarr node fails the check
#   lerobot-dataset  LeRobotDataset loads the export from its local root and indexes every episode's first
#                    and last frame (torchcodec and pyav video backends): episode/frame indices, timestamps,
#                    the task string, numeric features equal to the zarr arrays (observation.state =
#                    obs/joint_pos + obs/wrist_pos), decoded camera frames close to the recorded ones
#   lerobot-stats    LeRobot's own compute_stats (per episode) and aggregate_stats on the same data match the
#                    export's meta/stats.json: counts exactly, min/max/mean/std to 1e-5, quantiles to two of
#                    its histogram bins
#   train-act        lerobot-train --policy.type=act, 20 steps on the CPU, no pretrained backbone
#   train-diffusion  the same with --policy.type=diffusion
#   lerobot-import   LeRobot itself writes a dataset (LeRobotDataset.create, 2 episodes, a wrist camera as
#                    AV1 video, state and action); fingereye dataset import --from lerobot reads it back
#                    (frame counts, state and action equal to what Python wrote, camera frames within the
#                    codec's error); fingereye cache and fingereye train --preset quick train on
#                    the imported copy
#   rerun            sense --live --viz FILE.rrd on the fake rig for 5 s (a binary built with --features viz),
#                    then rerun's own CLI of the same version (rerun-sdk from PyPI, in a venv of its own:
#                    lerobot pins an older rerun-sdk) verifies the file; cameras must be JPEG-encoded
#
# Usage:
#   scripts/check-interop.sh            work in a new temporary folder (kept; its path is printed)
#   scripts/check-interop.sh DIR        work in DIR (must not exist or be empty)
#
# Environment: FINGEREYE (the binary; default $CARGO_TARGET_DIR/release/fingereye, built beforehand with
# `cargo build --release -p fingereye`), FINGEREYE_VIZ (a copy of the binary built with `--features viz`, for
# the rerun check; unset: that check is skipped), FINGEREYE_RERUN_VENV (default ~/.cache/fingereye-rerun-venv), FINGEREYE_INTEROP_VENV (default ~/.cache/fingereye-interop-venv,
# reused when it already has lerobot 0.4.4 and zarr 3), PYTHON (for a new venv; default python3.11),
# FINGEREYE_INTEROP_TORCH_CPU=1 (add the PyTorch CPU index, download.pytorch.org, up front: a CPU-only torch
# instead of PyPI's CUDA build, whose venv is ~8 GB; without it that index is tried only when plain PyPI
# fails; the project's offline machines reach PyPI but not that index), INTEROP_STEPS
# (training steps, default 20), INTEROP_NUM_WORKERS (dataloader workers, default 0), INTEROP_POLICIES
# (default "act diffusion"; empty: no training).
# Needs: network for pip (nothing else: the Hugging Face hub and W&B are switched off), ffmpeg for the
# camera videos (without it the export writes images and the checks still run). Takes about 2.5 minutes on
# 2 idle cores with the venv in place (training is most of it; ~9 minutes beside a cargo build); the first
# pip install adds about 2 minutes plus ~3 GB of downloads.
# Prints one summary line per check and exits non-zero when any failed.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fingereye-target}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
FINGEREYE="${FINGEREYE:-$CARGO_TARGET_DIR/release/fingereye}"
VENV="${FINGEREYE_INTEROP_VENV:-$HOME/.cache/fingereye-interop-venv}"
PYTHON="${PYTHON:-python3.11}"
STEPS="${INTEROP_STEPS:-20}"
NUM_WORKERS="${INTEROP_NUM_WORKERS:-0}"
POLICIES="${INTEROP_POLICIES-act diffusion}"
LEROBOT_VERSION="0.4.4"
RERUN_VERSION="0.36.3"
FINGEREYE_VIZ="${FINGEREYE_VIZ:-}"
REPO_ID="local/fingereye"

if (($# > 1)); then
    sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
if [[ ! -x "$FINGEREYE" ]]; then
    echo "check-interop: no fingereye binary at $FINGEREYE (cargo build --release -p fingereye, or set FINGEREYE)" >&2
    exit 2
fi
if (($# == 1)); then
    work="$1"
    if [[ -e "$work" && -n "$(ls -A "$work")" ]]; then
        echo "check-interop: $work is not empty" >&2
        exit 2
    fi
    mkdir -p "$work"
else
    work="$(mktemp -d "${TMPDIR:-/tmp}/fingereye-interop.XXXXXX")"
fi
work="$(cd "$work" && pwd)"
logs="$work/logs"
mkdir -p "$logs"

# No network but pip: the hub, datasets and W&B stay offline; their caches go under the work folder.
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_HOME="$work/hf" WANDB_MODE=disabled
export TORCH_HOME="$work/torch" MPLCONFIGDIR="$work/mpl" TQDM_MININTERVAL=5

names=()
results=()
declare -A status

# record NAME STATUS SECONDS DETAIL
record() {
    names+=("$1")
    status[$1]="$2"
    results+=("$(printf '%-16s %-7s %7ss  %s' "$1" "$2" "$3" "$4")")
    echo "check-interop: $1: $2 in $3 s${4:+ ($4)}"
}

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# The reason a check failed, from its log: a `FAIL:` line of ours, else the last exception line, else the
# last line.
reason_of() {
    local log="$1" r
    r="$(tr '\r' '\n' < "$log" | grep -E '^FAIL: '  | sed 's/^FAIL: //' | paste -sd ';' - || true)"
    [[ -n "$r" ]] || r="$(tr '\r' '\n' < "$log" | grep -E '^[A-Za-z_][A-Za-z0-9_.]*(Error|Exception|Exit)(:|$)' | tail -1 || true)"
    [[ -n "$r" ]] || r="$(tr '\r' '\n' < "$log" | grep -E '^(error|Error)' | tail -1 || true)"
    [[ -n "$r" ]] || r="$(tr '\r' '\n' < "$log" | grep -v '^\s*$' | tail -1 || true)"
    echo "${r:0:400}"
}

# run_check NAME COMMAND...: runs it with its output in logs/NAME.log (also shown, less progress bars).
# A check may write a one-line detail for the summary to logs/NAME.detail.
run_check() {
    local name="$1" t rc d=""
    shift
    echo
    echo "check-interop: == $name: $*" | cut -c1-300
    t="$(now)"
    set +e
    "$@" > "$logs/$name.log" 2>&1
    rc=$?
    set -e
    tr '\r' '\n' < "$logs/$name.log" |
        grep -vE '(it/s|s/it|step/s|s/step|examples/s)\]?$|^ *$' | tail -n 60 || true
    [[ -s "$logs/$name.detail" ]] && d="$(head -1 "$logs/$name.detail")"
    if ((rc == 0)); then
        record "$name" ok "$(elapsed "$t")" "$d"
    else
        record "$name" FAILED "$(elapsed "$t")" "exit $rc: $(reason_of "$logs/$name.log")"
    fi
    return 0
}

skip() {
    record "$1" SKIPPED 0.0 "$2"
}


# ---- venv ------------------------------------------------------------------------------------------
venv_ok() {
    [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" - "$LEROBOT_VERSION" <<'EOF' 2>/dev/null
import sys, importlib.metadata as m
assert m.version("lerobot") == sys.argv[1], m.version("lerobot")
assert int(m.version("zarr").split(".")[0]) >= 3
import lerobot.datasets.lerobot_dataset, zarr, torch  # noqa: F401
EOF
}
make_venv() {  # (errexit is off in an `if` condition: each step says how it failed)
    if [[ ! -x "$VENV/bin/python" ]]; then
        "$PYTHON" -m venv "$VENV" || return $?
    fi
    "$VENV/bin/python" -m pip install --upgrade pip || return $?
    local pkgs=("lerobot==$LEROBOT_VERSION" "zarr>=3")
    local cpu=(--extra-index-url https://download.pytorch.org/whl/cpu --retries 1 --timeout 30)
    if [[ "${FINGEREYE_INTEROP_TORCH_CPU:-0}" == 1 ]]; then
        "$VENV/bin/python" -m pip install "${cpu[@]}" "${pkgs[@]}"
    elif ! "$VENV/bin/python" -m pip install "${pkgs[@]}"; then
        echo "check-interop: plain PyPI failed; trying the PyTorch CPU index"
        "$VENV/bin/python" -m pip install "${cpu[@]}" "${pkgs[@]}"
    fi
    venv_ok
}
echo "check-interop: work folder $work"
echo "check-interop: fingereye $FINGEREYE ($(stat -c '%y' "$FINGEREYE" | cut -d. -f1), $(sha256sum "$FINGEREYE" | cut -c1-12))"
t="$(now)"
if venv_ok; then
    record venv ok "$(elapsed "$t")" "reused $VENV"
else
    echo "check-interop: making the venv $VENV (pip install lerobot==$LEROBOT_VERSION zarr>=3)"
    if (make_venv) > "$logs/venv.log" 2>&1; then
        record venv ok "$(elapsed "$t")" "installed into $VENV"
    else
        tail -n 20 "$logs/venv.log"
        record venv FAILED "$(elapsed "$t")" "$(reason_of "$logs/venv.log")"
    fi
fi
PY="$VENV/bin/python"
if [[ "${status[venv]}" == ok ]]; then
    "$PY" - <<'EOF'
import importlib.metadata as m
print("check-interop: " + ", ".join(f"{p} {m.version(p)}" for p in
      ["lerobot", "zarr", "torch", "torchcodec", "av", "datasets", "pyarrow", "numpy"]))
EOF
fi

# ---- collect, export --------------------------------------------------------------------------------
collect() {
    "$FINGEREYE" sim collect --task coin --episodes 2 --envs 2 --seed 0 --out "$work/demos.zarr" || return $?
    grep -E '^ *[0-9]+ episodes, [0-9]+ frames' "$logs/collect.log" | sed 's/^ *//' > "$logs/collect.detail" || true
}
export_lerobot() {
    "$FINGEREYE" dataset export --format lerobot --out "$work/lerobot" "$work/demos.zarr" || return $?
    grep -E '^LeRobot v3' "$logs/export.log" | sed 's/^.*: //' > "$logs/export.detail" || true
}
run_check collect collect
if [[ "${status[collect]}" == ok ]]; then
    run_check export export_lerobot
else
    skip export "no dataset"
fi

# ---- zarr-python ------------------------------------------------------------------------------------
zarr_check() {
    "$PY" - "$work/demos.zarr" "$work/zarr-warnings.txt" "$logs/zarr.detail" <<'EOF'
import sys, warnings
from collections import Counter

path, warn_out, detail_out = sys.argv[1:4]
fails = []
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import numpy as np
    import zarr

    root = zarr.open_group(path, mode="r")
    print(f"zarr {zarr.__version__}: {path} (zarr_format {root.metadata.zarr_format})")
    attrs = dict(root.attrs)
    fe = attrs.get("fingereye", {})
    print(f"root attrs: {sorted(attrs)}; fingereye: task {fe.get('task')!r}, "
          f"record_rate_hz {fe.get('record_rate_hz')}, {len(fe.get('arrays', []))} array specs")
    arrays = {}
    for name, node in sorted(root.members(max_depth=None)):
        if isinstance(node, zarr.Array):
            x = node[...]  # every chunk
            arrays[name] = x
            print(f"  {name:32s} {str(x.shape):22s} {str(x.dtype):8s} chunks {node.chunks} "
                  f"codecs {[type(c).__name__ for c in node.metadata.codecs]}")
    ends = arrays.get("meta/episode_ends")
    if ends is None:
        fails.append("no meta/episode_ends")
    else:
        print(f"meta/episode_ends = {ends.tolist()} ({ends.dtype})")
        if ends.ndim != 1 or ends.size == 0 or np.any(np.diff(ends) <= 0) or ends[0] <= 0:
            fails.append(f"meta/episode_ends {ends.tolist()} is not strictly increasing and positive")
    data = {k: v for k, v in arrays.items() if k.startswith("data/")}
    if not data:
        fails.append("no arrays under data/")
    for k in ("data/action", "data/timestamp_ns"):
        if k not in data:
            fails.append(f"no {k}")
    if ends is not None and ends.size:
        for k, v in data.items():
            if v.shape[0] != ends[-1]:
                fails.append(f"{k} has {v.shape[0]} frames, meta/episode_ends ends at {ends[-1]}")
    for spec in fe.get("arrays", []):
        k = "data/" + spec["key"]
        if k not in data:
            fails.append(f"{k} in the attributes' array specs but not in the hierarchy")
        elif list(data[k].shape[1:]) != spec["shape"]:
            fails.append(f"{k} shape {data[k].shape[1:]} != spec {spec['shape']}")
    print(f"read {len(arrays)} arrays ({sum(v.nbytes for v in arrays.values()) / 1e6:.1f} MB)")

counts = Counter(f"{w.category.__name__}: {w.message}" for w in caught)
with open(warn_out, "w") as f:
    for msg, n in counts.items():
        f.write(f"{msg}" + (f" (x{n})" if n > 1 else "") + "\n")
print(f"{sum(counts.values())} warnings from zarr-python ({len(counts)} distinct)")
for msg, n in counts.items():
    print(f"  warning: {msg}" + (f" (x{n})" if n > 1 else ""))
with open(detail_out, "w") as f:
    f.write(f"{len(arrays)} arrays read, no zarr warnings\n" if not counts else f"{len(arrays)} arrays read; {len(counts)} distinct zarr warnings\n")
# Nothing of ours may sit where zarr-python looks for hierarchy members: a warning about the hierarchy fails.
fails += [f"zarr-python warns: {msg}" for msg in counts if "not recognized as a component" in msg]
for f in fails:
    print("FAIL: " + f)
sys.exit(1 if fails else 0)
EOF
}
if [[ "${status[venv]}" == ok && "${status[collect]}" == ok ]]; then
    run_check zarr zarr_check
else
    skip zarr "no venv or no dataset"
fi

# ---- LeRobotDataset ---------------------------------------------------------------------------------
lerobot_check() {
    "$PY" - "$work/lerobot" "$work/demos.zarr" "$REPO_ID" "$logs/lerobot-dataset.detail" <<'EOF'
import logging, sys, warnings
from collections import Counter

root, zpath, repo_id, detail_out = sys.argv[1:5]
fails = {}  # message -> the frames it was seen at


def fail(msg, where="dataset"):
    fails.setdefault(msg, []).append(where)


notes = []  # differences from what LeRobot's own writer produces that break nothing here
logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import numpy as np
    import torch
    import torch.nn.functional as F
    import zarr
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    z = zarr.open_group(zpath, mode="r")
    fe = dict(z.attrs)["fingereye"]
    ends = z["meta/episode_ends"][...]
    starts = np.concatenate([[0], ends[:-1]])
    zkeys = {spec["key"] for spec in fe["arrays"]} | {"timestamp_ns"}

    def feature_name(key):  # crates/fingereye-interop/src/lerobot.rs: feature_name
        if key == "action":
            return "action"
        if key == "obs/proprio":
            return "observation.state"
        if key.startswith("obs/"):
            rest = key[4:]
            if rest.endswith("/rgb") and "/" not in rest[:-4]:
                return "observation.images." + rest[:-4]
            return "observation." + rest.replace("/", ".")
        return key.replace("/", ".")

    def zarr_frame(name, i):
        """The recorded values of LeRobot feature `name` at frame i, or None."""
        if name == "observation.state" and "obs/proprio" not in zkeys:
            parts = [k for k in ("obs/joint_pos", "obs/wrist_pos") if k in zkeys]
            return np.concatenate([z["data/" + k][i].reshape(-1) for k in parts]) if parts else None
        for k in zkeys:
            if feature_name(k) == name:
                return z["data/" + k][i]
        return None

    for backend in ("torchcodec", "pyav"):
        ds = LeRobotDataset(repo_id, root=root, video_backend=backend)
        m = ds.meta
        if backend == "torchcodec":
            print(f"LeRobotDataset {repo_id} at {root}: codebase {m.info['codebase_version']}, "
                  f"{ds.num_episodes} episodes, {ds.num_frames} frames, fps {ds.fps}, "
                  f"video keys {m.video_keys}, image keys {m.image_keys}")
            print("features:")
            for k, f in m.features.items():
                print(f"  {k:34s} {f['dtype']:8s} {f['shape']}")
            print(f"tasks: {m.tasks.to_dict()}")
            if ds.num_frames != int(ends[-1]) or ds.num_episodes != len(ends):
                fail(f"{ds.num_episodes} episodes / {ds.num_frames} frames, "
                     f"zarr has {len(ends)} / {ends[-1]}")
            for k, f in m.features.items():
                if f["dtype"] != "string" and k not in m.stats:
                    notes.append(f"meta/stats.json has no {k} (LeRobot's writer has stats of every "
                                 "non-string feature; aggregate_stats skips missing keys)")
            for need in ("observation.state", "action"):
                if need not in m.features:
                    fail(f"no {need} feature (ACT and diffusion read it)")
        mad_max = {}
        for e in range(ds.num_episodes):
            ep = m.episodes[e]
            a, b = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
            if (a, b) != (int(starts[e]), int(ends[e])):
                fail(f"episode {e}: frames {a}..{b}, zarr {starts[e]}..{ends[e]}")
            for i in (a, b - 1):
                item = ds[i]
                where = f"[{backend}] episode {e} frame {i}"
                fi = i - a
                if int(item["episode_index"]) != e or int(item["frame_index"]) != fi or int(item["index"]) != i:
                    fail(f"episode_index/frame_index/index "
                         f"{int(item['episode_index'])}/{int(item['frame_index'])}/{int(item['index'])}", where)
                if abs(float(item["timestamp"]) - fi / ds.fps) > 1e-4:
                    fail(f"timestamp {float(item['timestamp'])} != {fi}/{ds.fps}", where)
                task = item.get("task")
                if task != fe["task"]:
                    fail(f"item['task'] is {task!r} ({type(task).__name__}), "
                         f"expected the task string {fe['task']!r}", where)
                for k, f in m.features.items():
                    if k not in item:
                        fail(f"no {k} in the item", where)
                        continue
                    v = item[k]
                    ref = zarr_frame(k, i)
                    if ref is None:
                        continue
                    if f["dtype"] in ("video", "image"):
                        # LeRobot: float32 CHW in [0, 1]; ours: uint8 HWC.
                        def chw(x):
                            return torch.from_numpy(np.ascontiguousarray(x)).permute(2, 0, 1).float() / 255
                        want = chw(ref)
                        if tuple(v.shape) != tuple(want.shape) or v.dtype != torch.float32:
                            fail(f"{k} {tuple(v.shape)} {v.dtype}, expected {tuple(want.shape)} float32", where)
                            continue
                        # The recorded frames carry per-pixel camera noise that the video codec mostly
                        # removes: compare 4 x 4 block means, and check that the decoded frame is
                        # nearer the recorded frame i than frames i - 1 and i + 1 of its episode.
                        mad = float((F.avg_pool2d(v[None], 4) - F.avg_pool2d(want[None], 4)).abs().mean())
                        mad_max[k] = max(mad_max.get(k, 0.0), mad)
                        if mad > 0.05:
                            fail(f"{k} mean |decoded - recorded| over 4x4 blocks = "
                                 f"{mad:.3f} (> 0.05)", where)
                        if f["dtype"] == "video":
                            d = {j: float((v - chw(zarr_frame(k, j))).abs().mean())
                                 for j in (i - 1, i, i + 1) if a <= j < b}
                            if min(d, key=d.get) != i:
                                fail(f"{k} decodes nearer recorded frame "
                                     f"{min(d, key=d.get)} (mean abs diff {d})", where)
                    else:
                        want = torch.from_numpy(np.asarray(ref)).reshape(v.shape)
                        if v.dtype != want.dtype or not torch.equal(v, want):
                            fail(f"{k} {v.tolist()} ({v.dtype}) != zarr {want.tolist()} ({want.dtype})", where)
        print(f"[{backend}] indexed first and last frame of {ds.num_episodes} episodes; "
              f"max mean |decoded - recorded| (4x4 blocks) per camera: "
              + ", ".join(f"{k.split('.')[-1]} {v:.4f}" for k, v in mad_max.items()))
        if backend == "torchcodec":
            item = ds[0]
            print("item keys: " + ", ".join(
                f"{k} {tuple(v.shape)}" if hasattr(v, "shape") else f"{k}={v!r}" for k, v in item.items()))

counts = Counter(f"{w.category.__name__}: {w.message}" for w in caught)
for msg, n in counts.items():
    print(f"warning: {msg}" + (f" (x{n})" if n > 1 else ""))
for n in dict.fromkeys(notes):
    print("note: " + n)
with open(detail_out, "w") as f:
    f.write(f"{ds.num_episodes} episodes, {ds.num_frames} frames, {len(m.features)} features, "
            f"{2 * ds.num_episodes} frames indexed per backend (torchcodec, pyav)"
            + (f"; {len(set(notes))} notes" if notes else "") + "\n")
for msg, where in fails.items():
    print(f"FAIL: {msg} ({where[0]}" + (f" and {len(where) - 1} more" if len(where) > 1 else "") + ")")
sys.exit(1 if fails else 0)
EOF
}
if [[ "${status[venv]}" == ok && "${status[export]:-}" == ok ]]; then
    run_check lerobot-dataset lerobot_check
else
    skip lerobot-dataset "no venv or no export"
fi

# ---- lerobot-stats -------------------------------------------------------------------------------------
# LeRobot's own statistics code (compute_stats: get_feature_stats per episode, aggregate_stats over them) on
# the exported data (numeric columns from the parquet file; camera frames from the zarr store, which is
# what LeRobot's writer sees before it encodes video) against the export's meta/stats.json.
lerobot_stats() {
    "$PY" - "$work/lerobot" "$work/demos.zarr" "$REPO_ID" "$logs/lerobot-stats.detail" <<'EOF'
import sys, warnings

warnings.simplefilter("ignore")
import numpy as np
import pyarrow.parquet as pq
import zarr
from lerobot.datasets.compute_stats import aggregate_stats, get_feature_stats
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

root, zpath, repo_id, detail_out = sys.argv[1:5]
meta = LeRobotDatasetMetadata(repo_id, root=root)
ours = meta.stats
table = pq.read_table(f"{root}/data/chunk-000/file-000.parquet")
z = zarr.open_group(zpath, mode="r")
fails = []


def column(name):
    col = table.column(name).to_pylist()
    return np.asarray(col, dtype=np.float64).reshape(len(col), -1)


def camera_frames(name):
    # observation.images.<cam> is data/obs/<cam>/rgb (HWC uint8); LeRobot's image stats take NCHW.
    cam = name.split(".", 2)[2]
    return z[f"data/obs/{cam}/rgb"][...].transpose(0, 3, 1, 2)


per_episode = []
for e in range(meta.total_episodes):
    ep = meta.episodes[e]
    a, b = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    stats = {}
    for name, f in meta.features.items():
        if f["dtype"] == "string":
            continue
        if f["dtype"] in ("video", "image"):
            # What compute_episode_stats does with the sampled images (for episodes under 100 frames of
            # under 300 px, every frame at full size), but in floats: 0.4.4 squares the uint8 pixels in
            # place, which overflows and gives a std near 0 (lerobot issue 3682, fixed upstream after
            # 0.4.4 by promoting to float first); our export stores the true std.
            frames = camera_frames(name)[a:b].astype(np.float64)
            s = get_feature_stats(frames, axis=(0, 2, 3), keepdims=True)
            stats[name] = {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in s.items()}
        else:
            values = column(name)[a:b]
            if list(f["shape"]) == [1]:
                values = values.reshape(-1)
            stats[name] = get_feature_stats(values, axis=0, keepdims=values.ndim == 1)
    per_episode.append(stats)
theirs = aggregate_stats(per_episode)

worst = {}
for name, want in sorted(theirs.items()):
    if name not in ours:
        fails.append(f"{name}: not in meta/stats.json")
        continue
    got = ours[name]
    lo = np.asarray(want["min"], dtype=np.float64)
    hi = np.asarray(want["max"], dtype=np.float64)
    scale = np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    # A LeRobot quantile is read off a 5,000-bin histogram between an episode's min and max.
    qtol = 2 * (hi - lo) / 5000 + 1e-6 * scale
    for stat, w in want.items():
        if stat not in got:
            fails.append(f"{name}: no {stat} in meta/stats.json")
            continue
        g = np.asarray(got[stat], dtype=np.float64)
        w = np.asarray(w, dtype=np.float64)
        if g.shape != w.shape:
            fails.append(f"{name}.{stat}: shape {g.shape}, LeRobot's {w.shape}")
            continue
        if stat == "count":
            if not np.array_equal(g, w):
                fails.append(f"{name}.count: {g.tolist()}, LeRobot's {w.tolist()}")
            continue
        tol = np.broadcast_to(qtol if stat.startswith("q") else 1e-5 * scale, w.shape)
        dev = float(np.max(np.abs(g - w) / tol))
        kind = "quantiles" if stat.startswith("q") else "min/max/mean/std"
        worst[kind] = max(worst.get(kind, 0.0), dev)
        if not dev <= 1.0:
            fails.append(f"{name}.{stat}: {g.ravel()[:4].tolist()} vs LeRobot's {w.ravel()[:4].tolist()}")
extra = sorted(set(ours) - set(theirs))
if extra:
    fails.append(f"meta/stats.json has features LeRobot computes none for: {extra}")
summary = ", ".join(f"{k} {v:.3f}" for k, v in worst.items())
print(f"{len(theirs)} features compared over {meta.total_episodes} episodes; worst deviation in units of "
      f"the tolerance (min/max/mean/std: 1e-5 of the scale; quantiles: 2 histogram bins): {summary}")
with open(detail_out, "w") as f:
    f.write(f"{len(theirs)} features equal LeRobot's compute_stats + aggregate_stats; worst {summary} "
            "of the tolerance\n")
for msg in fails:
    print("FAIL: " + msg)
sys.exit(1 if fails else 0)
EOF
}
if [[ "${status[venv]}" == ok && "${status[export]:-}" == ok ]]; then
    run_check lerobot-stats lerobot_stats
else
    skip lerobot-stats "no venv or no export"
fi

# ---- lerobot-train ------------------------------------------------------------------------------------
train() {
    local policy="$1"
    "$VENV/bin/lerobot-train" \
        --dataset.repo_id="$REPO_ID" --dataset.root="$work/lerobot" \
        --policy.type="$policy" --policy.device=cpu --policy.use_amp=false \
        --policy.pretrained_backbone_weights=null --policy.push_to_hub=false \
        --steps="$STEPS" --batch_size=2 --num_workers="$NUM_WORKERS" \
        --log_freq=5 --eval_freq=0 --save_freq="$STEPS" \
        --output_dir="$work/$policy" --job_name="fingereye_$policy" --wandb.enable=false || return $?
    # The checkpoint after the last step must be there.
    if [[ ! -f "$work/$policy/checkpoints/last/pretrained_model/model.safetensors" ]]; then
        echo "FAIL: no checkpoints/last/pretrained_model/model.safetensors"
        return 1
    fi
    tr '\r' '\n' < "$logs/train-$policy.log" | grep -o "step:$STEPS .*loss:[^ ]*" | tail -1 |
        sed 's/$/, checkpoint saved/' > "$logs/train-$policy.detail" || true
}
for policy in $POLICIES; do
    if [[ "${status[venv]}" == ok && "${status[export]:-}" == ok ]]; then
        run_check "train-$policy" train "$policy"
    else
        skip "train-$policy" "no venv or no export"
    fi
done

# ---- a LeRobot-written dataset, imported and trained on ---------------------------------------------
lerobot_import() {
    "$VENV/bin/python" - "$work/native" <<'EOF' || return $?
import sys, json
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root = sys.argv[1]
features = {
    "observation.state": {"dtype": "float32", "shape": (4,), "names": ["j0", "j1", "j2", "j3"]},
    "action": {"dtype": "float32", "shape": (3,), "names": ["a0", "a1", "a2"]},
    "observation.images.wrist": {"dtype": "video", "shape": (64, 96, 3), "names": ["height", "width", "channels"]},
}
ds = LeRobotDataset.create("local/native", fps=10, features=features, root=root, robot_type="test_arm")
truth = {"state": [], "action": [], "image": []}
for ep, n in enumerate([23, 17]):
    for i in range(n):
        g = len(truth["state"])
        state = (np.arange(4, dtype=np.float32) + g * 0.5).astype(np.float32)
        action = (-np.arange(3, dtype=np.float32) - g).astype(np.float32)
        yy, xx = np.mgrid[0:64, 0:96]
        img = np.stack([(xx * 2 + g * 3) % 256, (yy * 3) % 256, np.full_like(xx, 40 + 4 * g)], -1).astype(np.uint8)
        ds.add_frame({"observation.state": state, "action": action, "observation.images.wrist": img, "task": "push the block"})
        truth["state"].append(state.tolist()); truth["action"].append(action.tolist()); truth["image"].append(img)
    ds.save_episode()
ds.finalize()
np.save(root + "-images.npy", np.stack(truth["image"]))
json.dump({"state": truth["state"], "action": truth["action"]}, open(root + "-truth.json", "w"))
print("LeRobot wrote 40 frames in 2 episodes")
EOF
    "$FINGEREYE" dataset import --from lerobot --out "$work/imported.zarr" "$work/native" || return $?
    "$VENV/bin/python" - "$work/native" "$work/imported.zarr" <<'EOF' || return $?
import sys, json
import numpy as np, zarr
native, imported = sys.argv[1], sys.argv[2]
truth = json.load(open(native + "-truth.json"))
images = np.load(native + "-images.npy")
g = zarr.open_group(imported, mode="r")
ends = g["meta/episode_ends"][:].tolist()
assert ends == [23, 40], ends
spec = g.attrs["fingereye"]
assert spec["task"] == "push the block", spec["task"]
state = g["data/obs/proprio"][:]
action = g["data/action"][:]
assert np.array_equal(state, np.array(truth["state"], dtype=np.float32)), "state differs"
assert np.array_equal(action, np.array(truth["action"], dtype=np.float32)), "action differs"
rgb = g["data/obs/wrist/rgb"][:]
assert rgb.shape == images.shape, (rgb.shape, images.shape)
err = np.abs(rgb.astype(np.float64) - images.astype(np.float64)).mean(axis=(1, 2, 3))
assert err.max() < 8.0, f"camera frames off by up to {err.max():.2f} DN (mean abs)"
print(f"imported: episode_ends {ends}, state and action identical, camera mean abs error max {err.max():.2f} DN")
EOF
    "$FINGEREYE" cache --dataset "$work/imported.zarr" || return $?
    "$FINGEREYE" train --preset quick --dataset "$work/imported.zarr" --out "$work/imported-run" --steps "$STEPS" || return $?
    grep -E '^imported:' "$logs/lerobot-import.log" | sed 's/^imported: //' > "$logs/lerobot-import.detail" || true
}
if [[ "${status[venv]}" == ok ]]; then
    run_check lerobot-import lerobot_import
else
    skip lerobot-import "no venv"
fi

# ---- rerun: a live recording on the fake rig, verified by rerun's own CLI ----------------------------
rerun_check() {
    local rvenv="${FINGEREYE_RERUN_VENV:-$HOME/.cache/fingereye-rerun-venv}"
    if ! "$rvenv/bin/rerun" --version 2>/dev/null | grep -q "rerun-cli $RERUN_VERSION "; then
        "$PYTHON" -m venv "$rvenv" && "$rvenv/bin/pip" install --quiet "rerun-sdk==$RERUN_VERSION" || return $?
    fi
    "$rvenv/bin/rerun" analytics disable > /dev/null 2>&1 || true
    local rrd="$work/live.rrd" seconds=5
    "$FINGEREYE_VIZ" sense --live --config crates/fingereye-hw/presets/rig-fake.toml --seconds "$seconds" --viz "$rrd" || return $?
    "$rvenv/bin/rerun" rrd verify "$rrd" || return $?
    "$rvenv/bin/rerun" rrd stats "$rrd" > "$work/live.stats.txt" 2>&1 || true
    local bytes mb_per_hour images
    bytes=$(stat -c %s "$rrd")
    mb_per_hour=$(awk -v b="$bytes" -v s="$seconds" 'BEGIN { printf "%.0f", b / 1e6 / s * 3600 }')
    # Every camera frame as an encoded image (the camera's JPEG), none as raw pixels.
    local chunks="$work/live.chunks.txt" images raw
    "$rvenv/bin/rerun" rrd print --verbose "$rrd" > "$chunks" 2>/dev/null || true
    images=$(grep -c "/camera@EncodedImage:blob" "$chunks" || true)
    raw=$(grep -c "@Image:buffer" "$chunks" || true)
    echo "live.rrd: $bytes bytes in $seconds s ($mb_per_hour MB per hour), $images chunks of encoded camera images, $raw of raw images"
    if ((images == 0 || raw > 0)); then
        echo "FAIL: cameras must be logged as encoded images only"
        return 1
    fi
    if ((bytes > 20000000)); then
        echo "FAIL: $bytes bytes in $seconds s (raw images would be ~73 MB; JPEGs a few MB)"
        return 1
    fi
    echo "rerun rrd verify ok; $((bytes / 1000)) kB per $seconds s, ~$mb_per_hour MB per hour, cameras as JPEG" > "$logs/rerun.detail"
}
if [[ -x "$FINGEREYE_VIZ" ]]; then
    run_check rerun rerun_check
else
    skip rerun "no viz build at $FINGEREYE_VIZ (cargo build --release -p fingereye --features viz, then set FINGEREYE_VIZ)"
fi

# ---- summary ----------------------------------------------------------------------------------------
echo
echo "check-interop: summary (work folder $work, logs in logs/)"
failed=0
for i in "${!names[@]}"; do
    echo "  ${results[$i]}"
    [[ "${status[${names[$i]}]}" == ok ]] || failed=1
done
if [[ -s "$work/zarr-warnings.txt" ]]; then
    echo "check-interop: zarr-python warnings:"
    sed 's/^/  /' "$work/zarr-warnings.txt"
fi
exit "$failed"
