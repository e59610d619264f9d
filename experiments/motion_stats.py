"""How the synthetic world's drives move, against KITTI's: the motion statistics table.

    python experiments/motion_stats.py
    python experiments/motion_stats.py --drives 500 --json runs/motion_stats.json

For each motion of the world (``DataConfig.motion``: ``procedural``, ``kitti``), the
training drives (``--train-frames`` frames each, the main job's 24) and the held-out pose
drives (``--pose-frames``, the main job's 150), ``--drives`` of each, and the main job's
own training drives (its config's count and length: with KITTI motion a stratified draw
over turn rates, ``sdjax.data.synthetic.dataset.kitti_segment``); then the real KITTI
sequences whole (package data): 00-08 pooled (what the training drives follow), 09, 10. Per row, the frame pairs pooled
(``sdjax.evaluation.motion_statistics``): speed mean and std (m/frame), the share of frames
below 0.1 m/frame, the yaw rate's 50th/90th/99th percentiles (degrees per frame), and the
99th percentile of how far the camera travels above or below its usual direction (degrees:
a car's camera travels along its mounting angle, bumps aside). Only
the worlds' trajectories are built; nothing is rendered.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sdjax.config import load_config
from sdjax.data.synthetic.dataset import KITTI_MOTION, MOTIONS, SplitSpec, make_split
from sdjax.data.synthetic.world import load_kitti_poses
from sdjax.evaluation import motion_statistics

COLUMNS = ("speed_mean", "speed_std", "stopped_share", "yaw_rate_p50", "yaw_rate_p90", "yaw_rate_p99", "off_axis_p99")


def table(*, drives: int, train_frames: int, pose_frames: int) -> dict[str, dict]:
    rows = {}
    for motion in MOTIONS:
        for split, frames, what in (("train", train_frames, "training"), ("test", pose_frames, "held-out pose")):
            worlds = make_split(split, SplitSpec(drives, frames, 8, 8), motion=motion)
            rows[f"{motion}: {what} drives ({drives} x {frames} frames)"] = motion_statistics(
                [d.world.T_w_c for d in worlds])
        data = load_config("synthetic_small").data
        worlds = make_split("train", SplitSpec(data.train_drives, data.frames_per_drive, 8, 8), motion=motion)
        rows[f"{motion}: the main job's training drives ({data.train_drives} x {data.frames_per_drive} frames)"] = (
            motion_statistics([d.world.T_w_c for d in worlds]))
    rows["KITTI 00-08 (real, whole)"] = motion_statistics([load_kitti_poses(s) for s in KITTI_MOTION["train"]])
    for seq in KITTI_MOTION["test"]:
        rows[f"KITTI {seq} (real, whole)"] = motion_statistics(load_kitti_poses(seq))
    return rows


def markdown(rows: dict[str, dict]) -> str:
    lines = ["| drives | pairs | speed mean (m/frame) | speed std | stopped (< 0.1 m/frame) | yaw rate p50 / p90 / p99 "
             "(deg/frame) | off-axis travel p99 (deg) |", "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['pairs']} | {r['speed_mean']:.3f} | {r['speed_std']:.3f} | "
                     f"{100 * r['stopped_share']:.1f} % | {r['yaw_rate_p50']:.2f} / {r['yaw_rate_p90']:.2f} / "
                     f"{r['yaw_rate_p99']:.2f} | {r['off_axis_p99']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--drives", type=int, default=200, help="drives per row (default: 200)")
    p.add_argument("--train-frames", type=int, default=24, help="frames per training drive (default: 24)")
    p.add_argument("--pose-frames", type=int, default=150, help="frames per held-out pose drive (default: 150)")
    p.add_argument("--json", help="also write the rows here")
    args = p.parse_args(argv)
    for name in ("drives", "train_frames", "pose_frames"):
        if getattr(args, name) < (1 if name == "drives" else 3):
            p.error(f"--{name.replace('_', '-')}: expected at least {1 if name == 'drives' else 3}, "
                    f"got {getattr(args, name)}")
    rows = table(drives=args.drives, train_frames=args.train_frames, pose_frames=args.pose_frames)
    print(markdown(rows))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
