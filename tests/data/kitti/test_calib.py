"""Calibration files: the exported synthetic rig read back, and bad files."""

import numpy as np
import pytest

from sdjax.data.kitti import DataError, KittiOdometry, KittiRaw, read_calib_file, read_split
from sdjax.data.trajectory import read_poses
from sdjax.data.synthetic.export import T_CAM_VELO, R_CAM_VELO, rig
from sdjax.data.synthetic.renderer import kitti_intrinsics
from tests.data.conftest import H, W


def test_raw_calibration_is_the_exported_rig(kitti_export):
    root, _ = kitti_export
    raw = KittiRaw(root)
    line = read_split(root / "splits" / "synthetic", "test")[0]
    K = np.asarray(kitti_intrinsics(H, W), np.float64)
    expected = rig(K)
    for side, cam in (("l", "02"), ("r", "03")):
        c = raw.calibration(line.folder, side)
        np.testing.assert_allclose(c.K, K, rtol=1e-9)
        np.testing.assert_allclose(c.P_rect, expected["P_rect"][cam], rtol=1e-7, atol=1e-9)
        assert c.image_size == (H, W)
    np.testing.assert_allclose(c.T_cam0_velo[:3, :3], R_CAM_VELO)
    np.testing.assert_allclose(c.T_cam0_velo[:3, 3], T_CAM_VELO)


def test_odometry_calibration_and_poses(kitti_export):
    root, _ = kitti_export
    odo = KittiOdometry(root)
    c = odo.calibration("1", "l")
    np.testing.assert_allclose(c.K, np.asarray(kitti_intrinsics(H, W)), rtol=1e-6)
    poses = odo.poses("1")
    assert poses.shape == (7, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-6)


def test_missing_calibration_file(kitti_copy):
    raw = KittiRaw(kitti_copy)
    line = read_split(kitti_copy / "splits" / "synthetic", "test")[0]
    (kitti_copy / line.folder.split("/")[0] / "calib_velo_to_cam.txt").unlink()
    with pytest.raises(DataError, match=r"calib_velo_to_cam.txt: calibration file not found"):
        raw.calibration(line.folder, "l")


@pytest.mark.parametrize("text, problem", [
    ("P_rect_02: 1 2 3\n", r"`P_rect_02`: expected 12 numbers, got 3"),
    ("calib_time: 01-Jan-2000\nP_rect_02 1 2 3\n", r":2: expected 'key: numbers'"),
    ("S_rect_02: 1 2\nP_rect_02: 1 2 3 4 5 6 7 8 9 10 11 x\n", r":2: `P_rect_02`: expected numbers"),
    ("P_rect_02: 1 2 3 4 5 6 7 8 9 10 11 12\n", r"missing `R_rect_00`"),
])
def test_malformed_calibration(tmp_path, text, problem):
    day = tmp_path / "2000_01_01"
    day.mkdir()
    (day / "calib_cam_to_cam.txt").write_text(text)
    (day / "2000_01_01_drive_0001_sync").mkdir()
    with pytest.raises(DataError, match=problem) as e:
        KittiRaw(tmp_path).calibration("2000_01_01/2000_01_01_drive_0001_sync", "l")
    assert "calib_cam_to_cam.txt" in str(e.value)


def test_read_calib_file_skips_dates(tmp_path):
    path = tmp_path / "c.txt"
    path.write_text("calib_time: 09-Jan-2012 13:57:47\nR: 1 0 0 0 1 0 0 0 1\n")
    assert list(read_calib_file(path)) == ["R"]


def test_malformed_poses(tmp_path):
    path = tmp_path / "09.txt"
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"09.txt:2: expected 12 numbers \(a 3x4 matrix\), got 11"):
        read_poses(path)
