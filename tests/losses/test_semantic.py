"""The mismatch mask M, L_ss (exact and surrogate) and L_road."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import geometry as G
from sdjax import losses as L
from sdjax import sampling
from sdjax import semantics as sem
from tests.losses import scenes

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)


def test_mismatch_mask_is_one_exactly_where_labels_differ_or_sample_unusable():
    rng = np.random.default_rng(0)
    tgt = rng.integers(0, 4, size=(6, 7)).astype(np.int32)
    warped = rng.integers(0, 4, size=(2, 6, 7)).astype(np.int32)
    valid = rng.uniform(size=(2, 6, 7)) > 0.2
    M = np.asarray(L.semantic_mismatch_mask(tgt, warped, valid))
    np.testing.assert_array_equal(M, ((warped != tgt) | ~valid).astype(np.float32))
    # Unknown labels carry no evidence of a mismatch.
    tgt[0, 0], warped[1, 2, 3] = sem.IGNORE, sem.IGNORE
    valid[:] = True
    M = np.asarray(L.semantic_mismatch_mask(tgt, warped, valid))
    assert M[0, 0, 0] == 0 and M[1, 0, 0] == 0 and M[1, 2, 3] == 0


def test_surrogate_equals_exact_where_the_warp_lands_on_pixel_centres():
    # Fronto-parallel plane, pure x translation: every pixel moves exactly 2 columns.
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 5, size=(2, 8, 10)).astype(np.int32)
    tgt = rng.integers(0, 5, size=(8, 10)).astype(np.int32)
    K = np.array([[10.0, 0, 4.5], [0, 10.0, 3.5], [0, 0, 1]])
    depth = np.full((8, 10), 5.0)
    Ts = np.stack([np.asarray(G.pose_vec_to_mat(np.array([tx, 0, 0, 0, 0, 0.0]))) for tx in (1.0, -0.5)])
    w = [L.warp_source(depth, Ts[i], K, np.zeros((8, 10, 3)), labels[i], num_classes=5) for i in range(2)]
    np.testing.assert_allclose(w[0]["uv"][..., 0], G.pixel_grid(8, 10, dtype=jnp.float64)[..., 0] + 2, atol=1e-12)
    value, maps = L.semantic_loss(tgt, np.stack([x["labels"] for x in w]), onehot_warped=np.stack([x["onehot"] for x in w]))
    np.testing.assert_allclose(maps["loss"], maps["exact"], atol=1e-9)
    assert 0 < float(maps["exact_value"]) < 1
    np.testing.assert_allclose(value, maps["exact_value"], atol=1e-9)


def _ss(scene, depth, T, exact, reduce="mean"):
    cfg = L.ObjectiveConfig(terms=("ss",), exact_ss=exact, ss_reduce=reduce)
    total, terms, _ = L.objective(scene.images, depth, T, scene.semantics, scene.K, config=cfg)
    return terms["ss"]


@pytest.mark.parametrize("reduce,limit,factor", [("min", 5e-3, 3), ("mean", 0.08, 1.8)])
def test_exact_ss_is_near_zero_at_truth_and_grows_with_errors(reduce, limit, factor):
    s = scenes.static_scene()
    T = scenes.poses(s)
    f = jax.jit(functools.partial(_ss, s, exact=True, reduce=reduce))
    at_truth = float(f(s.depths, T))
    # min: a few pixels of the thinnest, farthest poles; mean: also the pixels occluded in
    # one source (this scene's flows are large: up to 40 px).
    assert at_truth < limit
    assert float(f(s.depths * 0.5, T)) > factor * at_truth
    assert float(f(s.depths, scenes.perturb(T, [0.4, 0, 0, 0, 0.03, 0]))) > factor * at_truth


@pytest.mark.parametrize("pose_error", [[0.2, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0.02, 0]], ids=["sideways", "yaw"])
def test_exact_ss_passes_no_gradient_and_the_surrogate_does_the_right_thing(pose_error):
    s = scenes.static_scene()
    T0 = scenes.poses(s)

    def loss(depth, p, exact):
        return _ss(s, depth, scenes_perturb_jnp(T0, p), exact)

    p0 = jnp.array(pose_error, jnp.float32)
    g_exact = jax.jit(jax.grad(functools.partial(loss, exact=True), argnums=(0, 1)))(s.depths, p0)
    for g in g_exact:
        np.testing.assert_array_equal(g, 0.0)
    f = jax.jit(functools.partial(loss, exact=False))
    gd, gp = jax.jit(jax.grad(functools.partial(loss, exact=False), argnums=(0, 1)))(s.depths, p0)
    assert float(jnp.abs(gp).max()) > 0 and float(jnp.abs(gd).max()) > 0
    before = float(f(s.depths, p0))
    assert float(f(s.depths, p0 - 0.01 * gp / jnp.linalg.norm(gp))) < before
    assert float(f(s.depths - 0.1 * gd / jnp.abs(gd).max(), p0)) < before


def scenes_perturb_jnp(T, p):
    return jnp.einsum("ij,sjk->sik", G.pose_vec_to_mat(p), T)


def test_road_loss_zero_when_depth_grows_upwards_and_positive_when_inverted():
    h, w = 10, 6
    depth_up = np.tile((100.0 / (np.arange(h) + 1.0))[:, None], (1, w)).astype(np.float32)  # top row farthest
    road = np.full((h, w), sem.ROAD, np.int32)
    road[:, :2] = sem.SIDEWALK
    value, maps = L.road_loss(depth_up, road)
    assert float(value) == 0.0 and float(maps["exact_value"]) == 0.0
    value, maps = L.road_loss(depth_up[::-1].copy(), road)
    assert float(value) > 0
    np.testing.assert_allclose(maps["exact_value"], 1.0)  # every vertical pair is inverted
    np.testing.assert_allclose(maps["pairs"], (h - 1) * w)
    # Hinge on log depth: invariant to the global scale.
    np.testing.assert_allclose(L.road_loss(3.0 * depth_up[::-1], road)[0], value, rtol=1e-5)


def test_road_loss_ignores_pairs_that_are_not_both_road():
    h, w = 8, 4
    inverted = np.tile(np.arange(1.0, h + 1)[:, None], (1, w)).astype(np.float32)
    labels = np.full((h, w), sem.BUILDING, np.int32)
    labels[::2] = sem.ROAD  # no two road pixels stacked
    value, maps = L.road_loss(inverted, labels)
    assert float(value) == 0.0 and float(maps["pairs"]) == 0
    labels[-2:] = sem.ROAD
    value, maps = L.road_loss(inverted, labels)
    assert float(value) > 0 and float(maps["pairs"]) == w
    assert np.asarray(maps["loss"])[-1].min() > 0 and np.asarray(maps["loss"])[:-1].max() == 0


def test_road_hinge_gradient_orders_the_road():
    depth = jnp.asarray(np.tile(np.arange(1.0, 7.0)[:, None], (1, 3)), jnp.float32)  # inverted
    labels = np.zeros((6, 3), np.int32)
    g = jax.grad(lambda d: L.road_loss(d, labels)[0])(depth)
    d2 = depth - 0.5 * g
    assert float(L.road_loss(d2, labels)[1]["exact_value"]) <= float(L.road_loss(depth, labels)[1]["exact_value"])
    assert float(L.road_loss(d2, labels)[0]) < float(L.road_loss(depth, labels)[0])


@pytest.mark.parametrize("fn,args,arg", [
    (L.semantic_mismatch_mask, (np.zeros((4, 5), np.float32), np.zeros((2, 4, 5), np.int32), np.ones((2, 4, 5), bool)), "labels_tgt"),
    (functools.partial(L.semantic_loss, onehot_warped=np.zeros((2, 4, 6, 19), np.float32)),
     (np.zeros((4, 5), np.int32), np.zeros((2, 4, 5), np.int32)), "onehot_warped"),
    (functools.partial(L.semantic_loss, agreement=np.zeros((2, 4, 6), np.float32)),
     (np.zeros((4, 5), np.int32), np.zeros((2, 4, 5), np.int32)), "agreement"),
    (L.road_loss, (np.ones((4, 5), np.float32), np.zeros((4, 6), np.int32)), "labels"),
])
def test_bad_input(fn, args, arg):
    with pytest.raises(ValueError, match=f"argument `{arg}`"):
        fn(*args)


def test_agreement_gives_the_same_loss_as_the_onehot_warp():
    """The objective's label-agreement shortcut equals the one-hot warp, between centres too."""
    rng = np.random.default_rng(7)
    labels = rng.integers(0, 5, size=(2, 8, 10)).astype(np.int32)
    labels[0, 3, 4] = sem.IGNORE
    tgt = rng.integers(0, 5, size=(8, 10)).astype(np.int32)
    tgt[1, 1] = sem.IGNORE
    K = np.array([[10.0, 0, 4.5], [0, 10.0, 3.5], [0, 0, 1]])
    depth = rng.uniform(3, 8, size=(8, 10))
    Ts = np.stack([np.asarray(G.pose_vec_to_mat(np.array([0.7, 0.1, 0.2, 0.01, 0.02, 0.0]) * sgn)) for sgn in (1, -1)])
    w = [L.warp_source(depth, Ts[i], K, np.zeros((8, 10, 3)), labels[i], num_classes=5, labels_tgt=tgt) for i in range(2)]
    warped = np.stack([x["labels"] for x in w])
    by_onehot, m1 = L.semantic_loss(tgt, warped, onehot_warped=np.stack([x["onehot"] for x in w]))
    by_agreement, m2 = L.semantic_loss(tgt, warped, agreement=np.stack([x["agreement"] for x in w]))
    np.testing.assert_allclose(by_agreement, by_onehot, atol=1e-12)
    np.testing.assert_allclose(m2["loss"], m1["loss"], atol=1e-12)
    assert 0 < float(by_onehot) < 1
    with pytest.raises(ValueError, match="exactly one"):
        L.semantic_loss(tgt, warped)


