#!/usr/bin/env bash
# Builds the wheel, installs it (not editable) into a fresh venv and uses it from outside
# the checkout: what a user of `pip install sdjax` gets. Called by .ci/run.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/build" && "$work/build/bin/pip" install -q --upgrade pip
"$work/build/bin/pip" wheel -q --no-deps -w "$work/dist" "$repo"
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q "$work"/dist/sdjax-*.whl
cd "$work"  # nothing of the checkout is importable from here
py="$work/venv/bin/python"
"$py" - "$repo" <<'PY'
import sys, sdjax
assert not sdjax.__file__.startswith(sys.argv[1]), f"imported the checkout, not the wheel: {sdjax.__file__}"
from sdjax.config import available_configs
from sdjax.data.kitti import read_split
n = len(read_split("eigen", "test"))
assert n == 697, f"read_split('eigen', 'test'): {n} lines, expected 697"
assert {"synthetic_small", "kitti_eigen", "kitti_odom"} <= set(available_configs()), available_configs()
from importlib import resources
assert resources.files("sdjax.models").joinpath("onednn_conv.cc").is_file(), "the oneDNN extension's source is not in the wheel"
assert resources.files("sdjax.losses").joinpath("label_distance.cc").is_file(), "the L_ss kernel's source is not in the wheel"
from sdjax.losses import native
assert native.available(), f"the L_ss kernel does not build from the wheel: {native.unavailable_reason()}"
print(f"wheel: {sdjax.__file__}; eigen test split {n} lines; configs {available_configs()}")
PY
"$work/venv/bin/sdjax" --help > /dev/null
"$work/venv/bin/sdjax" train --config synthetic_small --workdir "$work/run" --set steps=2 --set runtime.log_every=1 \
  --no-progress
test -f "$work/run/metrics.jsonl" && test -d "$work/run/checkpoints/2"
"$py" - <<'PY'
# A tiny trajectory: the first 130 poses of KITTI 09 (package data) and a noisy copy.
import numpy as np
from importlib import resources
from sdjax.data.trajectory import read_poses, write_kitti
gt = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:130]
pred = gt.copy()
pred[:, :3, 3] += np.random.default_rng(0).normal(scale=0.05, size=(len(gt), 3))
write_kitti("gt.txt", gt)
write_kitti("pred.txt", pred)
PY
"$work/venv/bin/sdjax" eval pose --pred pred.txt --gt gt.txt --json pose.json
"$py" -c 'import json, math; r = json.load(open("pose.json")); assert math.isfinite(r["ate_5_mean"]) and r["ate_5_mean"] < 0.2, r; print("eval pose ok: ATE5", r["ate_5_mean"])'
echo "wheel smoke test passed"
