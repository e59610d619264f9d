"""The pictures of results: what the LiDAR error strip draws where."""

import cv2
import numpy as np

from sdjax.evaluation import lidar_error_strip


def test_lidar_error_strip_colours_each_point_by_its_error(tmp_path):
    H, W = 40, 120
    image = np.full((20, 60, 3), 0.5, np.float32)  # any size: resized to the ground truth's
    gt = np.zeros((H, W), np.float32)
    gt[10:30:4, 5:115:4] = 10.0  # sparse points, LiDAR-like
    pred = np.full((H, W), 10.0, np.float32)
    pred[:, W // 2:] = 20.0  # exact on the left, 100 % off on the right
    out = cv2.cvtColor(cv2.imread(str(lidar_error_strip(tmp_path / "s.png", [(image, pred, gt)]))), cv2.COLOR_BGR2RGB)
    assert out.shape == (H, 3 * W, 3)
    panel = out[:, 2 * W:].astype(int)
    left, right = panel[14, 9], panel[14, W - 11]  # on a point each
    assert left.sum() < 30  # inferno at 0: black
    assert right[0] > 200 and right[1] > 200  # at >= vmax: yellow
    dimmed = panel[2, 2]  # no point nearby: the dimmed image
    assert abs(dimmed.mean() - 0.5 * 0.5 * 255) < 3
    assert np.abs(out[:, :W].astype(int) - 127).max() <= 1  # the image panel, unchanged
