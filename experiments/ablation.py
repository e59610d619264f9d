"""The paper's ablations (Tables 3 and 4) on the synthetic benchmark, plus an RGB-only baseline.

    python experiments/ablation.py --workdir runs/ablation --steps 250 --seeds 3

Trains every variant of ``synthetic_small`` at ``--height x --width`` (same data, steps and
seeds for every row), evaluates depth on held-out test drives (all pixels, moving-object
pixels, the largest classes) and pose on a held-out drive (snippet ATE and the error of
the translation *direction*), and writes ``<workdir>/ablation.md`` and ``ablation.json``:
mean ± std over seeds per row, and per-seed differences against ``L_img`` (paired: the
same seed is the same initialisation and data order), so a component's effect can be
told from seed noise. Resumable: a finished run's results are reused, an interrupted one
resumes from its checkpoint, so a long ablation can be run in parts (``--variants``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sdjax import hostmem
from sdjax.config import load_config
from sdjax.jobs import eval_depth, eval_pose
from sdjax.train import train

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_seeds import as_command  # noqa: E402

#: name -> (loss terms, semantic encoder). L_img includes the mask M, as in the paper.
VARIANTS = {
    "L_img": (("img", "smooth"), True),
    "L_img + L_ss": (("img", "ss", "smooth"), True),
    "L_img + L_ss + L_road": (("img", "ss", "road", "smooth"), True),
    "L_img + L_3D": (("img", "3d", "smooth"), True),
    "all": (("img", "ss", "3d", "road", "smooth"), True),
    "all, RGB-only encoder": (("img", "ss", "3d", "road", "smooth"), False),
}
BASELINE = "L_img"
#: The classes with their own abs_rel column (the largest on the synthetic streets).
CLASSES = ("road", "building", "vegetation", "car")
#: Columns: (result key, header, lower is better).
COLUMNS = (("abs_rel", "abs_rel", True), ("rmse", "rmse", True), ("a1", "a1", False),
           ("dynamic_abs_rel", "abs_rel, moving objects", True),
           *((f"abs_rel_{c}", f"abs_rel, {c}", True) for c in CLASSES),
           ("ate_5", "ATE 5-frame (m)", True), ("t_angle", "translation direction error (deg)", True))


def run_one(workdir: Path, name: str, seed: int, steps: int, *, height: int, width: int, depth_drives: int,
            pose_frames: int) -> dict:
    out = workdir / f"{name.replace(' ', '').replace(',', '_').replace('+', '_')}_seed{seed}"
    done = out / "results.json"
    if done.is_file():
        result = json.loads(done.read_text())
        if result.get("steps") == steps:  # a run of other steps trains on (or is scored) again
            return result
    terms, semantic = VARIANTS[name]
    base = load_config("synthetic_small")
    config = dataclasses.replace(base, steps=steps, seed=seed, height=height, width=width,
                                 runtime=dataclasses.replace(base.runtime, checkpoint_every=max(50, steps // 5), image_every=steps),
                                 loss=dataclasses.replace(base.loss, terms=terms),
                                 depth=dataclasses.replace(base.depth, semantic_encoder=semantic))
    t0 = time.perf_counter()
    last = train(config, out, show_progress=False)
    train_s = time.perf_counter() - t0
    d = eval_depth(out, drives=depth_drives, frames=24, show_progress=False)
    p = eval_pose(out, frames=pose_frames, show_progress=False)
    result = {"variant": name, "seed": seed, "steps": steps, "train_s": train_s,
              "abs_rel": d["abs_rel"], "sq_rel": d["sq_rel"], "rmse": d["rmse"], "a1": d["a1"],
              "dynamic_abs_rel": d.get("dynamic", {}).get("abs_rel", float("nan")),
              **{f"abs_rel_{c}": d.get("per_class", {}).get(c, {}).get("abs_rel", float("nan")) for c in CLASSES},
              "at_floor": d["range"]["at_floor"], "at_ceiling": d["range"]["at_ceiling"],
              "ate_5": p["ate_5_mean"], "ate_3": p["ate_3_mean"], "t_angle": p["t_angle_mean"],
              "final_loss": last.get("loss", float("nan"))}
    done.write_text(json.dumps(result, indent=2))
    return result


def _cell(v: np.ndarray) -> str:
    """Mean ± the sample standard deviation over seeds (as the other seed tables)."""
    return f"{v.mean():.3f} ± {v.std(ddof=1):.3f}" if len(v) > 1 else f"{v[0]:.3f}"


def table(results: list[dict]) -> str:
    """Mean ± std over seeds per variant."""
    lines = ["| variant | seeds | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
             "|---|---|" + "---|" * len(COLUMNS)]
    for name in VARIANTS:
        rs = sorted((r for r in results if r["variant"] == name), key=lambda r: r["seed"])
        if rs:
            cells = [_cell(np.array([r[k] for r in rs])) for k, _, _ in COLUMNS]
            lines.append(f"| {name} | {len(rs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired(results: list[dict], keys=("abs_rel", "dynamic_abs_rel", "ate_5", "t_angle")) -> str:
    """Per-seed differences of each variant against ``L_img`` (negative = better for every
    key here), their mean, and how many seeds improved."""
    base = {r["seed"]: r for r in results if r["variant"] == BASELINE}
    lines = ["| variant - L_img | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    for name in VARIANTS:
        if name == BASELINE:
            continue
        rs = sorted((r for r in results if r["variant"] == name and r["seed"] in base), key=lambda r: r["seed"])
        if not rs:
            continue
        cells = []
        for k in keys:
            diffs = np.array([r[k] - base[r["seed"]][k] for r in rs])
            per_seed = ", ".join(f"{x:+.3f}" for x in diffs)
            cells.append(f"{diffs.mean():+.3f} ({per_seed}; {int((diffs < 0).sum())}/{len(diffs)} better)")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", default="runs/ablation")
    p.add_argument("--steps", type=int, default=250, help="training steps per run (default: 250)")
    p.add_argument("--seeds", type=int, default=3, help="seeds for every variant (default: 3)")
    p.add_argument("--height", type=int, default=32, help="training and evaluation height (default: 32)")
    p.add_argument("--width", type=int, default=96, help="training and evaluation width (default: 96)")
    p.add_argument("--depth-drives", type=int, default=2, help="held-out drives for depth (default: 2)")
    p.add_argument("--pose-frames", type=int, default=100, help="frames of the pose test drive (default: 100)")
    p.add_argument("--variants", nargs="*", choices=list(VARIANTS), default=list(VARIANTS),
                   help="run only these (the table covers every finished run in --workdir)")
    args = p.parse_args()
    hostmem.reexec()  # huge pages for XLA's buffers (sdjax.hostmem), as `sdjax train`
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    runs = [(name, s) for name in args.variants for s in range(args.seeds)]
    t0 = time.perf_counter()
    for i, (name, seed) in enumerate(runs):
        print(f"[{i + 1}/{len(runs)}] {name}, seed {seed}", flush=True)
        run_one(workdir, name, seed, args.steps, height=args.height, width=args.width,
                depth_drives=args.depth_drives, pose_frames=args.pose_frames)
    wall = time.perf_counter() - t0
    results = [json.loads(f.read_text()) for f in sorted(workdir.glob("*/results.json"))]
    results = [r for r in results if r["steps"] == args.steps]
    header = (f"synthetic_small at {args.height}x{args.width}, {args.steps} steps per run, {len(results)} runs; depth on "
              f"{args.depth_drives} held-out drives x 24 frames (median scaling), pose on one {args.pose_frames}-frame "
              f"held-out drive; {platform.machine()}; this invocation's wall time {wall / 60:.1f} min (training of all "
              f"runs in the table: {sum(r['train_s'] for r in results) / 60:.1f} min)")
    md = table(results) + "\n\nPer-seed differences against L_img (same seed = same initialisation and data order):\n\n" + \
        paired(results)
    (workdir / "ablation.md").write_text(header + "\n\n" + md + "\n")
    (workdir / "ablation.json").write_text(json.dumps({"runs": results, "wall_s": wall}, indent=2))
    print(header + "\n\n" + md)


if __name__ == "__main__":
    raise SystemExit(as_command(main, "ablation"))
