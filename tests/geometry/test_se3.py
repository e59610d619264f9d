"""SE(3)/SO(3): properties in float64, golden tests against OpenCV and a numpy expm."""

import math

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


@given(S.rigid_transforms())
def test_exp_of_log_is_identity_on_transforms(T):
    np.testing.assert_allclose(G.se3_exp(G.se3_log(T)), T, atol=1e-9)


@given(S.twists())
def test_log_of_exp_is_identity_in_principal_range(xi):
    np.testing.assert_allclose(G.se3_log(G.se3_exp(xi)), xi, atol=1e-8)


@given(S.rigid_transforms())
def test_inverse_composes_to_identity(T):
    np.testing.assert_allclose(T @ np.asarray(G.se3_inverse(T)), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(G.compose(G.se3_inverse(T), T), np.eye(4), atol=1e-12)


@given(S.twists())
def test_se3_exp_matches_matrix_exponential(xi):
    np.testing.assert_allclose(G.se3_exp(xi), S.expm(S.twist_matrix(xi)), atol=1e-9)


@given(S.rotvecs())
def test_so3_exp_matches_opencv_rodrigues(w):
    R_cv, _ = cv2.Rodrigues(w.reshape(3, 1))
    np.testing.assert_allclose(G.so3_exp(w), R_cv, atol=1e-9)


@given(S.rigid_transforms())
def test_so3_log_matches_opencv_rodrigues(T):
    w_cv, _ = cv2.Rodrigues(T[:3, :3])
    w = np.asarray(G.so3_log(T[:3, :3]))
    assert np.linalg.norm(w) <= math.pi + 1e-9
    # At pi the axis sign is arbitrary; below 1e-5 rad OpenCV rounds the rotation to zero.
    if 1e-5 < np.linalg.norm(w) < math.pi - 1e-3:
        np.testing.assert_allclose(w, w_cv[:, 0], atol=1e-7)


def test_log_at_half_turn_is_a_valid_axis_angle():
    for axis in np.eye(3):
        R = S.quat_to_matrix(np.concatenate([[0.0], axis]))
        w = np.asarray(G.so3_log(R))
        np.testing.assert_allclose(np.linalg.norm(w), math.pi, atol=1e-12)
        np.testing.assert_allclose(G.so3_exp(w), R, atol=1e-12)


@given(S.rigid_transforms(), S.rigid_transforms(), st.tuples(*[st.floats(-5, 5)] * 3))
def test_compose_chains_frames(T_a_b, T_b_c, p):
    p_c = np.asarray(p)
    T_a_c = G.compose(T_a_b, T_b_c)
    direct = G.transform_points(T_a_c, p_c)
    stepwise = G.transform_points(T_a_b, G.transform_points(T_b_c, p_c))
    np.testing.assert_allclose(direct, stepwise, atol=1e-10)
    np.testing.assert_allclose(direct, (T_a_b @ T_b_c @ np.append(p_c, 1.0))[:3], atol=1e-10)


def test_compose_of_three():
    Ts = [np.asarray(G.se3_exp(np.array(x, float))) for x in ([1, 0, 0, 0, 0.1, 0], [0, 2, 0, 0.2, 0, 0], [0, 0, 3, 0, 0, 0.3])]
    np.testing.assert_allclose(G.compose(*Ts), Ts[0] @ Ts[1] @ Ts[2], atol=1e-12)


@given(S.translations, S.rotvecs())
def test_pose_vector_keeps_translation_and_round_trips(t, w):
    pose = np.concatenate([t, w])
    T = np.asarray(G.pose_vec_to_mat(pose))
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], cv2.Rodrigues(w.reshape(3, 1))[0], atol=1e-9)
    np.testing.assert_allclose(G.mat_to_pose_vec(T), pose, atol=1e-8)


def test_float32_round_trip_and_dtype():
    rng = np.random.default_rng(0)
    for scale in (0.0, 1e-7, 1e-3, 0.5, 2.5):
        xi = np.concatenate([rng.normal(size=3), scale * S._unit(rng.normal(size=3))]).astype(np.float32)
        T = G.se3_exp(xi)
        assert T.dtype == jnp.float32
        np.testing.assert_allclose(G.se3_log(T), xi, atol=5e-5)
        np.testing.assert_allclose(G.se3_exp(xi.astype(np.float64)), T, atol=1e-5)


