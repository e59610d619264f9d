"""reproject (the paper's Eq. 1): identity, analytic homography of a plane, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from jax.test_util import check_grads

from sdjax import geometry as G
from sdjax import sampling
from tests import strategies as S

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

H, W = 10, 14


@given(st.floats(0.1, 100.0), S.intrinsics(H, W))
def test_identity_pose_returns_pixel_grid(d, K):
    depth = np.full((H, W), d) * np.linspace(1, 2, W)
    uv, points, valid = G.reproject(depth, np.eye(4), K)
    np.testing.assert_allclose(uv, G.pixel_grid(H, W, dtype=jnp.float64), atol=1e-9)
    np.testing.assert_allclose(points, G.backproject(depth, K), rtol=1e-12)
    assert np.all(valid)


@st.composite
def planes(draw):
    """A plane n . X = d in the target frame, tilted at most 60 degrees off the optical axis."""
    n = S._unit(np.array([draw(st.floats(-1, 1)), draw(st.floats(-1, 1)), 0.0]) * draw(st.floats(0, 1.7)) + [0, 0, 1.0])
    return n, draw(st.floats(2.0, 50.0))


@given(planes(), S.intrinsics(H, W), S.rotvecs(max_angle=0.3), st.tuples(*[st.floats(-1, 1)] * 3))
def test_plane_matches_analytic_homography(plane, K, w, t):
    n, d = plane
    rays = np.asarray(G.pixel_grid(H, W, dtype=jnp.float64))
    rays = np.concatenate([rays, np.ones((H, W, 1))], -1) @ np.linalg.inv(K).T
    n_dot_r = rays @ n
    assume(np.all(n_dot_r > 1e-3))
    depth = d / n_dot_r  # z of the ray r (r_z = 1) meeting the plane
    T_src_tgt = np.asarray(G.pose_vec_to_mat(np.concatenate([np.asarray(t), w])))
    R, tr = T_src_tgt[:3, :3], T_src_tgt[:3, 3]
    Hmg = K @ (R + np.outer(tr, n) / d) @ np.linalg.inv(K)
    pix = np.concatenate([np.asarray(G.pixel_grid(H, W, dtype=jnp.float64)), np.ones((H, W, 1))], -1)
    q = pix @ Hmg.T
    uv, points, valid = G.reproject(depth, T_src_tgt, K)
    front = q[..., 2] > 1e-2 * depth
    np.testing.assert_array_equal(np.asarray(valid)[front], True)
    np.testing.assert_allclose(np.asarray(uv)[front], (q[..., :2] / q[..., 2:])[front], rtol=1e-8, atol=1e-6)
    # The source point is the target point moved into the source frame.
    np.testing.assert_allclose(points, G.transform_points(T_src_tgt, G.backproject(depth, K)), atol=1e-12)


def test_points_behind_source_camera_are_invalid_and_finite():
    K = np.array([[20.0, 0, 7], [0, 20.0, 5], [0, 0, 1]])
    depth = np.full((H, W), 3.0)
    T_src_tgt = np.asarray(G.pose_vec_to_mat(np.array([0, 0, -5.0, 0, 0, 0])))  # source 5 m ahead
    uv, points, valid = G.reproject(depth, T_src_tgt, K)
    assert not np.any(valid)
    assert np.all(np.isfinite(uv))
    np.testing.assert_allclose(points[..., 2], -2.0)


def _K():
    return np.array([[18.0, 0.0, 6.5], [0.0, 17.0, 4.5], [0.0, 0.0, 1.0]])


def test_reproject_gradients_wrt_depth_and_pose():
    rng = np.random.default_rng(0)
    depth = rng.uniform(2, 6, size=(4, 5))
    xi = np.array([0.1, -0.05, 0.3, 0.02, -0.03, 0.01])
    K = _K()

    def f(depth, xi):
        uv, points, _ = G.reproject(depth, G.se3_exp(xi), K)
        return uv, points

    check_grads(f, (depth, xi), order=2, modes=("fwd", "rev"))
    check_grads(lambda T: G.reproject(depth, T, K)[0], (np.asarray(G.se3_exp(xi)),), order=2, modes=("fwd", "rev"))


def _photometric(depth, pose, image, K):
    uv, _, valid = G.reproject(depth, G.pose_vec_to_mat(pose), K)
    warped, inb = sampling.bilinear(image, uv)
    mask = (valid & inb)[..., None]
    # The unmasked term sends gradient through every sample, valid or not.
    return jnp.sum(jnp.where(mask, jnp.abs(warped - image), 0.0)) + 1e-3 * jnp.sum(warped)


@pytest.mark.parametrize(
    "case,depth_value,pose",
    [
        ("zero rotation and motion", 3.0, [0, 0, 0, 0, 0, 0]),
        ("very small depth", 1e-6, [0.1, 0, 0.2, 0, 0.01, 0]),
        ("behind the source camera", 2.0, [0, 0, -5.0, 0.0, 0.0, 0.0]),
        ("outside the image", 3.0, [40.0, 0, 0, 0, 0.5, 0]),
    ],
)
def test_training_gradients_are_finite_at_edge_cases(case, depth_value, pose, dtype=np.float32):
    rng = np.random.default_rng(2)
    image = rng.uniform(size=(10, 14, 3)).astype(dtype)
    depth = np.full((10, 14), depth_value, dtype)
    K = _K().astype(dtype)
    gd, gp = jax.grad(_photometric, argnums=(0, 1))(depth, np.asarray(pose, dtype), image, K)
    assert np.all(np.isfinite(gd)), case
    assert np.all(np.isfinite(gp)), case
