"""Which of the pose net's two readings of a frame pair to chain: the 5-frame ATE of each,
and of their mean, for trained runs on the synthetic world.

    python experiments/pose_pairs.py --checkpoints runs/demo_seeds/seed0 runs/demo_seeds/seed1
    python experiments/pose_pairs.py --checkpoints runs/kitti_seeds/seed* --pose-drives 10 --json runs/pairs.json

The pose network sees 3-frame stacks and predicts both pairs of each, so every inner pair
of a sequence is predicted twice (``sdjax.models.predict_pair_poses``: ``pairs="first"``,
where it is a stack's first pair, sdjax's default; ``"second"``, where it is a stack's
second; ``"mean"``, their mean). For each checkpoint the held-out pose drives (the main
job's: ``--pose-drives`` of ``--pose-frames``) are scored each way with
``sdjax.jobs.eval_pose``, beside Mean Odom. in its two forms (each drive's own mean motion;
the paper's, the training drives' mean), which no reading changes. One row per checkpoint:
the mean over the drives of the 5-frame and 3-frame ATE of each reading.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sdjax.jobs.evaluate import MEAN_ODOM, MEAN_ODOM_PAPER, TrainedRun, eval_pose
from sdjax.models.inference import PAIRS

from pose_rotation import _at_least  # the neighbour script's flag parser

#: The pose numbers reported per reading.
METRICS = ("ate_5_mean", "ate_3_mean")


def score(checkpoint, *, pose_drives: int, pose_frames: int) -> dict:
    """One checkpoint: ``{reading: {metric: value}}`` for every reading, and the two Mean
    Odom. forms under their names."""
    run = TrainedRun.load(checkpoint)  # one restore, one rendering of the drives, for all three readings
    out = {}
    for pairs in PAIRS:
        r = eval_pose(run, drives=pose_drives, frames=pose_frames, pairs=pairs, show_progress=False)
        out[pairs] = {m: r[m] for m in METRICS}
    out |= {name: {m: r["baselines"][name][m] for m in METRICS} for name in (MEAN_ODOM, MEAN_ODOM_PAPER)
            if name in r["baselines"]}
    return {"checkpoint": str(checkpoint), "step": run.step, "drives": pose_drives, "frames": pose_frames,
            "scores": out}


def markdown(rows: list[dict], metric: str = "ate_5_mean") -> str:
    """One line per checkpoint: ``metric`` of each reading and of the baselines; the best
    reading in bold."""
    names = list(rows[0]["scores"])
    lines = ["| checkpoint | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for row in rows:
        s = row["scores"]
        best = min(PAIRS, key=lambda p: s[p][metric])
        cells = [f"**{s[n][metric]:.4f}**" if n == best else f"{s[n][metric]:.4f}" for n in names]
        lines.append(f"| {row['checkpoint']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoints", nargs="+", required=True,
                        help="training workdirs on the synthetic world (or their checkpoints/)")
    parser.add_argument("--pose-drives", type=_at_least(1, "--pose-drives"), default=1,
                        help="held-out pose drives (default: 1, the main job's)")
    parser.add_argument("--pose-frames", type=_at_least(5, "--pose-frames"), default=150,
                        help="frames per held-out pose drive (default: 150, the main job's)")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args(argv)
    for c in args.checkpoints:
        if not Path(c).is_dir():
            parser.error(f"--checkpoints {c}: no such directory")
    rows = [score(c, pose_drives=args.pose_drives, pose_frames=args.pose_frames) for c in args.checkpoints]
    print("5-frame ATE (m), mean over the drives:\n")
    print(markdown(rows))
    print("\n3-frame ATE (m):\n")
    print(markdown(rows, "ate_3_mean"))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    main()
