"""LiDAR ground truth: against the rendered depth, monodepth2's conventions, export-gt."""

import numpy as np
import pytest

from sdjax.data.kitti import (Calibration, DataError, KittiRaw, export_gt_depths, generate_depth_map,
                              load_velodyne_points, read_split)
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.data.synthetic.export import T_CAM_VELO
from tests.data.conftest import FRAMES, H, W


def _test_frame(root):
    raw = KittiRaw(root)
    line = read_split(root / "splits" / "synthetic", "test")[0]
    calib = raw.calibration(line.folder, "l")
    points = load_velodyne_points(raw.velodyne_path(line.folder, line.frame))
    # The exporter's last drive (id 3) has seed 5 + 2; its frames render the same again.
    rendered = SyntheticDrive(7, FRAMES, H, W).frame(line.frame)["depth"].astype(np.float64)
    return calib, points, rendered


def _local_range(depth):
    """Relative spread of the depth over each pixel's 3x3 neighbourhood."""
    pad = np.pad(depth, 1, mode="edge")
    nb = np.stack([pad[1 + dy : 1 + dy + depth.shape[0], 1 + dx : 1 + dx + depth.shape[1]]
                   for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    return (nb.max(0) - nb.min(0)) / np.maximum(depth, 1e-6)


def test_ground_truth_matches_rendered_depth(kitti_export):
    calib, points, rendered = _test_frame(kitti_export[0])
    gt = generate_depth_map(calib, points, depth="camera_z", pixel="centre")
    hit = (gt > 0) & (rendered > 0)
    assert hit.sum() > 2000
    rel = np.abs(gt - rendered) / np.maximum(rendered, 1e-6)
    spread = _local_range(rendered)
    # A LiDAR point lies within half a pixel of the centre it is rounded to: where the
    # surface is smooth the depths agree within 1 %.
    smooth = hit & (spread < 0.02)
    assert smooth.sum() > 300 and np.all(rel[smooth] < 0.01)
    # Elsewhere within 1 % plus half the local spread, but for the few points the LiDAR
    # sees and the camera (6 cm left, 27 cm ahead) does not.
    assert np.mean(rel[hit] <= 0.01 + 0.5 * spread[hit]) > 0.97


def test_monodepth2_conventions(kitti_export):
    calib, points, rendered = _test_frame(kitti_export[0])
    centre = generate_depth_map(calib, points, depth="camera_z", pixel="centre")
    kitti = generate_depth_map(calib, points)  # lidar_x, round(u) - 1
    # Pixel (r, c) of monodepth2's map is pixel (r + 1, c + 1) of the centred one...
    hit = kitti[:-1, :-1] > 0
    np.testing.assert_array_equal(hit, centre[1:, 1:] > 0)
    # ...and holds the LiDAR's forward distance: the camera's z plus the LiDAR's 27 cm
    # offset behind it (the rig has no rotation between the LiDAR's x and the camera's z).
    np.testing.assert_allclose(kitti[:-1, :-1][hit], centre[1:, 1:][hit] - T_CAM_VELO[2], rtol=1e-5)


def _small_calib():
    K = np.array([[10.0, 0, 4.2], [0, 10.0, 2.2], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]  # LiDAR axes (x fwd, y left, z up) -> camera
    return Calibration(camera=2, K=K, P_rect=np.concatenate([K, np.zeros((3, 1))], 1), R_rect_00=np.eye(4),
                       T_cam0_velo=T, image_size=(6, 10))


def test_duplicates_keep_the_nearest_and_points_behind_are_dropped():
    # Three points on the optical axis (pixel (2.2, 4.2) -> row 2, column 4), one behind
    # the LiDAR, one at camera (0.8, -0.4, 4): u = 4.2 + 2 = 6.2, v = 2.2 - 1 = 1.2.
    points = np.array([[5.0, 0, 0, 1], [3.0, 0, 0, 1], [8.0, 0, 0, 1], [-4.0, 0, 0, 1], [4.0, -0.8, 0.4, 1]])
    centre = generate_depth_map(_small_calib(), points, depth="camera_z", pixel="centre")
    expected = np.zeros((6, 10), np.float32)
    expected[2, 4], expected[1, 6] = 3.0, 4.0
    np.testing.assert_array_equal(centre, expected)
    kitti = generate_depth_map(_small_calib(), points)
    np.testing.assert_array_equal(kitti, np.roll(expected, (-1, -1), axis=(0, 1)))


def test_bad_velodyne_file(tmp_path):
    path = tmp_path / "0000000000.bin"
    np.zeros(7, np.float32).tofile(path)
    with pytest.raises(DataError, match=r"0000000000.bin: expected float32 quadruples .* got 7 floats"):
        load_velodyne_points(path)
    path.write_bytes(b"")
    with pytest.raises(DataError, match=r"0000000000.bin: empty velodyne scan"):
        load_velodyne_points(path)


def test_export_gt_cli_writes_one_map_per_test_frame_in_order(kitti_export, tmp_path, sdjax_cli):
    root, _ = kitti_export
    split = root / "splits" / "synthetic" / "test_files.txt"
    out = tmp_path / "gt_depths.npz"
    code, stdout, err = sdjax_cli("kitti", "export-gt", "--root", root, "--split", split, "--out", out.with_suffix(""))
    assert code == 0, err
    assert f"to {out}" in stdout  # the name numpy really writes, .npz appended
    saved = np.load(out, allow_pickle=True)
    lines = read_split(split)
    assert saved["data"].shape == (len(lines), H, W)
    assert saved["files"].tolist() == [f"{l.folder} {l.frame} l" for l in lines]
    raw = KittiRaw(root)
    for l, gt in zip(lines, saved["data"]):
        expected = generate_depth_map(raw.calibration(l.folder, "l"),
                                      load_velodyne_points(raw.velodyne_path(l.folder, l.frame)))
        np.testing.assert_array_equal(gt, expected)
    assert len({gt.tobytes() for gt in saved["data"]}) == len(lines)  # different frames, different maps


def test_export_gt_missing_scan(kitti_copy, tmp_path):
    lines = read_split(kitti_copy / "splits" / "synthetic", "test")
    raw = KittiRaw(kitti_copy)
    raw.velodyne_path(lines[1].folder, lines[1].frame).unlink()
    with pytest.raises(DataError, match=rf"{lines[1].frame:010d}.bin: velodyne scan of split line .*test_files.txt:2"):
        export_gt_depths(raw, lines, tmp_path / "gt.npz", show_progress=False)
