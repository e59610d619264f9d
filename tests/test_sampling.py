"""Bilinear and nearest sampling: exactness at pixel centres, OpenCV golden, gradients."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads

from sdjax import geometry as G
from sdjax.sampling import bilinear, nearest

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)


def _image(h=9, w=13, c=3, seed=0, dtype=np.float32):
    return np.random.default_rng(seed).uniform(size=(h, w, c)).astype(dtype)


@pytest.mark.parametrize("shape", [(1, 1, 1), (1, 5, 2), (4, 1, 3), (9, 13, 3)])
def test_integer_coordinates_return_the_pixels(shape):
    image = _image(*shape)
    values, inb = bilinear(image, G.pixel_grid(*shape[:2]))
    np.testing.assert_array_equal(values, image)
    assert np.all(inb)


def test_matches_opencv_remap_inside_and_outside():
    # cv2.remap quantises sample positions to 1/32 pixel, so use coordinates on that grid;
    # BORDER_REPLICATE is the same as clamping the coordinate to the image.
    rng = np.random.default_rng(1)
    image = _image(11, 17)
    h, w = 20, 30
    u = rng.integers(-3 * 32, 20 * 32, size=(h, w)) / 32.0
    v = rng.integers(-3 * 32, 14 * 32, size=(h, w)) / 32.0
    expected = cv2.remap(image, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    values, inb = bilinear(image, np.stack([u, v], -1).astype(np.float32))
    np.testing.assert_allclose(values, expected, atol=2e-6)
    np.testing.assert_array_equal(inb, (u >= 0) & (u <= 16) & (v >= 0) & (v <= 10))


def test_linear_image_is_reproduced_with_its_gradient():
    # On an image linear in (u, v) bilinear interpolation is exact, so are its derivatives.
    grid = np.asarray(G.pixel_grid(6, 8, dtype=jnp.float64))
    image = (2.0 * grid[..., :1] - 3.0 * grid[..., 1:] + 1.0)
    uv = np.array([[1.3, 2.7], [5.9, 0.2], [0.01, 4.99]])
    values, _ = bilinear(image, uv)
    np.testing.assert_allclose(values[:, 0], 2 * uv[:, 0] - 3 * uv[:, 1] + 1, atol=1e-12)
    g = jax.grad(lambda x: jnp.sum(bilinear(image, x)[0]))(uv)
    np.testing.assert_allclose(g, np.tile([2.0, -3.0], (3, 1)), atol=1e-12)


def test_gradient_is_zero_outside_the_image():
    image = _image(dtype=np.float64)
    uv = np.array([[-5.0, 3.3], [40.0, 2.2], [4.4, -1.0]])
    g = jax.grad(lambda x: jnp.sum(bilinear(image, x)[0]))(uv)
    np.testing.assert_array_equal(g[0, 0], 0.0)
    np.testing.assert_array_equal(g[1, 0], 0.0)
    np.testing.assert_array_equal(g[2, 1], 0.0)
    assert np.all(np.isfinite(g))


def test_bilinear_gradients_wrt_image_and_coordinates():
    rng = np.random.default_rng(3)
    image = _image(5, 6, 2, dtype=np.float64)
    # Away from integer lines, where bilinear interpolation is smooth.
    uv = np.floor(rng.uniform(0, 4, size=(3, 4, 2))) + rng.uniform(0.1, 0.9, size=(3, 4, 2))
    check_grads(lambda im, x: bilinear(im, x)[0], (image, uv), order=2, modes=("fwd", "rev"))


@given(
    st.integers(1, 8),
    st.integers(1, 8),
    st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=1, max_size=30),
)
def test_nearest_never_invents_a_label(h, w, coords):
    labels = np.random.default_rng(h * 10 + w).integers(0, 19, size=(h, w)).astype(np.int32)
    labels[0, 0] = 255
    out, _ = nearest(labels, np.asarray(coords))
    assert set(np.asarray(out).tolist()) <= set(labels.ravel().tolist())
    assert out.dtype == labels.dtype


def test_nearest_picks_the_closest_centre_and_replicates_the_border():
    labels = np.arange(12, dtype=np.int32).reshape(3, 4)
    uv = np.array([[0.0, 0.0], [0.49, 0.51], [2.6, 1.4], [-7.0, 1.0], [3.2, 9.0], [1.5, 0.5]])
    out, inb = nearest(labels, uv)
    np.testing.assert_array_equal(out, [0, 4, 7, 4, 11, 6])
    np.testing.assert_array_equal(inb, [True, True, True, False, False, True])
    out_grid, _ = nearest(labels, G.pixel_grid(3, 4))
    np.testing.assert_array_equal(out_grid, labels)


def test_bilinear_keeps_float32():
    values, inb = bilinear(_image(), np.zeros((2, 2), np.float32))
    assert values.dtype == jnp.float32 and inb.dtype == jnp.bool_


@given(st.integers(0, 2**31 - 1))
def test_label_agreement_is_the_bilinear_onehot_at_the_target_class(seed):
    from sdjax.sampling import bilinear_label_agreement

    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 4, size=(7, 9)).astype(np.int32)
    labels[0, 0] = 255  # an ignore label: its one-hot is all zeros
    uv = np.stack([rng.uniform(-2, 10, (5, 6)), rng.uniform(-2, 8, (5, 6))], -1)
    target = rng.integers(0, 4, size=(5, 6)).astype(np.int32)
    onehot = (labels[..., None] == np.arange(4)).astype(np.float64)

    def via_onehot(uv):
        return jnp.take_along_axis(bilinear(onehot, uv)[0], target[..., None], -1)[..., 0]

    np.testing.assert_allclose(bilinear_label_agreement(labels, uv, target, dtype=jnp.float64), via_onehot(uv), atol=1e-12)
    g = jax.grad(lambda uv: jnp.sum(bilinear_label_agreement(labels, uv, target, dtype=jnp.float64) ** 2))(uv)
    np.testing.assert_allclose(g, jax.grad(lambda uv: jnp.sum(via_onehot(uv) ** 2))(uv), atol=1e-12)
