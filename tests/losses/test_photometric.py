"""SSIM, re, the auto-mask and L_img."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from sdjax import losses as L
from tests.losses import scenes
from tests.pullbacks import values_and_pullbacks

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)


def _numpy_ssim_dissimilarity(x, y):
    """Independent reference: OpenCV box filter with reflect-101 (= ReflectionPad2d)."""
    box = lambda a: cv2.boxFilter(a, -1, (3, 3), normalize=True, borderType=cv2.BORDER_REFLECT_101)  # noqa: E731
    x, y = x.astype(np.float64), y.astype(np.float64)
    mx, my = box(x), box(y)
    sx, sy, sxy = box(x * x) - mx**2, box(y * y) - my**2, box(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sx + sy + c2))
    return np.clip((1 - ssim) / 2, 0, 1).mean(-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ssim_and_re_match_numpy(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(size=(17, 23, 3)).astype(np.float32)
    y = np.clip(x + rng.normal(scale=0.2, size=x.shape), 0, 1).astype(np.float32)
    ref = _numpy_ssim_dissimilarity(x, y)
    np.testing.assert_allclose(L.ssim_dissimilarity(x, y), ref, atol=1e-5)
    re_ref = 0.85 * ref + 0.15 * np.abs(x - y).mean(-1)
    np.testing.assert_allclose(L.reprojection_error(x, y), re_ref, atol=1e-5)
    np.testing.assert_allclose(L.reprojection_error(x, y, alpha=0.5), 0.5 * ref + 0.5 * np.abs(x - y).mean(-1), atol=1e-5)


def _autodiff_ssim(x, y):
    """The same formula written plainly in jnp (channels last, reflect padding): autodiff
    of it is the reference for the hand-written VJP."""
    def box(a):
        p = jnp.pad(a, ((1, 1), (1, 1), (0, 0)), mode="reflect")
        return sum(p[i : i + a.shape[0], j : j + a.shape[1]] for i in range(3) for j in range(3)) / 9
    mx, my = box(x), box(y)
    sx, sy, sxy = box(x * x) - mx**2, box(y * y) - my**2, box(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sx + sy + c2))
    return jnp.mean(jnp.clip((1 - ssim) / 2, 0, 1), axis=-1)


@pytest.mark.parametrize("h, w, c", [(2, 2, 1), (3, 7, 3), (8, 5, 2)])
def test_ssim_gradients_equal_autodiff_of_the_plain_formula(h, w, c):
    # 2 is the smallest side reflection padding allows (the folded border rows coincide).
    rng = np.random.default_rng(h * w * c)
    x = jnp.asarray(rng.uniform(size=(h, w, c)))
    y = jnp.asarray(np.clip(np.asarray(x) + rng.normal(scale=0.3, size=x.shape), 0, 1))
    (got, want), grads = values_and_pullbacks(L.ssim_dissimilarity, _autodiff_ssim, x, y, seed=h * w * c)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    for g, r in grads:
        np.testing.assert_allclose(g, r, rtol=1e-9, atol=1e-9)


def test_ssim_gradients_pass_numerical_check():
    rng = np.random.default_rng(7)
    x, y = jnp.asarray(rng.uniform(size=(6, 5, 3))), jnp.asarray(rng.uniform(size=(6, 5, 3)))
    # The raw SSIM map (no clip, whose kinks a finite difference may straddle).
    check_grads(lambda x, y: L.photometric._ssim(jnp.moveaxis(x, -1, 0), jnp.moveaxis(y, -1, 0)), (x, y),
                order=1, modes=("rev",))


def test_re_is_zero_for_identical_images_and_at_most_one():
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(9, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(L.reprojection_error(x, x), 0.0, atol=1e-6)
    assert float(L.reprojection_error(x, 1 - x).max()) <= 1.0


def test_auto_mask_removes_a_camera_that_did_not_move():
    # All three frames are the same image: any non-identity warp explains them worse than
    # not moving, so the auto-mask drops (nearly) every pixel.
    s = scenes.static_scene()
    target = s.images[1]
    sources = np.stack([target, target])
    T = scenes.perturb(np.stack([np.eye(4, dtype=np.float32)] * 2), [0.05, 0, 0.1, 0, 0.01, 0])
    warped = np.stack([np.asarray(L.warp_source(s.depths[1], T[i], s.K, target, s.semantics[1])["image"]) for i in range(2)])
    _, maps = L.image_loss(target, warped, sources, np.zeros((2, 48, 160), np.float32), key=jax.random.key(0))
    assert float(maps["automask"].mean()) < 0.02
    # With the true motion of a moving camera, most pixels are kept.
    T = scenes.poses(s)
    warped = np.stack([np.asarray(L.warp_source(s.depths[1], T[i], s.K, s.images[2 * i], s.semantics[2 * i])["image"]) for i in range(2)])
    _, maps = L.image_loss(target, warped, s.images[[0, 2]], np.zeros((2, 48, 160), np.float32), key=jax.random.key(0))
    assert float(maps["automask"].mean()) > 0.9


def test_mask_b_excludes_a_moving_objects_pixels_from_the_min():
    s = scenes.moving_car_scene()
    T = scenes.poses(s)
    w = [L.warp_source(s.depths[1], T[i], s.K, s.images[2 * i], s.semantics[2 * i]) for i in range(2)]
    warped = np.stack([np.asarray(x["image"]) for x in w])
    M = np.asarray(L.semantic_mismatch_mask(s.semantics[1], np.stack([x["labels"] for x in w]), np.stack([x["valid"] for x in w])))
    car = s.dynamic[1]
    both, one = (M.min(0) == 1), (M.sum(0) == 1)
    assert (both & car).sum() > 20, "the moving car must produce pixels mismatched in both sources"
    value, maps = L.image_loss(s.images[1], warped, s.images[[0, 2]], M, key=jax.random.key(1))
    loss, sel = np.asarray(maps["loss"]), np.asarray(maps["selected_source"])
    # Mismatched in both sources: excluded (mre > b > any identity error, so mu = 0); the
    # pixel costs its identity error (Monodepth2's fill), a constant of the prediction.
    np.testing.assert_array_equal(np.asarray(maps["automask"])[both], 0.0)
    np.testing.assert_allclose(loss[both], np.asarray(maps["re_identity"]).min(0)[both], rtol=1e-6)
    g = jax.grad(lambda wp: jnp.sum(L.image_loss(s.images[1], wp, s.images[[0, 2]], M, key=jax.random.key(1))[1]["loss"]
                                    * jnp.asarray(both)))(jnp.asarray(warped))
    np.testing.assert_array_equal(g, 0.0)
    _, zero = L.image_loss(s.images[1], warped, s.images[[0, 2]], M, key=jax.random.key(1), automask_fill="zero")
    np.testing.assert_array_equal(np.asarray(zero["loss"])[both], 0.0)  # the paper's bracket as written
    # Mismatched in one: the min takes the other source.
    np.testing.assert_array_equal(sel[one], np.argmin(M, axis=0)[one])
    # Without the mask the car's pixels do contribute.
    _, plain = L.image_loss(s.images[1], warped, s.images[[0, 2]], np.zeros_like(M), key=jax.random.key(1))
    assert float(np.asarray(plain["loss"])[both & car].mean()) > 0.01


def test_image_loss_without_automask_keeps_unmasked_pixels():
    rng = np.random.default_rng(4)
    t = rng.uniform(size=(8, 9, 3)).astype(np.float32)
    warped = np.stack([t, rng.uniform(size=t.shape).astype(np.float32)])
    M = np.zeros((2, 8, 9), np.float32)
    M[0, :4] = 1.0
    M[1, :2] = 1.0
    value, maps = L.image_loss(t, warped, warped, M, automask=False)
    loss = np.asarray(maps["loss"])
    np.testing.assert_array_equal(loss[:2], 0.0)  # masked in both: dropped
    assert np.all(loss[2:4] > 0)  # only source 1 usable, and it is wrong
    np.testing.assert_allclose(loss[4:], 0.0, atol=1e-6)  # source 0 is exact
    np.testing.assert_allclose(value, loss.mean(), rtol=1e-6)


@pytest.mark.parametrize("fn,args,arg", [
    (L.ssim_dissimilarity, (np.zeros((4, 5, 3), np.float32), np.zeros((4, 6, 3), np.float32)), "y"),
    (L.reprojection_error, (np.zeros((4, 5), np.float32), np.zeros((4, 5), np.float32)), "target"),
    (L.auto_mask, (np.zeros((4, 5), np.float32), np.zeros((5, 4), np.float32)), "min_identity_error"),
    (L.image_loss, (np.zeros((4, 5, 3), np.float32), np.zeros((2, 4, 5, 3), np.float32), np.zeros((2, 4, 5, 3), np.float32),
                    np.zeros((3, 4, 5), np.float32)), "mismatch"),
    (L.warp_source, (np.ones((4, 5), np.float32), np.eye(4, dtype=np.float32), np.eye(3, dtype=np.float32),
                     np.zeros((4, 5, 3), np.float32), np.zeros((4, 5), np.float32)), "labels"),
])
def test_bad_input(fn, args, arg):
    with pytest.raises(ValueError, match=f"argument `{arg}`"):
        fn(*args)


def test_precomputed_identity_error_changes_nothing():
    rng = np.random.default_rng(3)
    target, warped, sources = rng.uniform(size=(8, 9, 3)), rng.uniform(size=(2, 8, 9, 3)), rng.uniform(size=(2, 8, 9, 3))
    M = (rng.uniform(size=(2, 8, 9)) > 0.8).astype(np.float64)
    ident = np.stack([np.asarray(L.reprojection_error(target, s)) for s in sources])
    v1, m1 = L.image_loss(target, warped, sources, M, key=jax.random.key(2))
    v2, m2 = L.image_loss(target, warped, sources, M, key=jax.random.key(2), identity_error=ident)
    np.testing.assert_array_equal(m1["automask"], m2["automask"])
    np.testing.assert_allclose(v1, v2, atol=1e-15)
