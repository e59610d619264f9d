"""Depth metrics: hand-computed values, perfect predictions, scale invariance, crop and cap."""

import numpy as np
import pytest

from sdjax.evaluation import compute_errors, crop_mask, evaluate_depth, row_prior
from sdjax.evaluation.depth import resize_to


def test_metrics_by_hand():
    gt = np.array([2.0, 4.0, 10.0, 20.0])
    pred = np.array([2.0, 5.0, 8.0, 30.0])
    e = compute_errors(gt, pred)
    assert e["abs_rel"] == pytest.approx((0 + 0.25 + 0.2 + 0.5) / 4)
    assert e["sq_rel"] == pytest.approx((0 + 1 / 4 + 4 / 10 + 100 / 20) / 4)
    assert e["rmse"] == pytest.approx(np.sqrt((0 + 1 + 4 + 100) / 4))
    assert e["rmse_log"] == pytest.approx(np.sqrt(np.mean(np.log([1, 5 / 4, 8 / 10, 30 / 20]) ** 2)))
    # max ratios 1, 1.25, 1.25, 1.5: "< 1.25" holds for the first only.
    assert (e["a1"], e["a2"], e["a3"]) == (0.25, 1.0, 1.0)


def _scene(rng, n=3, shape=(40, 120)):
    gt = [rng.uniform(2, 70, shape) for _ in range(n)]
    for g in gt:
        g[rng.random(shape) < 0.3] = 0  # sparse
    pred = [np.abs(g + rng.normal(0, 2, shape)) + 1 for g in gt]
    return pred, gt


def test_perfect_prediction():
    rng = np.random.default_rng(0)
    _, gt = _scene(rng)
    r = evaluate_depth([np.where(g > 0, g, 5.0) for g in gt], gt)
    assert r["abs_rel"] == pytest.approx(0, abs=1e-12) and r["rmse"] == pytest.approx(0, abs=1e-9)
    assert (r["a1"], r["a2"], r["a3"]) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("scaling", ["median", "global"])
def test_scaling_makes_metrics_scale_invariant(scaling):
    rng = np.random.default_rng(1)
    pred, gt = _scene(rng)
    a = evaluate_depth(pred, gt, scaling=scaling)
    b = evaluate_depth([p * 37.5 for p in pred], gt, scaling=scaling)
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert b[k] == pytest.approx(a[k], rel=1e-9)
    c = evaluate_depth([p * 37.5 for p in pred], gt, scaling="none")
    assert c["abs_rel"] > 5 * a["abs_rel"]


def test_median_scaling_is_per_image():
    gt = [np.full((10, 10), 10.0), np.full((10, 10), 10.0)]
    pred = [np.full((10, 10), 1.0), np.full((10, 10), 3.0)]
    assert evaluate_depth(pred, gt, crop="none")["abs_rel"] == pytest.approx(0)
    r = evaluate_depth(pred, gt, crop="none", scaling="global")  # one ratio: 10 / median(1, 3) = 5
    assert r["abs_rel"] == pytest.approx(np.mean([0.5, 0.5]))


def test_garg_crop_and_cap_select_the_documented_pixels():
    m = crop_mask(375, 1242)
    rows, cols = np.nonzero(m)
    # Monodepth2: int32(0.40810811 * 375) = 153 ... int32(0.99189189 * 375) = 371 (exclusive).
    assert (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1) == (153, 371, 44, 1197)
    assert crop_mask(5, 7, "none").all()
    # A wrong prediction outside the crop, or where gt is beyond 80 m, does not count.
    gt = np.full((375, 1242), 10.0)
    gt[200, 500] = 90.0
    pred = np.where(m, 10.0, 1000.0)
    pred[200, 500] = 1.0
    assert evaluate_depth([pred], [gt], scaling="none")["abs_rel"] == pytest.approx(0)
    # Predictions are capped at 80 m after scaling.
    far = evaluate_depth([np.full((4, 4), 500.0)], [np.full((4, 4), 79.0)], crop="none", scaling="none")
    assert far["abs_rel"] == pytest.approx(1 / 79)


def test_resize_goes_through_disparity():
    depth = np.array([[1.0, 4.0]])
    up = resize_to(depth, (1, 4))
    # Linear in disparity (1 and 0.25), not in depth.
    assert up[0, 1] == pytest.approx(1 / (0.75 * 1 + 0.25 * 0.25), rel=1e-5)


