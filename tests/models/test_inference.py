"""Inference with a model: the jitted functions live on the model and die with it."""

import gc
import weakref

import numpy as np
import pytest

from sdjax.models import init_model, predict_depths, predict_pair_poses
from tests.train.tiny import TINY


def test_jitted_functions_are_cached_on_the_model_and_do_not_keep_it_alive():
    model, params = init_model(TINY.depth, TINY.pose)
    images = np.random.default_rng(0).uniform(size=(3, TINY.height, TINY.width, 3)).astype(np.float32)
    labels = np.zeros(images.shape[:3], np.int32)
    depth = predict_depths(model, params, images, labels, batch_size=2)
    assert depth.shape == images.shape[:3] and np.all(np.isfinite(depth)) and np.all(depth > 0)
    assert model.jitted_depth is model.jitted_depth  # compiled once per model
    poses = predict_pair_poses(model, params, images)
    assert poses.shape == (2, 4, 4) and poses.dtype == np.float64
    np.testing.assert_allclose(poses[:, 3], [[0, 0, 0, 1]] * 2)
    alive = weakref.ref(model)
    del model
    gc.collect()
    assert alive() is None, "something still holds the model (a global cache?)"


def test_bad_inputs_are_named():
    model, params = init_model(TINY.depth, TINY.pose)
    images = np.zeros((2, TINY.height, TINY.width, 3), np.float32)
    with pytest.raises(ValueError, match="needs `semantics`"):
        predict_depths(model, params, images)
    with pytest.raises(ValueError, match="`images` is empty"):
        predict_depths(model, params, images[:0], images[:0, ..., 0])
    with pytest.raises(ValueError, match="at least 3 frames, got 2"):
        predict_pair_poses(model, params, images)
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        predict_depths(model, params, images, images[..., 0].astype(np.int32), batch_size=0)


# --- the two readings of a frame pair (pairs="mean") ----------------------------------------

import cv2  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402

from sdjax.models.inference import mean_pose  # noqa: E402


def _rigid(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rotvec, np.float64))[0]
    T[:3, 3] = t
    return T


def _geodesic_midpoint(T_a, T_b) -> np.ndarray:
    """The reference: ``R_a exp(log(R_a^T R_b) / 2)`` through OpenCV's Rodrigues, the
    translations' mean."""
    half = 0.5 * cv2.Rodrigues(T_a[:3, :3].T @ T_b[:3, :3])[0]
    out = np.eye(4)
    out[:3, :3] = T_a[:3, :3] @ cv2.Rodrigues(half)[0]
    out[:3, 3] = 0.5 * (T_a[:3, 3] + T_b[:3, 3])
    return out


_vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)


@settings(max_examples=60, deadline=None)
@given(_vec, _vec, _vec, _vec, st.floats(1e-3, 2.9))  # OpenCV rounds angles under ~1e-6 to 0
def test_mean_pose_is_the_geodesic_midpoint(axis_a, axis_b, t_a, t_b, angle):
    """Two rotations 0.06-166 degrees apart: the polar factor of their sum is the midpoint
    on the geodesic, symmetric in its arguments, and a pose's mean with itself is itself."""
    a = np.asarray(axis_a)
    T_a = _rigid(a, t_a)
    d = np.asarray(axis_b)
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-3 else np.array([0.0, 0.0, 1.0])
    T_b = T_a @ _rigid(angle * d, np.zeros(3))
    T_b[:3, 3] = t_b
    got = mean_pose(T_a, T_b)
    np.testing.assert_allclose(got, _geodesic_midpoint(T_a, T_b), atol=1e-9)
    np.testing.assert_allclose(mean_pose(T_b, T_a), got, atol=1e-9)
    np.testing.assert_allclose(mean_pose(T_a, T_a), T_a, atol=1e-12)
    np.testing.assert_allclose(got[:3, :3] @ got[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(got[:3, :3]) > 0


def test_mean_pose_is_a_rotation_even_half_a_turn_apart():
    T_a, T_b = np.eye(4), _rigid([0.0, 0.0, np.pi], [0.0, 0.0, 0.0])  # undefined midpoint, still a rotation
    R = mean_pose(T_a, T_b)[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


class _Scripted:
    """A stand-in model: for the stack starting at frame i (its pixels all i) the pose net
    "predicts" T_0_1 = A(i) and T_2_1 = B(i), rigid transforms known to the test."""

    def __init__(self):
        self.jitted_pose = lambda params, stacks: np.stack([[self.A(i), self.B(i)] for i in stacks[:, 0, 0, 0, 0]])

    @staticmethod
    def A(i):
        return _rigid([0.01 * i, 0.02, -0.01], [0.1, 0.0, -1.0 - 0.01 * i])

    @staticmethod
    def B(i):
        return _rigid([-0.02, -0.01 * i, 0.03], [0.0, 0.05, 1.0 + 0.02 * i])


def test_mean_pairs_average_the_two_stacks_that_hold_each_pair():
    N = 11  # frames 0..10; more stacks (9) than one batch (8), so padding is crossed too
    images = np.broadcast_to(np.arange(N, dtype=np.float32)[:, None, None, None], (N, 4, 6, 3))
    model = _Scripted()
    first = predict_pair_poses(model, None, images)
    second = predict_pair_poses(model, None, images, pairs="second")
    mean = predict_pair_poses(model, None, images, pairs="mean")
    assert first.shape == second.shape == mean.shape == (N - 1, 4, 4)
    for j in range(N - 2):  # pair (j, j+1) begins stack j
        np.testing.assert_allclose(first[j], model.A(j), atol=1e-12)
    np.testing.assert_allclose(first[-1], np.linalg.inv(model.B(N - 3)), atol=1e-12)
    np.testing.assert_allclose(second[0], model.A(0), atol=1e-12)  # in one stack only
    for j in range(1, N - 1):  # pair (j, j+1) ends stack j - 1
        np.testing.assert_allclose(second[j], np.linalg.inv(model.B(j - 1)), atol=1e-12)
    np.testing.assert_allclose(mean[0], model.A(0), atol=1e-12)  # one stack holds the first pair
    np.testing.assert_allclose(mean[-1], np.linalg.inv(model.B(N - 3)), atol=1e-12)  # and the last
    for j in range(1, N - 2):  # stack j (its T_0_1) and stack j - 1 (its T_2_1, inverted)
        np.testing.assert_allclose(mean[j], _geodesic_midpoint(model.A(j), np.linalg.inv(model.B(j - 1))), atol=1e-9)
    with pytest.raises(ValueError, match="pairs must be one of 'first', 'second', 'mean', got 'both'"):
        predict_pair_poses(model, None, images, pairs="both")
