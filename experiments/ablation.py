"""The paper's ablations (Tables 3 and 4) on the synthetic benchmark, plus an RGB-only baseline.

    python experiments/ablation.py --workdir runs/ablation --steps 250 --seeds 3

Trains every variant of ``synthetic_small`` (same data, steps and seeds), evaluates depth
on the held-out test drives (all pixels and moving-object pixels) and pose (snippet ATE),
and writes ``<workdir>/ablation.md`` and ``ablation.json``. ``all`` and ``L_img`` run with
``--seeds`` seeds so their difference can be told from seed noise (mean ± std). Resumable:
a finished run's results are reused, an interrupted one resumes from its checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from sdjax.config import load_config
from sdjax.evaluation.run import eval_depth, eval_pose
from sdjax.train import train

#: name -> (loss terms, semantic encoder). L_img includes the mask M, as in the paper.
VARIANTS = {
    "L_img": (("img", "smooth"), True),
    "L_img + L_ss": (("img", "ss", "smooth"), True),
    "L_img + L_ss + L_road": (("img", "ss", "road", "smooth"), True),
    "L_img + L_3D": (("img", "3d", "smooth"), True),
    "all": (("img", "ss", "3d", "road", "smooth"), True),
    "all, RGB-only encoder": (("img", "ss", "3d", "road", "smooth"), False),
}
MULTI_SEED = ("L_img", "all")


def run_one(workdir: Path, name: str, seed: int, steps: int, *, depth_drives: int, pose_frames: int) -> dict:
    out = workdir / f"{name.replace(' ', '').replace(',', '_').replace('+', '_')}_seed{seed}"
    done = out / "results.json"
    if done.is_file():
        return json.loads(done.read_text())
    terms, semantic = VARIANTS[name]
    base = load_config("synthetic_small")
    config = dataclasses.replace(base, steps=steps, seed=seed, checkpoint_every=max(50, steps // 5),
                                 image_every=steps, loss=dataclasses.replace(base.loss, terms=terms),
                                 depth=dataclasses.replace(base.depth, semantic_encoder=semantic))
    t0 = time.perf_counter()
    train(config, out, show_progress=False)
    train_s = time.perf_counter() - t0
    d = eval_depth(out, drives=depth_drives, frames=24, show_progress=False)
    p = eval_pose(out, frames=pose_frames, show_progress=False)
    result = {"variant": name, "seed": seed, "steps": steps, "train_s": train_s,
              "abs_rel": d["abs_rel"], "sq_rel": d["sq_rel"], "rmse": d["rmse"], "a1": d["a1"],
              "dynamic_abs_rel": d.get("dynamic", {}).get("abs_rel", float("nan")),
              "ate_5": p["ate_5_mean"], "ate_3": p["ate_3_mean"]}
    done.write_text(json.dumps(result, indent=2))
    return result


def table(results: list[dict]) -> str:
    keys = ("abs_rel", "sq_rel", "rmse", "a1", "dynamic_abs_rel", "ate_5", "ate_3")
    lines = ["| variant | seeds | abs_rel | sq_rel | rmse | a1 | abs_rel, moving objects | ATE 5-frame (m) | ATE 3-frame (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in VARIANTS:
        rs = [r for r in results if r["variant"] == name]
        if not rs:
            continue
        cells = []
        for k in keys:
            v = np.array([r[k] for r in rs])
            cells.append(f"{v.mean():.3f} ± {v.std():.3f}" if len(v) > 1 else f"{v[0]:.3f}")
        lines.append(f"| {name} | {len(rs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", default="runs/ablation")
    p.add_argument("--steps", type=int, default=250, help="training steps per run (default: 250)")
    p.add_argument("--seeds", type=int, default=3, help="seeds for `all` and `L_img` (default: 3)")
    p.add_argument("--depth-drives", type=int, default=2, help="held-out drives for depth (default: 2)")
    p.add_argument("--pose-frames", type=int, default=100, help="frames of the pose test drive (default: 100)")
    args = p.parse_args()
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    runs = [(name, s) for name in VARIANTS for s in range(args.seeds if name in MULTI_SEED else 1)]
    t0 = time.perf_counter()
    results = []
    for i, (name, seed) in enumerate(runs):
        print(f"[{i + 1}/{len(runs)}] {name}, seed {seed}", flush=True)
        results.append(run_one(workdir, name, seed, args.steps, depth_drives=args.depth_drives,
                               pose_frames=args.pose_frames))
    wall = time.perf_counter() - t0
    md = table(results)
    header = (f"synthetic_small, {args.steps} steps per run, {len(runs)} runs; depth on {args.depth_drives} held-out "
              f"drives x 24 frames (median scaling), pose ATE on one {args.pose_frames}-frame held-out drive; "
              f"{platform.machine()}; this invocation's wall time {wall / 60:.1f} min "
              f"(training alone: {sum(r['train_s'] for r in results) / 60:.1f} min)")
    (workdir / "ablation.md").write_text(header + "\n\n" + md + "\n")
    (workdir / "ablation.json").write_text(json.dumps({"runs": results, "wall_s": wall}, indent=2))
    print(header + "\n\n" + md)


if __name__ == "__main__":
    main()
