"""The main job's baselines and tables over several held-out pose drives."""

import numpy as np

from sdjax.config import load_config
from sdjax.jobs.demo import _follows, baselines, report_tables
from sdjax.jobs.evaluate import POSE_HEADLINE, synthetic_drives


SETS = ["height=32", "width=96", "data.motion=kitti"]


def test_the_pose_baseline_of_two_drives_follows_09_and_10_and_averages_them():
    config = load_config("synthetic_small", SETS)
    base = baselines(config, depth_drives=1, depth_frames=3, pose_drives=2, pose_frames=12)
    runs = base["pose"]["sequences"]
    assert list(runs) == ["synthetic_1", "synthetic_2"]
    assert runs["synthetic_1"]["ate_5_mean"] != runs["synthetic_2"]["ate_5_mean"]  # two drives, not one twice
    for key in POSE_HEADLINE:
        np.testing.assert_equal(base["pose"][key], np.mean([r[key] for r in runs.values()]), err_msg=key)
    follows = [_follows(d) for d in synthetic_drives(config, drives=2, frames=12)]
    assert follows[0].startswith("KITTI odometry 09's frames ") and follows[1].startswith("KITTI odometry 10's frames ")
    # One drive: the same numbers as the first of two (the drives do not depend on how many).
    one = baselines(config, depth_drives=1, depth_frames=3, pose_drives=1, pose_frames=12)["pose"]
    assert one["ate_5_mean"] == runs["synthetic_1"]["ate_5_mean"]

    pose = {"sequences": {n: dict(r, ate_5_mean=r["ate_5_mean"] / 2) for n, r in runs.items()}}
    pose |= {key: float(np.mean([r[key] for r in pose["sequences"].values()])) for key in POSE_HEADLINE}
    depth = base["depth"]
    lines = report_tables(depth, pose, base)["pose"].splitlines()
    table = [line for line in lines if line.startswith("|")]
    assert [row.split(" | ")[0] for row in table[2:]] == [
        "| sdjax, synthetic_1", "| Mean Odom., synthetic_1", "| sdjax, synthetic_2", "| Mean Odom., synthetic_2",
        "| sdjax, mean", "| Mean Odom., mean"]
    assert table[-1].split(" | ")[1].startswith(f"{base['pose']['ate_5_mean']:.4f} ± ")
    # 12-frame drives are shorter than KITTI's 100 m error segments: the line under the table says so.
    assert lines[-1].startswith("n/a: KITTI's t_err and r_err need a trajectory of at least 100 m")
    single = report_tables(depth, {"sequences": {"synthetic_1": runs["synthetic_1"]}}, {"depth": depth, "pose": one})
    assert [row.split(" | ")[0] for row in single["pose"].splitlines()[2:] if row.startswith("|")] == [
        "| sdjax", "| Mean Odom. (baseline)"]