def test_broadcasts_over_leading_axes():
    rng = np.random.default_rng(1)
    xi = rng.normal(size=(2, 3, 6)) * 0.5
    T = G.se3_exp(xi)
    assert T.shape == (2, 3, 4, 4)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(T[i, j], G.se3_exp(xi[i, j]), atol=1e-14)
    np.testing.assert_allclose(G.se3_log(T), xi, atol=1e-10)
    np.testing.assert_allclose(G.se3_inverse(T)[1, 2], G.se3_inverse(T[1, 2]), atol=1e-14)


@pytest.mark.parametrize(
    "xi",
    [
        [0.3, -0.2, 1.1, 0.4, -0.7, 0.2],  # a generic twist
        [0.3, -0.2, 1.1, 0.0, 0.0, 0.0],  # exactly zero rotation: the Taylor branch
        [0.1, 0.2, 0.3, 1e-3, -2e-3, 5e-4],  # tiny rotation
    ],
)
def test_se3_exp_gradients(xi):
    check_grads(G.se3_exp, (np.array(xi),), order=2, modes=("fwd", "rev"))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, math.pi - 1e-4])
def test_gradients_finite_at_special_angles(angle):
    xi = np.array([0.1, -0.3, 0.2, angle, 0.0, 0.0])
    g_exp = jax.jacfwd(G.se3_exp)(xi)
    g_log = jax.jacrev(G.se3_log)(np.asarray(G.se3_exp(xi)))
    g_roundtrip = jax.grad(lambda x: jnp.sum(G.se3_log(G.se3_exp(x)) ** 2))(xi)
    for g in (g_exp, g_log, g_roundtrip):
        assert np.all(np.isfinite(g))
    # log(exp(x)) is the identity, so the gradient of |log exp x|^2 is 2x.
    if angle < math.pi - 1e-3:
        np.testing.assert_allclose(g_roundtrip, 2 * xi, atol=1e-6)


def test_identity_transform_has_zero_log_and_finite_gradient():
    np.testing.assert_array_equal(G.se3_log(np.eye(4)), np.zeros(6))
    g = jax.grad(lambda T: jnp.sum(G.se3_log(T)))(np.eye(4))
    assert np.all(np.isfinite(g))


@given(st.integers(1, 4), st.integers(1, 4), st.booleans(), st.booleans(), st.integers(0, 2**31 - 1))
def test_affine_is_the_matrix_product_then_offset_then_scale(m, n, with_offset, with_scale, seed):
    rng = np.random.default_rng(seed)
    M, p = rng.normal(size=(m, n)), rng.normal(size=(2, 3, n))
    offset = rng.normal(size=m) if with_offset else None
    scale = rng.normal(size=(2, 3)) if with_scale else None
    want = p @ M.T + (0.0 if offset is None else offset)
    want = want if scale is None else want * scale[..., None]
    got = G.se3.affine(jnp.asarray(M), jnp.asarray(p), offset=None if offset is None else jnp.asarray(offset),
                       scale=None if scale is None else jnp.asarray(scale))
    assert got.shape == (2, 3, m)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_affine_gradients():
    rng = np.random.default_rng(0)
    args = tuple(jnp.asarray(rng.normal(size=s)) for s in ((3, 3), (4, 5, 3), (3,), (4, 5)))
    check_grads(lambda M, p, o, s: G.se3.affine(M, p, offset=o, scale=s), args, order=2, modes=("rev",))


def test_an_image_of_points_is_mapped_without_matrix_products():
    """Why ``affine`` exists: backproject -> transform -> project over a whole image, and
    its gradient, lower to elementwise work: no ``dot_general`` over the pixels (XLA:CPU
    would hand it to a GEMM library that runs a 3-long contraction slowly)."""
    depth = jnp.full((16, 20), 5.0)
    K = G.intrinsics(10.0, 10.0, 10.0, 8.0, dtype=depth.dtype)
    T = G.se3_exp(jnp.array([0.1, 0.0, 0.2, 0.01, 0.02, 0.0]))

    def f(depth, T, K):
        uv, z = G.project(G.transform_points(T, G.backproject(depth, K)), K)
        return jnp.sum(uv) + jnp.sum(z)

    hlo = jax.jit(jax.grad(f, argnums=(0, 1, 2))).lower(depth, T, K).as_text()
    pixel_dots = [line for line in hlo.splitlines() if "dot_general" in line and "16x20" in line]
    assert "dot_general" in jax.jit(lambda p, M: p @ M.T).lower(jnp.ones((16, 20, 3)), K).as_text()  # the probe sees one
    assert pixel_dots == []
