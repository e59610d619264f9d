"""Export to KITTI's layouts: files, calibration, LiDAR against the rendered depth, CLI."""

import functools
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from sdjax import sampling
from sdjax.data.kitti import KittiOdometry
from sdjax.data.synthetic import export as E
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.evaluation.pose import relative_poses
from tests.data.conftest import read_calib_independently

H, W = 128, 416


@functools.lru_cache(maxsize=None)
def _exported(tmp):
    drive = SyntheticDrive(21, 3, H, W, semantic_noise=0.0)
    folder = E.export_raw(drive, tmp, 1)
    seq = E.export_odometry(drive, tmp, 1)
    return drive, folder, seq


def test_raw_layout_and_calibration(tmp_path_factory):
    tmp = tmp_path_factory.getbasetemp() / "kitti_export"
    drive, folder, seq = _exported(tmp)
    for i in range(3):
        img = cv2.imread(str(folder / "image_02" / "data" / f"{i:010d}.png"))
        assert img.shape == (H, W, 3)
        np.testing.assert_allclose(img[..., ::-1] / 255.0, drive.frame(i)["rgb"], atol=0.5 / 255 + 1e-6)
        sem = cv2.imread(str(folder / "semantic_02" / "data" / f"{i:010d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(sem, drive.frame(i)["semantics"])
        assert (folder / "velodyne_points" / "data" / f"{i:010d}.bin").stat().st_size > 16 * 1000
    cam = read_calib_independently(tmp / E.DATE / "calib_cam_to_cam.txt")
    P2 = cam["P_rect_02"].reshape(3, 4)
    np.testing.assert_allclose(P2[:, :3], drive.K, rtol=1e-6)
    np.testing.assert_allclose(P2[0, 3], drive.K[0, 0] * E.CAM2_BASELINE, rtol=1e-6)
    np.testing.assert_allclose(cam["S_rect_02"], [W, H])
    velo = read_calib_independently(tmp / E.DATE / "calib_velo_to_cam.txt")
    assert set(velo) >= {"R", "T"}
    odo = read_calib_independently(seq / "calib.txt")
    np.testing.assert_allclose(odo["P2"], cam["P_rect_02"])
    poses = np.loadtxt(tmp / "poses" / "01.txt")
    assert poses.shape == (3, 12)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3].ravel(), atol=1e-6)
    assert len(list((seq / "image_2").glob("*.png"))) == 3



def test_odometry_poses_are_camera_0_and_the_trajectory_is_the_rendered_camera_2(tmp_path_factory):
    # The renderer's camera is camera 2; the pose file holds camera 0, as KITTI's do. Read
    # back as camera 2's trajectory, the motion is the rendered camera's, pair by pair.
    tmp = tmp_path_factory.getbasetemp() / "kitti_export"
    drive, _, _ = _exported(tmp)
    odo = KittiOdometry(tmp)
    rendered = relative_poses(drive.world.T_w_c[:3].astype(np.float64))
    np.testing.assert_allclose(relative_poses(odo.trajectory("1", "l")), rendered, atol=1e-5)
    # Camera 0's own motion differs wherever the car turns (the 6 cm lever arm).
    T_c0 = odo.poses("1")
    assert np.abs(relative_poses(T_c0)[:, :3, 3] - rendered[:, :3, 3]).max() > 1e-5
    np.testing.assert_allclose(odo.calibration("1", "l").T_cam_cam0[:3, 3], [E.CAM2_BASELINE, 0, 0], atol=1e-9)

def test_lidar_points_land_on_pixels_of_the_same_depth(tmp_path_factory):
    tmp = tmp_path_factory.getbasetemp() / "kitti_export"
    drive, folder, _ = _exported(tmp)
    cam = read_calib_independently(tmp / E.DATE / "calib_cam_to_cam.txt")
    velo = read_calib_independently(tmp / E.DATE / "calib_velo_to_cam.txt")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = velo["R"].reshape(3, 3), velo["T"]
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    P = cam["P_rect_02"].reshape(3, 4) @ R_rect @ T  # monodepth2's velo -> image 2
    points = np.fromfile(folder / "velodyne_points" / "data" / "0000000001.bin", np.float32).reshape(-1, 4)
    assert points[:, 0].max() > 20 and points[:, 0].min() < -20  # a 360-degree scan
    hom = np.concatenate([points[:, :3], np.ones((len(points), 1))], 1).astype(np.float64)
    proj = hom @ P.T
    z = proj[:, 2]
    front = z > 0.5
    uv = proj[front, :2] / z[front, None]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    uv, z = uv[inside], z[front][inside]
    assert len(z) > 1000
    depth = drive.frame(1)["depth"]
    rendered, _ = sampling.bilinear(depth[..., None], uv.astype(np.float32))
    rel = np.abs(np.asarray(rendered[:, 0]) - z) / z
    # At depth edges the interpolation mixes two surfaces; elsewhere (the four pixels
    # around the point within 5% of each other) every point agrees within 1%.
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
    corners = np.stack([depth[v0, u0], depth[v0, u1], depth[v1, u0], depth[v1, u1]])
    smooth = (corners.min(0) > 0) & (corners.max(0) < 1.05 * corners.min(0))
    assert smooth.mean() > 0.9
    assert np.mean(rel[smooth] < 0.01) > 0.98  # the rest: poles thinner than a pixel
    assert np.median(rel) < 1e-3


def test_split_files_point_at_exported_frames(tmp_path):
    files = E.write_splits(tmp_path, [1, 2, 3], length=5)
    train = (tmp_path / "splits" / "synthetic" / "train_files.txt").read_text().split("\n")
    assert train[0] == f"{E.DATE}/{E.drive_name(1)} 1 l" and len([x for x in train if x]) == 3
    test = (tmp_path / "splits" / "synthetic" / "test_files.txt").read_text().split()
    assert re.fullmatch(r"\d{10}", test[1])
    assert "synthetic_odom/test_files_03.txt" in files


def test_cli_export_with_progress(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "sdjax", "synth", "export", "--out", str(tmp_path), "--drives", "2", "--frames", "3",
         "--height", "32", "--width", "96", "--seed", "4", "--no-lidar"],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "synth export" in out.stderr and "100%" in out.stderr  # the progress bar
    assert len(list(tmp_path.glob(f"{E.DATE}/*_sync/image_02/data/*.png"))) == 6
    assert (tmp_path / "poses" / "02.txt").exists()


@pytest.mark.parametrize("args,match", [
    (["--frames", "2"], "at least 3 frames"),
    (["--frames", "x"], "--frames"),
    (["--trajectory", "kitti:99"], "kitti:99"),
])
def test_cli_bad_arguments(tmp_path, args, match, sdjax_cli):
    code, _, err = sdjax_cli("synth", "export", "--out", tmp_path, *args)
    assert code != 0 and match in err