def test_per_class_and_dynamic_breakdown():
    gt = np.full((8, 8), 10.0)
    pred = np.full((8, 8), 10.0)
    pred[:, :2] = 20.0  # wrong on the "car" columns
    labels = np.full((8, 8), 0)
    labels[:, :2] = 13
    dyn = labels == 13
    r = evaluate_depth([pred], [gt], crop="none", scaling="none", semantics=[labels], dynamic=[dyn])
    assert r["per_class"]["road"]["abs_rel"] == 0 and r["per_class"]["car"]["abs_rel"] == pytest.approx(1.0)
    assert r["per_class"]["car"]["pixels"] == 16 and set(r["per_class"]) == {"road", "car"}
    assert r["dynamic"]["abs_rel"] == pytest.approx(1.0) and r["dynamic"]["pixels"] == 16


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"2 predictions but 3 ground-truth maps"):
        evaluate_depth([np.ones((2, 2))] * 2, [np.ones((2, 2))] * 3)
    with pytest.raises(ValueError, match=r"image 0 has no ground truth"):
        evaluate_depth([np.ones((2, 2))], [np.zeros((2, 2))])
    with pytest.raises(ValueError, match=r"scaling must be one of"):
        evaluate_depth([np.ones((2, 2))], [np.ones((2, 2))], scaling="mean")


def test_range_statistics_count_the_floor_and_ceiling_and_compare_spreads():
    from sdjax.evaluation.depth import range_statistics

    rng = np.random.default_rng(0)
    gt = [rng.uniform(3, 60, (10, 20)) for _ in range(2)]
    r = range_statistics([2 * g for g in gt], gt, (0.1, 100.0))
    assert r["at_floor"] == 0.0 and r["at_ceiling"] > 0  # 2x of up to 60 m passes the 100 m ceiling
    np.testing.assert_allclose(r["range_p95_p5"], r["gt_range_p95_p5"], rtol=1e-9)
    pred = [np.full_like(g, 0.1) for g in gt]
    pred[1][:5] = 50.0
    r = range_statistics(pred, gt, (0.1, 100.0))
    assert r["at_floor"] == 0.75 and r["at_ceiling"] == 0.0


def _ground_plane(shape=(60, 200), horizon=20, f=50.0, height=1.5):
    """The depth of a flat road below the horizon row, 0 above it (no ground truth there)."""
    rows = np.arange(shape[0], dtype=float)[:, None] + 0.5
    depth = np.where(rows > horizon + 1, f * height / np.maximum(rows - horizon, 1e-9), 0.0)
    return np.repeat(depth, shape[1], axis=1)


def test_row_prior_of_a_ground_plane_is_the_ground_plane():
    gt = _ground_plane()
    prior = row_prior([gt, gt], gt.shape)
    assert prior.shape == gt.shape and prior.dtype == np.float32
    np.testing.assert_allclose(prior[gt > 0], gt[gt > 0], rtol=1e-6)
    assert evaluate_depth([prior], [gt])["abs_rel"] == pytest.approx(0, abs=1e-6)
    # Above the horizon nothing is measured: those rows hold the nearest measured row's depth.
    top = np.flatnonzero(gt[:, 0] > 0)[0]
    np.testing.assert_allclose(prior[:top], np.broadcast_to(prior[top], prior[:top].shape), rtol=1e-6)


def test_row_prior_takes_each_rows_median_and_lines_up_other_heights():
    gt = np.zeros((4, 5))
    gt[1] = [1, 2, 3, 0, 90]  # 0: no ground truth; 90 m: beyond max_depth
    gt[3] = [10, 10, 10, 10, 10]
    prior = row_prior([gt], (4, 3))
    np.testing.assert_allclose(prior[:, 0], [2, 2, 6, 10])  # row 2 between rows 1 and 3
    assert (prior == prior[:, :1]).all()
    # A map of twice the height lines up by the fraction of its height.
    tall = np.repeat(gt, 2, axis=0)
    np.testing.assert_allclose(row_prior([tall], (4, 3)), prior)
    # Pooled over maps: the median of the values of both.
    other = np.full((4, 5), 4.0)
    assert row_prior([gt, other], (4, 1))[1, 0] == pytest.approx(np.median([1, 2, 3] + [4.0] * 5))


def test_row_prior_refuses_what_it_cannot_use():
    with pytest.raises(ValueError, match="no ground truth in"):
        row_prior([np.zeros((4, 4))], (4, 4))
    with pytest.raises(ValueError, match=r"gt_depths\[0\] must be a \[H, W\] depth map, got shape \(4,\)"):
        row_prior([np.ones(4)], (4, 4))
    with pytest.raises(ValueError, match="shape must be two positive sizes"):
        row_prior([np.ones((4, 4))], (0, 4))
