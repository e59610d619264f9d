"""``sdjax eval pose --pred`` reads the peers' trajectory formats, not only KITTI's 12 columns."""

from importlib import resources

import numpy as np
import pytest

from sdjax.data.errors import DataError
from sdjax.data.kitti import read_poses
from sdjax.errors import ArgumentError
from sdjax.evaluation import write_kitti
from sdjax.jobs import eval_pose


def _trajectory(tmp_path, n):
    gt = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:n]
    write_kitti(tmp_path / "gt.txt", gt)
    return gt


def test_a_13_column_trajectory_scores_as_its_12_column_twin(tmp_path):
    """kitti-odom-eval / DF-VO write the frame index first, possibly for a subset of frames."""
    gt = _trajectory(tmp_path, n=200)
    frames = np.arange(20, 170)
    pred = gt[frames].copy()
    pred[:, :3, 3] += np.random.default_rng(1).normal(scale=0.05, size=(len(frames), 3))
    (tmp_path / "pred13.txt").write_text("".join(
        f"{f} " + " ".join(f"{v:.9e}" for v in t[:3].ravel()) + "\n" for f, t in zip(frames, pred)))
    write_kitti(tmp_path / "pred12.txt", pred)
    write_kitti(tmp_path / "gt_subset.txt", gt[frames])
    a = eval_pose(pred=tmp_path / "pred13.txt", gt=tmp_path / "gt.txt")
    b = eval_pose(pred=tmp_path / "pred12.txt", gt=tmp_path / "gt_subset.txt")
    ra, rb = a["sequences"]["pred13"], b["sequences"]["pred12"]
    assert ra == rb and np.isfinite(ra["ate_5_mean"]) and 0 < ra["ate_5_mean"] < 0.2
    (tmp_path / "bad.txt").write_text("5 " + " ".join(["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"])
                                      + "\n3 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DataError, match=r"bad.txt:2: frame index 3: expected an integer >= 0, above"):
        eval_pose(pred=tmp_path / "bad.txt", gt=tmp_path / "gt.txt")
    with pytest.raises(ArgumentError, match="names frame 169 but .* has 100 poses"):
        write_kitti(tmp_path / "gt100.txt", gt[:100])
        eval_pose(pred=tmp_path / "pred13.txt", gt=tmp_path / "gt100.txt")
