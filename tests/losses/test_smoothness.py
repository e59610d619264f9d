"""Edge-aware smoothness."""

import numpy as np
import pytest

from sdjax import losses as L


def test_constant_disparity_is_smooth():
    img = np.random.default_rng(0).uniform(size=(6, 7, 3)).astype(np.float32)
    value, maps = L.smoothness_loss(np.full((6, 7), 0.3, np.float32), img)
    assert float(value) == 0.0 and maps["loss"].shape == (6, 7)


def test_disparity_edges_cost_less_at_image_edges():
    disp = np.ones((8, 8), np.float32)
    disp[:, 4:] = 2.0
    flat = np.full((8, 8, 3), 0.5, np.float32)
    edged = flat.copy()
    edged[:, 4:] = 1.0
    on_flat, _ = L.smoothness_loss(disp, flat)
    on_edge, _ = L.smoothness_loss(disp, edged)
    assert float(on_edge) < float(on_flat)
    np.testing.assert_allclose(float(on_edge) / float(on_flat), np.exp(-0.5), rtol=1e-5)


def test_matches_a_direct_numpy_computation_and_is_scale_invariant():
    rng = np.random.default_rng(1)
    disp = rng.uniform(0.1, 1.0, size=(5, 6)).astype(np.float32)
    img = rng.uniform(size=(5, 6, 3)).astype(np.float32)
    d = disp / disp.mean()
    dx = np.abs(np.diff(d, axis=1)) * np.exp(-np.abs(np.diff(img, axis=1)).mean(-1))
    dy = np.abs(np.diff(d, axis=0)) * np.exp(-np.abs(np.diff(img, axis=0)).mean(-1))
    np.testing.assert_allclose(L.smoothness_loss(disp, img)[0], dx.mean() + dy.mean(), rtol=1e-5)
    np.testing.assert_allclose(L.smoothness_loss(7.0 * disp, img)[0], dx.mean() + dy.mean(), rtol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError, match=r"smoothness_loss: argument `image` must have shape \[h, w, C\] with h=5"):
        L.smoothness_loss(np.ones((5, 6), np.float32), np.ones((4, 6, 3), np.float32))
