"""Pinhole camera kernels: round trips, OpenCV golden tests, gradients."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads

from sdjax import geometry as G
from tests import strategies as S

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

H, W = 12, 16
depths = st.lists(st.floats(0.05, 100.0), min_size=H * W, max_size=H * W).map(
    lambda d: np.asarray(d).reshape(H, W)
)


def test_pixel_grid_is_column_row_with_integer_centres():
    g = np.asarray(G.pixel_grid(3, 4))
    assert g.shape == (3, 4, 2) and g.dtype == np.float32
    np.testing.assert_array_equal(g[2, 1], [1, 2])
    np.testing.assert_array_equal(g[..., 0], np.tile(np.arange(4), (3, 1)))
    np.testing.assert_array_equal(g[..., 1], np.tile(np.arange(3)[:, None], (1, 4)))
    assert G.pixel_grid(2, 2, dtype=jnp.float64).dtype == jnp.float64


@given(depths, S.intrinsics(H, W))
def test_project_of_backproject_returns_pixels_and_depth(depth, K):
    points = G.backproject(depth, K)
    np.testing.assert_allclose(points[..., 2], depth, rtol=1e-12)
    uv, z = G.project(points, K)
    np.testing.assert_allclose(uv, G.pixel_grid(H, W, dtype=jnp.float64), atol=1e-9)
    np.testing.assert_allclose(z, depth, rtol=1e-12)


@given(S.intrinsics(H, W), st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(0.1, 80)), min_size=1, max_size=20))
def test_project_matches_opencv(K, pts):
    pts = np.asarray(pts, np.float64)
    uv_cv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, None)
    uv, z = G.project(pts, K)
    np.testing.assert_allclose(uv, uv_cv[:, 0], rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(z, pts[:, 2])


@given(S.intrinsics(H, W), st.lists(st.tuples(st.floats(-5, 20), st.floats(-5, 15), st.floats(0.1, 80)), min_size=1, max_size=20))
def test_unproject_inverts_project_at_subpixel_coordinates(K, pts):
    pts = np.asarray(pts)
    uv, z = G.project(pts, K)
    np.testing.assert_allclose(G.unproject(uv, z, K), pts, rtol=1e-10, atol=1e-10)


def test_backproject_with_skew_uses_full_inverse():
    K = np.array([[100.0, 3.0, 8.0], [0.0, 90.0, 6.0], [0.0, 0.0, 1.0]])
    depth = np.linspace(1, 5, H * W).reshape(H, W)
    points = np.asarray(G.backproject(depth, K))
    reproj = points @ K.T
    np.testing.assert_allclose(reproj[..., :2] / reproj[..., 2:], G.pixel_grid(H, W, dtype=jnp.float64), atol=1e-10)


def test_project_is_finite_behind_and_at_the_camera():
    K = np.array([[50.0, 0, 8], [0, 50.0, 6], [0, 0, 1]])
    pts = np.array([[1.0, 2.0, -3.0], [0.5, -0.5, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1e-9]])
    uv, z = G.project(pts, K)
    assert np.all(np.isfinite(uv))
    np.testing.assert_array_equal(z, pts[:, 2])
    g = jax.grad(lambda p: jnp.sum(G.project(p, K)[0]))(pts)
    assert np.all(np.isfinite(g))


@pytest.mark.parametrize("sx,sy", [(0.5, 0.5), (0.25, 0.5), (2.0, 3.0), (416 / 1242, 128 / 375)])
def test_scale_intrinsics_maps_image_edges_to_edges(sx, sy):
    K = np.array([[700.0, 0, 600.0], [0, 710.0, 180.0], [0, 0, 1]])
    Ks = np.asarray(G.scale_intrinsics(K, sx, sy))
    # A ray through the old image's left/top edge (u = -0.5) goes through the new one's.
    for u, v in [(-0.5, -0.5), (1242 - 0.5, 375 - 0.5), (100.0, 50.0)]:
        ray = np.linalg.inv(K) @ [u, v, 1.0]
        p = Ks @ ray
        np.testing.assert_allclose(p[:2] / p[2], [sx * (u + 0.5) - 0.5, sy * (v + 0.5) - 0.5], atol=1e-9)
    np.testing.assert_allclose([Ks[0, 0], Ks[1, 1]], [sx * 700, sy * 710])


def test_scale_intrinsics_agrees_with_opencv_resize():
    # A horizontal ramp holding each pixel's own column: after cv2.resize, pixel u' holds
    # the old column it was sampled from, which scale_intrinsics must predict.
    h0, w0, h1, w1 = 30, 90, 20, 40
    ramp_u = np.tile(np.arange(w0, dtype=np.float32), (h0, 1))
    ramp_v = np.tile(np.arange(h0, dtype=np.float32)[:, None], (1, w0))
    sx, sy = w1 / w0, h1 / h0
    Ks = np.asarray(G.scale_intrinsics(np.eye(3), sx, sy))
    # With K = I, pixel coordinates are the ray's x/y, so new pixel u' <- old u = (u' - cx') / fx'.
    u_old = (np.arange(w1) - Ks[0, 2]) / Ks[0, 0]
    v_old = (np.arange(h1) - Ks[1, 2]) / Ks[1, 1]
    got_u = cv2.resize(ramp_u, (w1, h1), interpolation=cv2.INTER_LINEAR)
    got_v = cv2.resize(ramp_v, (w1, h1), interpolation=cv2.INTER_LINEAR)
    # Away from the clamped border the linear ramp is reproduced exactly.
    np.testing.assert_allclose(got_u[5, 2:-2], u_old[2:-2], atol=1e-4)
    np.testing.assert_allclose(got_v[2:-2, 5], v_old[2:-2], atol=1e-4)


def test_scale_intrinsics_under_jit_with_traced_factor():
    K = np.array([[700.0, 0, 600.0], [0, 710.0, 180.0], [0, 0, 1]])
    f = jax.jit(lambda k, s: G.scale_intrinsics(k, s, s))
    np.testing.assert_allclose(f(K, 0.5), G.scale_intrinsics(K, 0.5, 0.5))


def test_intrinsics_matrix():
    K = np.asarray(G.intrinsics(1.0, 2.0, 3.0, 4.0))
    np.testing.assert_array_equal(K, [[1, 0, 3], [0, 2, 4], [0, 0, 1]])


def test_backproject_gradients():
    rng = np.random.default_rng(0)
    depth = rng.uniform(1, 10, size=(3, 4))
    K = np.array([[30.0, 0.5, 2.0], [0, 28.0, 1.5], [0, 0, 1]])
    check_grads(G.backproject, (depth, K), order=2, modes=("fwd", "rev"))


def test_project_gradients():
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.normal(size=(5, 2)), rng.uniform(1, 5, size=(5, 1))], axis=1)
    K = np.array([[30.0, 0.0, 2.0], [0, 28.0, 1.5], [0, 0, 1]])
    check_grads(lambda p, k: G.project(p, k)[0], (pts, K), order=2, modes=("fwd", "rev"))


def test_float32_stays_float32():
    depth = np.ones((2, 3), np.float32)
    K = np.eye(3, dtype=np.float32)
    pts = G.backproject(depth, K)
    uv, z = G.project(pts, K)
    assert pts.dtype == uv.dtype == z.dtype == jnp.float32
    assert G.scale_intrinsics(K, 0.5, 0.5).dtype == jnp.float32
