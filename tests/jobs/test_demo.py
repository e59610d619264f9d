"""The main job's baselines and tables over several held-out pose drives."""

import numpy as np
import pytest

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
        "| sdjax, mean", "| Mean Odom., mean", "| Mean Odom. as the paper's (the training drives' mean), mean"]
    assert table[-2].split(" | ")[1].startswith(f"{base['pose']['ate_5_mean']:.4f} ± ")
    assert table[-1].split(" | ")[1].startswith(f"{base['pose_paper']['ate_5_mean']:.4f} ± ")
    # 12-frame drives are shorter than KITTI's 100 m error segments: the line under the table says so.
    assert lines[-1].startswith("n/a: KITTI's t_err and r_err need a trajectory of at least 100 m")
    single = report_tables(depth, {"sequences": {"synthetic_1": runs["synthetic_1"]}}, {"depth": depth, "pose": one})
    assert [row.split(" | ")[0] for row in single["pose"].splitlines()[2:] if row.startswith("|")] == [
        "| sdjax", "| Mean Odom. (baseline)"]


def test_the_papers_mean_odom_is_the_training_drives_mean_motion():
    from sdjax.evaluation import evaluate_pose, mean_odometry
    from sdjax.jobs.evaluate import training_trajectories

    config = load_config("synthetic_small", SETS)
    base = baselines(config, depth_drives=1, depth_frames=3, pose_drives=2, pose_frames=12)
    training = training_trajectories(config)
    # The very drives training serves (same split, segments and worlds).
    from sdjax.data.sources import make_source

    small = load_config("synthetic_small", SETS + ["data.train_drives=2", "data.frames_per_drive=5"])
    few = training_trajectories(small)
    assert len(few) == 2 and all(np.array_equal(T, d.world.T_w_c) for T, d in zip(few, make_source(small).drives))
    assert len(training) == config.data.train_drives
    assert all(T.shape == (config.data.frames_per_drive, 4, 4) for T in training)
    for drive, name in zip(synthetic_drives(config, drives=2, frames=12), ("synthetic_1", "synthetic_2")):
        T_gt = drive.world.T_w_c.astype(np.float64)
        expected = evaluate_pose(T_gt, mean_odometry(T_gt, over=training))["ate_5_mean"]
        assert base["pose_paper"]["sequences"][name]["ate_5_mean"] == expected
        # Not the drive's own mean: a constant motion that did not see this drive.
        assert base["pose_paper"]["sequences"][name]["ate_5_mean"] != base["pose"]["sequences"][name]["ate_5_mean"]
    # A report table of results without it (an older baselines.json) has no such row.
    old = {k: v for k, v in base.items() if k != "pose_paper"}
    pose = base["pose"]
    assert "the paper's" not in report_tables(base["depth"], pose, old)["pose"]
    assert "the paper's" in report_tables(base["depth"], pose, base)["pose"]


def test_a_bad_pose_pairs_is_refused_before_anything_is_written(tmp_path):
    from sdjax.errors import ArgumentError
    from sdjax.jobs import run_demo

    with pytest.raises(ArgumentError, match="pose_pairs.*'both'.*expected one of 'first', 'second', 'mean'"):
        run_demo(tmp_path / "w", load_config("synthetic_small"), pose_pairs="both")
    assert not (tmp_path / "w").exists()
    from sdjax.jobs import eval_pose

    with pytest.raises(ArgumentError, match="pairs.*'both'.*expected one of 'first', 'second', 'mean'"):
        eval_pose(tmp_path / "missing", pairs="both")  # refused before the checkpoint is looked for
