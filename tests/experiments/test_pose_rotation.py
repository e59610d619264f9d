"""experiments/pose_rotation.py: the rotation gains and the objective at the true rotation,
on the suite's learned run (``trained_tiny``)."""

import json

import numpy as np
import pytest

from sdjax.data.synthetic.dataset import SplitSpec, make_split
from tests.experiments.scripts import load_script
from tests.train.tiny import LEARNED

pose_rotation = load_script("pose_rotation")


def test_the_gains_and_the_objective_at_the_true_rotation(trained_tiny, tmp_path, capsys):
    r = pose_rotation.main(["--checkpoint", str(trained_tiny), "--pose-frames", "12", "--every", "3",
                            "--json", str(tmp_path / "r.json")])
    assert json.loads((tmp_path / "r.json").read_text()) == r
    d = LEARNED.data
    assert [g["drive"] for g in r["gains"]] == ["held-out 1"] + [f"training {k + 1}" for k in range(d.train_drives)]
    # The training rows are the run's own worlds: their true yaw is the drives' own.
    first = make_split("train", SplitSpec(d.train_drives, d.frames_per_drive, LEARNED.height, LEARNED.width))[0]
    true_rel = np.linalg.inv(first.world.T_w_c[:-1].astype(np.float64)) @ first.world.T_w_c[1:].astype(np.float64)
    yaw = np.degrees(np.abs(np.arctan2(true_rel[:, 0, 2], true_rel[:, 2, 2]))).mean()
    assert r["gains"][1]["true_yaw_deg_per_frame"] == pytest.approx(yaw, rel=1e-6)
    # The sideways fit is of the drive's moving pairs: every pair of a procedural drive.
    assert r["gains"][1]["sideways"]["pairs"] == d.frames_per_drive - 1
    o = r["objective"]
    snippets = sum(len(range(1, d.frames_per_drive - 1, 3)) for _ in range(d.train_drives))
    assert all(v["snippets"] == snippets for v in o.values())
    assert o["prediction"]["total_change"] == 0 and o["prediction"]["lower_share"] == 0
    # Turning every true rotation the other way costs more than taking it as it is (measured:
    # +0.021 against +0.010 on the learned run, whose translations make up for its rotations).
    assert o["true rotation mirrored"]["total_change"] > o["true rotation, predicted translation"]["total_change"]
    # Where the 5-frame ATE comes from, per drive, beside Mean Odom.'s (12 frames: 8 snippets).
    from sdjax.evaluation import ate_parts

    parts = r["gains"][0]["ate_5_parts"]
    assert list(parts) == ["prediction", "true rotation", "true direction", "true length"]
    assert all(v >= 0 for v in parts.values()) and r["gains"][0]["mean_odom_ate_5"] > 0
    assert ate_parts(true_rel, true_rel)["prediction"] == pytest.approx(0.0, abs=1e-12)
    out = capsys.readouterr().out
    assert "| held-out 1 | 12 |" in out and "| true rotation mirrored |" in out and "per deg of yaw error" in out
    assert f"| held-out 1 | {parts['prediction']:.4f} | {parts['true rotation']:.4f} |" in out


def test_bad_arguments_are_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        pose_rotation.main(["--checkpoint", str(tmp_path / "missing")])
    assert f"--checkpoint {tmp_path / 'missing'}: no such directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        pose_rotation.main(["--checkpoint", str(tmp_path), "--pose-frames", "4"])
    assert "--pose-frames: expected at least 5, got 4" in capsys.readouterr().err
