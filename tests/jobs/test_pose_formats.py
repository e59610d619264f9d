"""``sdjax eval pose --pred`` reads the peers' trajectory formats, not only KITTI's 12 columns."""

from importlib import resources

import numpy as np
import pytest

from sdjax.data.errors import DataError
from sdjax.data.trajectory import read_poses, read_tum, write_kitti, write_tum
from sdjax.errors import ArgumentError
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


def test_a_tum_trajectory_scores_as_its_kitti_twin(tmp_path):
    """evo / ORB-SLAM write TUM: poses matched to the ground truth's by timestamp."""
    gt = _trajectory(tmp_path, n=200)
    t_gt = np.arange(200) * 0.1036  # KITTI's times.txt ticks at about 10.36 Hz
    write_tum(tmp_path / "gt_tum.txt", gt, t_gt)
    frames = np.arange(10, 180)
    rng = np.random.default_rng(2)
    pred = gt[frames].copy()
    pred[:, :3, 3] += rng.normal(scale=0.05, size=(len(frames), 3))
    jitter = rng.uniform(-0.004, 0.004, size=len(frames))  # within evo's 0.01 s
    write_tum(tmp_path / "pred_tum.txt", pred, t_gt[frames] + jitter)
    write_kitti(tmp_path / "pred12.txt", pred)
    write_kitti(tmp_path / "gt_subset.txt", gt[frames])
    a = eval_pose(pred=tmp_path / "pred_tum.txt", gt=tmp_path / "gt_tum.txt")["sequences"]["pred_tum"]
    b = eval_pose(pred=tmp_path / "pred12.txt", gt=tmp_path / "gt_subset.txt")["sequences"]["pred12"]
    assert a.keys() == b.keys() and 0 < a["ate_5_mean"] < 0.2
    for key in a:  # the TUM file's 9 digits of quaternion against the KITTI file's 10 of matrix
        np.testing.assert_allclose(a[key], b[key], rtol=1e-5, atol=1e-5, err_msg=key)
    read_t, read_T = read_tum(tmp_path / "gt_tum.txt")
    np.testing.assert_allclose(read_T, gt, atol=1e-6)  # KITTI prints 7 digits; a quaternion is exactly orthonormal
    np.testing.assert_allclose(read_t, t_gt, atol=1e-6)


def test_tum_files_that_cannot_be_matched_say_why(tmp_path):
    gt = _trajectory(tmp_path, n=50)
    write_tum(tmp_path / "gt_tum.txt", gt)  # 10 Hz
    with pytest.raises(ArgumentError, match=r"pred_tum.txt is in TUM format but .*gt.txt in KITTI"):
        write_tum(tmp_path / "pred_tum.txt", gt)
        eval_pose(pred=tmp_path / "pred_tum.txt", gt=tmp_path / "gt.txt")
    with pytest.raises(ArgumentError, match=r"no pose of .* within 0.01 s of timestamp 0.050000 \(50 such\)"):
        write_tum(tmp_path / "late.txt", gt, np.arange(50) * 0.1 + 0.05)
        eval_pose(pred=tmp_path / "late.txt", gt=tmp_path / "gt_tum.txt")
    lines = (tmp_path / "gt_tum.txt").read_text().splitlines()
    (tmp_path / "norm.txt").write_text("\n".join(lines[:3] + [lines[3].rsplit(" ", 1)[0] + " 2.0"]) + "\n")
    with pytest.raises(DataError, match=r"norm.txt:4: quaternion norm .*: expected 1 within"):
        eval_pose(pred=tmp_path / "norm.txt", gt=tmp_path / "gt_tum.txt")
    (tmp_path / "back.txt").write_text("\n".join([lines[1], lines[0]]) + "\n")
    with pytest.raises(DataError, match=r"back.txt:2: timestamp 0.000000: expected above the line before's"):
        eval_pose(pred=tmp_path / "back.txt", gt=tmp_path / "gt_tum.txt")
