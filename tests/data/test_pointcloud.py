"""sdjax.data.pointcloud: a depth map's PLY reprojects onto its own pixels (OpenCV's
projection as the reference) and gives the depth map back."""

import cv2
import numpy as np
import pytest

from sdjax.data.pointcloud import default_intrinsics, point_cloud, read_ply, write_ply
from sdjax.errors import ArgumentError

H, W = 12, 20


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 80.0, (H, W)).astype(np.float32)
    image = rng.random((H, W, 3)).astype(np.float32)
    K = np.array([[31.0, 0, 9.2], [0, 29.0, 5.7], [0, 0, 1]])
    return depth, image, K


def test_the_ply_reprojects_onto_its_pixels_with_the_depth_map(tmp_path):
    depth, image, K = _scene()
    points, colours = point_cloud(depth, image, K)
    path = write_ply(tmp_path / "f.ply", points, colours, comments=["depth scale: metric", "intrinsics: given"])
    p, c, comments = read_ply(path)
    assert comments == ["depth scale: metric", "intrinsics: given"]
    assert p.dtype == np.float32 and c.dtype == np.uint8 and p.shape == (H * W, 3)
    uv, _ = cv2.projectPoints(p.astype(np.float64), np.zeros(3), np.zeros(3), K, None)
    grid = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)  # (u, v), row-major
    np.testing.assert_allclose(uv.reshape(-1, 2), grid, atol=1e-3)
    np.testing.assert_allclose(p[:, 2].reshape(H, W), depth, rtol=1e-6)
    np.testing.assert_array_equal(c.reshape(H, W, 3), (image * 255).round().astype(np.uint8))


def test_pixels_without_a_depth_are_left_out():
    depth, image, K = _scene(1)
    depth[0, :5] = 0.0
    depth[3, 3] = np.nan
    points, colours = point_cloud(depth, image, K)
    assert len(points) == len(colours) == H * W - 6 and np.all(np.isfinite(points)) and np.all(points[:, 2] > 0)


def test_the_default_intrinsics_are_kittis_field_of_view_at_the_image_centre():
    K = default_intrinsics(375, 1242)
    np.testing.assert_allclose(K, [[720.36, 0, 620.5], [0, 720.36, 187.0], [0, 0, 1]])
    # KITTI's own camera 2 (sequence 00's P2: fx 718.856): the same field of view within 0.3 %.
    assert abs(K[0, 0] / 718.856 - 1) < 0.003


@pytest.mark.parametrize("call, message", [
    (lambda d, i, K: point_cloud(d, i[:, :-1], K), "image=image: expected [H, W, 3] matching depth [12, 20]"),
    (lambda d, i, K: point_cloud(d, i, -K), "K=[["),
    (lambda d, i, K: write_ply("x.ply", np.zeros((4, 3)), np.zeros((3, 3))), "points=points: expected [N, 3] points"),
])
def test_bad_arguments_are_named(call, message):
    with pytest.raises(ArgumentError, match=message.replace("[", r"\[")):
        call(*_scene())