def test_smoothed_label_distance_is_zero_for_matching_labels_and_one_inside_different_regions():
    labels = np.zeros((12, 16), np.int32)
    labels[:, 8:] = 3
    grid = G.pixel_grid(12, 16, dtype=jnp.float32)
    d = np.asarray(L.smoothed_label_distance(labels, labels, grid, num_classes=5))
    np.testing.assert_allclose(d, 0.0, atol=1e-7)
    other = np.full_like(labels, 1)
    d = np.asarray(L.smoothed_label_distance(labels, other, grid, num_classes=5))
    inside = np.ones(16, bool)
    inside[7:9] = False  # the target's own boundary is smoothed too
    np.testing.assert_allclose(d[:, inside], 1.0, atol=1e-6)
    assert np.all((d > 0.5) & (d <= 1.0))
    # A half-pixel shift across the boundary costs far less than the bilinear one-hot's 0.5.
    shifted = np.asarray(L.smoothed_label_distance(labels, labels, grid + jnp.array([0.5, 0.0]), num_classes=5))
    agree = np.asarray(sampling.bilinear_label_agreement(labels, grid + jnp.array([0.5, 0.0]), labels))
    assert shifted.max() < 0.1 < (1 - agree).max()
    g = jax.grad(lambda uv: jnp.sum(L.smoothed_label_distance(labels, labels, uv, num_classes=5)))(grid + 0.3)
    assert np.all(np.isfinite(g)) and float(jnp.abs(g).max()) > 0


