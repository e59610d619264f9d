"""experiments/pose_pairs.py: the three readings of the pose net's pairs, on the suite's
learned run (``trained_tiny``)."""

import json

import pytest

from sdjax.jobs.evaluate import MEAN_ODOM, MEAN_ODOM_PAPER, eval_pose
from tests.experiments.scripts import load_script

pose_pairs = load_script("pose_pairs")


def test_each_reading_is_scored_beside_the_baselines(trained_tiny, tmp_path, capsys):
    rows = pose_pairs.main(["--checkpoints", str(trained_tiny), "--pose-frames", "12", "--json", str(tmp_path / "r.json")])
    assert json.loads((tmp_path / "r.json").read_text()) == rows
    (row,) = rows
    s = row["scores"]
    assert list(s) == ["first", "second", "mean", MEAN_ODOM, MEAN_ODOM_PAPER]
    # "first" is what eval_pose scores by default; the readings are different numbers.
    default = eval_pose(trained_tiny, drives=1, frames=12, show_progress=False)
    assert s["first"]["ate_5_mean"] == pytest.approx(default["ate_5_mean"], rel=1e-9)
    assert s[MEAN_ODOM]["ate_5_mean"] == pytest.approx(default["baselines"][MEAN_ODOM]["ate_5_mean"], rel=1e-9)
    assert len({s[p]["ate_5_mean"] for p in ("first", "second", "mean")}) == 3
    out = capsys.readouterr().out
    best = min(("first", "second", "mean"), key=lambda p: s[p]["ate_5_mean"])
    assert f"**{s[best]['ate_5_mean']:.4f}**" in out and "3-frame ATE" in out


def test_bad_arguments_are_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        pose_pairs.main(["--checkpoints", str(tmp_path / "missing")])
    assert f"--checkpoints {tmp_path / 'missing'}: no such directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        pose_pairs.main(["--checkpoints", str(tmp_path), "--pose-drives", "0"])
    assert "--pose-drives: expected at least 1, got 0" in capsys.readouterr().err
