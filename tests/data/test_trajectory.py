"""Trajectory files: KITTI and TUM written and read back; the quaternions against OpenCV's
rotation vectors. (Every reader's refusals: tests/jobs/test_pose_formats.py.)"""

import cv2
import numpy as np
import pytest

from sdjax.data.synthetic.world import load_kitti_poses
from sdjax.data.trajectory import read_poses, read_trajectory, read_tum, trajectory_format, write_kitti, write_tum

GT09 = load_kitti_poses("09")  # the real KITTI ground truth (package data, CC BY-NC-SA 3.0)


def test_kitti_and_tum_files_round_trip(tmp_path):
    T = GT09[:20]
    np.testing.assert_allclose(read_poses(write_kitti(tmp_path / "a.txt", T)), T, atol=1e-8)
    rows = np.loadtxt(write_tum(tmp_path / "a_tum.txt", T))
    assert rows.shape == (20, 8)
    np.testing.assert_allclose(rows[:, 0], np.arange(20) * 0.1)
    np.testing.assert_allclose(rows[:, 1:4], T[:, :3, 3], atol=1e-6)
    for (qx, qy, qz, qw), R in zip(rows[:, 4:], T[:, :3, :3]):
        axis_angle = cv2.Rodrigues(R)[0].ravel()
        half = np.linalg.norm(axis_angle) / 2
        np.testing.assert_allclose([qx, qy, qz], np.sin(half) * axis_angle / max(2 * half, 1e-12), atol=1e-6)
        assert qw == pytest.approx(np.cos(half), abs=1e-6)
    times, T_tum = read_tum(tmp_path / "a_tum.txt")
    np.testing.assert_allclose(T_tum, T, atol=1e-6)
    assert trajectory_format(tmp_path / "a_tum.txt") == "tum" and trajectory_format(tmp_path / "a.txt") == "kitti"


def test_thirteen_columns_carry_the_frame_index(tmp_path):
    T = GT09[:6]
    lines = [f"{3 * i} " + " ".join(f"{v:.9e}" for v in x[:3].ravel()) for i, x in enumerate(T)]
    (tmp_path / "odom_eval.txt").write_text("\n".join(lines) + "\n")
    frames, got = read_trajectory(tmp_path / "odom_eval.txt")
    np.testing.assert_array_equal(frames, np.arange(6) * 3)
    np.testing.assert_allclose(got, T, atol=1e-8)