@pytest.mark.parametrize("reduce", ["mean", "min"])
def test_semantic_loss_leaves_out_samples_outside_the_source(reduce):
    tgt = np.zeros((4, 5), np.int32)
    warped = np.zeros((2, 4, 5), np.int32)
    warped[1] = 2  # source 1 disagrees everywhere ...
    valid = np.ones((2, 4, 5), bool)
    valid[1, :2] = False  # ... but its top half is out of view
    valid[:, 3] = False  # the last row has no valid source at all
    dist = (warped != tgt).astype(np.float32)
    value, maps = L.semantic_loss(tgt, warped, distance=dist, valid=valid, reduce=reduce)
    per_pixel = np.asarray(maps["loss"])
    np.testing.assert_array_equal(per_pixel[:2], 0.0)
    np.testing.assert_array_equal(per_pixel[2], 0.5 if reduce == "mean" else 0.0)
    np.testing.assert_array_equal(per_pixel[3], 0.0)
    np.testing.assert_allclose(value, per_pixel[:3].sum() / 15)  # 15 counted pixels
    with pytest.raises(ValueError, match="reduce"):
        L.semantic_loss(tgt, warped, distance=dist, reduce="max")


def test_a_gated_pixel_costs_its_identity_value():
    rng = np.random.default_rng(3)
    tgt = rng.integers(0, 3, size=(4, 5)).astype(np.int32)
    warped = rng.integers(0, 3, size=(2, 4, 5)).astype(np.int32)
    src = rng.integers(0, 3, size=(2, 4, 5)).astype(np.int32)
    dist, ident = rng.uniform(size=(2, 4, 5)), rng.uniform(size=(2, 4, 5))
    gate = (rng.uniform(size=(4, 5)) > 0.5).astype(np.float64)
    _, open_ = L.semantic_loss(tgt, warped, distance=dist)
    _, shut = L.semantic_loss(tgt, src, distance=ident)
    _, gated = L.semantic_loss(tgt, warped, distance=dist, weight=gate, identity=ident, labels_identity=src)
    for key in ("loss", "exact"):
        np.testing.assert_allclose(gated[key], np.where(gate > 0, open_[key], shut[key]), atol=1e-12)
