"""Pose metrics: snippet ATE, Umeyama, the KITTI odometry errors on the real sequence 09."""

import cv2
import numpy as np
import pytest

from sdjax.data.synthetic.world import load_kitti_poses
from sdjax.evaluation import (align, ate_rmse, chain, evaluate_pose, kitti_errors, relative_poses, snippet_ate,
                              umeyama)


def _translation(x):
    T = np.eye(4)
    T[:3, 3] = x
    return T


def _yaw(angle):
    """A rotation about KITTI's vertical axis (camera y, pointing down)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.0, angle, 0.0]))[0]
    return T


GT09 = load_kitti_poses("09")  # the real KITTI ground truth (package data, CC BY-NC-SA 3.0)


def test_snippet_ate_by_hand():
    gt = np.stack([_translation([1.0, 0, 0])] * 4)
    pred = np.stack([_translation([1.0, 0, 0])] * 3 + [_translation([2.0, 0, 0])])
    # Positions 0, 1, 2, 3, 4 against 0, 1, 2, 3, 5: scale 34 / 39, errors 0, -5, -10, -15, 14 (/ 39).
    (ate,) = snippet_ate(gt, pred, 5)
    assert ate == pytest.approx(np.sqrt(25 + 100 + 225 + 196) / 39 / 5)


def test_ate_is_zero_on_itself_and_scale_invariant():
    gt_rel = relative_poses(GT09[:60])
    assert np.allclose(snippet_ate(gt_rel, gt_rel, 5), 0, atol=1e-12)
    scaled = gt_rel.copy()
    scaled[:, :3, 3] *= 0.013  # a monocular network's arbitrary scale
    assert np.allclose(snippet_ate(gt_rel, scaled, 5), 0, atol=1e-10)
    assert np.allclose(snippet_ate(gt_rel, scaled, 3), 0, atol=1e-10)
    noisy = scaled.copy()
    noisy[:, :3, 3] += np.random.default_rng(0).normal(0, 0.001, noisy[:, :3, 3].shape)
    assert snippet_ate(gt_rel, noisy, 5).mean() > 1e-3


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    R = cv2.Rodrigues(np.array([0.3, -1.2, 0.5]))[0]
    s, R_est, t = umeyama(src, 2.5 * src @ R.T + [1.0, -2.0, 3.0])
    assert s == pytest.approx(2.5) and np.allclose(R_est, R) and np.allclose(t, [1, -2, 3])


def test_trajectory_alignment():
    T = GT09[:200]
    S = _yaw(0.7) @ _translation([5.0, 1.0, -3.0])
    pred = S @ T
    pred[:, :3, 3] *= 0.1
    assert ate_rmse(align(pred, T), T) == pytest.approx(0, abs=1e-8)
    assert ate_rmse(align(pred, T, method="se3"), T) > 1.0
    assert ate_rmse(pred, T) > 10


def _segments(gt, lengths=range(100, 900, 100), step=10):
    """The devkit's segments, written out the way its C++ loops are."""
    dist = [0.0]
    for i in range(1, len(gt)):
        dist.append(dist[-1] + float(np.linalg.norm(gt[i, :3, 3] - gt[i - 1, :3, 3])))
    out = []
    for first in range(0, len(gt), step):
        for length in lengths:
            last = next((i for i in range(first, len(gt)) if dist[i] > dist[first] + length), None)
            if last is not None:
                out.append((first, last, length))
    return out


def test_kitti_errors_with_injected_drift_on_sequence_09():
    gt = GT09
    segments = _segments(gt)
    assert len(segments) > 500
    t, r, n = kitti_errors(gt, gt)
    assert (t, r, n) == (pytest.approx(0, abs=1e-6), pytest.approx(0, abs=1e-4), len(segments))
    # A heading drift of delta per frame about the world's vertical axis: the relative
    # rotation over a segment from f to l is off by exactly (l - f) delta (a conjugated
    # rotation keeps its angle), so r_err = delta (l - f) / length per segment.
    delta = 1e-4
    drifted = np.stack([_yaw(i * delta) @ T for i, T in enumerate(gt)])
    expected_r = np.degrees(np.mean([delta * (l - f) / length for f, l, length in segments])) * 100
    _, r, _ = kitti_errors(gt, drifted)
    assert r == pytest.approx(expected_r, rel=1e-6)
    # A scale error s in every translation: the error over a segment is (1 - s) times its
    # relative translation, so t_err = |1 - s| |t_fl| / length.
    s = 0.9
    scaled = gt.copy()
    scaled[:, :3, 3] *= s
    expected_t = 100 * np.mean([abs(1 - s) * np.linalg.norm((np.linalg.inv(gt[f]) @ gt[l])[:3, 3]) / length
                                for f, l, length in segments])
    t, r, _ = kitti_errors(gt, scaled)
    assert t == pytest.approx(expected_t, rel=1e-6) and r == pytest.approx(0, abs=1e-4)
    # A Sim(3) alignment undoes the scale: the evaluation of the chained pairs sees none.
    rel = relative_poses(scaled)
    res = evaluate_pose(gt, rel)
    assert res["t_err"] == pytest.approx(0, abs=1e-6) and res["ate_rmse"] == pytest.approx(0, abs=1e-6)
    assert res["ate_5_mean"] == pytest.approx(0, abs=1e-9) and res["frames"] == len(gt)


def test_evaluate_pose_counts_must_match():
    with pytest.raises(ValueError, match=r"9 predicted pair poses for 12 ground-truth poses \(expected 11"):
        evaluate_pose(GT09[:12], relative_poses(GT09[:10]))


def test_chain_inverts_relative_poses():
    T = GT09[:30]
    np.testing.assert_allclose(T[0] @ chain(relative_poses(T)), T, atol=1e-9)


def test_translation_angles_are_scale_free_and_see_a_sideways_motion():
    from sdjax.evaluation.pose import translation_angles

    gt = np.stack([_translation([0.0, 0.0, 1.0]), _translation([0.1, 0.0, 1.0])])
    np.testing.assert_allclose(translation_angles(gt, gt), 0.0, atol=1e-6)
    scaled = gt.copy()
    scaled[:, :3, 3] *= 0.01
    np.testing.assert_allclose(translation_angles(gt, scaled), 0.0, atol=1e-5)
    side = np.stack([_translation([1.0, 0.0, 0.0])] * 2)
    np.testing.assert_allclose(translation_angles(gt, side), [90.0, np.degrees(np.arctan2(1.0, 0.1))], atol=1e-6)
    assert np.isnan(translation_angles(np.stack([np.eye(4)]), side[:1]))[0]
    T_w_c = chain(gt[[0] * 5])
    r = evaluate_pose(T_w_c, side[[0] * 5])
    assert r["t_angle_mean"] == pytest.approx(90.0)


def test_a_prediction_that_never_moves_has_no_translation_direction_and_no_warning():
    """A pose net stuck at the identity: every pair's angle is undefined, so the direction
    error is NaN, said without numpy's empty-slice warnings."""
    import warnings

    gt_rel = relative_poses(GT09[:12])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = evaluate_pose(GT09[:12], np.broadcast_to(np.eye(4), gt_rel.shape).copy())
    assert np.isnan(r["t_angle_mean"]) and np.isnan(r["t_angle_median"])
    assert np.isfinite(r["ate_5_mean"])


def test_rotation_gain_is_the_share_of_the_true_rotation():
    from sdjax.evaluation import mean_odometry, rotation_gain

    # Real turns: 40 pairs of sequence 09 around its first sharp bend.
    gt_rel = relative_poses(GT09[0:41])
    assert rotation_gain(gt_rel, gt_rel) == pytest.approx(1.0)
    straight = gt_rel.copy()
    straight[:, :3, :3] = np.eye(3)  # the right translations, no rotation: drives through the turns
    assert rotation_gain(gt_rel, straight) == pytest.approx(0.0, abs=1e-12)
    half = gt_rel.copy()
    half[:, :3, :3] = [cv2.Rodrigues(cv2.Rodrigues(R)[0] * 0.5)[0] for R in gt_rel[:, :3, :3]]
    assert rotation_gain(gt_rel, half) == pytest.approx(0.5, rel=1e-6)
    mirrored = gt_rel.copy()
    mirrored[:, :3, :3] = np.transpose(gt_rel[:, :3, :3], (0, 2, 1))  # every turn the other way
    assert rotation_gain(gt_rel, mirrored) == pytest.approx(-1.0)
    # A circle at a constant rate: Mean Odom. has all of its rotation.
    circle = chain(np.stack([_yaw(0.01) @ _translation([0.0, 0.0, 1.0])] * 20))
    assert rotation_gain(relative_poses(circle), mean_odometry(circle)) == pytest.approx(1.0)
    assert np.isnan(rotation_gain(relative_poses(chain(np.stack([_translation([0.0, 0.0, 1.0])] * 5))), straight[:5]))
    r = evaluate_pose(GT09[0:41], half)
    assert r["rotation_gain"] == pytest.approx(0.5, rel=1e-6)


def test_sideways_coupling_recovers_a_known_swing_into_the_turn():
    from sdjax.evaluation import sideways_coupling, yaw_degrees

    gt_rel = relative_poses(GT09[0:81])  # real turns and KITTI's own travel into them
    assert yaw_degrees(_yaw(np.radians(2.0))) == pytest.approx(2.0)  # turning right (+y down) is positive
    right = sideways_coupling(gt_rel, gt_rel)
    assert right["pairs"] == 80 and right["error_std"] == pytest.approx(0.0, abs=1e-9)
    # A prediction that turns about 0.7 times as much and swings its travel 3 deg per deg of
    # the true yaw and 5 per deg of its yaw error, 0.5 deg off: the fit gives back 3, 5, 0.5.
    pred = gt_rel.copy()
    yaw, side = yaw_degrees(gt_rel), np.degrees(np.arctan2(gt_rel[:, 0, 3], np.abs(gt_rel[:, 2, 3])))
    for k in range(len(pred)):
        yaw_error = -0.3 * yaw[k] + 0.2 * np.sin(1.7 * k)
        pred[k, :3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(yaw[k] + yaw_error), 0.0]))[0]
        a = np.radians(side[k] + 3.0 * yaw[k] + 5.0 * yaw_error + 0.5 + 0.1 * (-1) ** k)
        n = np.linalg.norm(gt_rel[k, [0, 2], 3])
        pred[k, [0, 2], 3] = n * np.sin(a), n * np.cos(a)
    fit = sideways_coupling(gt_rel, pred)
    assert fit["per_true_yaw"] == pytest.approx(3.0, abs=0.05) and fit["per_yaw_error"] == pytest.approx(5.0, abs=0.1)
    assert fit["offset"] == pytest.approx(0.5, abs=0.05) and fit["residual_std"] == pytest.approx(0.1, abs=0.02)
    # A straight drive cannot tell the two apart.
    straight = relative_poses(chain(np.stack([_translation([0.0, 0.0, 1.0])] * 8)))
    assert np.isnan(sideways_coupling(straight, straight)["per_true_yaw"])


def test_evaluate_pose_refuses_what_it_cannot_score():
    with pytest.raises(ValueError, match="4 poses; at least 5"):
        evaluate_pose(GT09[:4], relative_poses(GT09[:4]))
    still = np.repeat(np.eye(4)[None], 8, axis=0)
    with pytest.raises(ValueError, match="the ground truth does not move"):
        evaluate_pose(still, relative_poses(GT09[:8]))  # scored, it would be a perfect 0


def test_motion_statistics_of_a_known_drive():
    from sdjax.evaluation import motion_statistics

    # 1 m/frame for 8 frames turning 2 degrees a frame, then 2 stopped frames.
    yaw = np.radians(2.0)
    steps = [np.eye(4) for _ in range(10)]
    for k in range(8):
        steps[k] = np.eye(4)
        steps[k][[0, 0, 2, 2], [0, 2, 0, 2]] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
        steps[k][2, 3] = 1.0
    T = [np.eye(4)]
    for step in steps:
        T.append(T[-1] @ step)
    stats = motion_statistics(np.stack(T))
    assert stats["pairs"] == 10
    np.testing.assert_allclose(stats["speed_mean"], 0.8)
    np.testing.assert_allclose(stats["speed_std"], 0.4)
    np.testing.assert_allclose(stats["stopped_share"], 0.2)
    np.testing.assert_allclose([stats["yaw_rate_p50"], stats["yaw_rate_p99"]], [2.0, 2.0], atol=1e-9)
    assert stats["off_axis_p99"] == pytest.approx(0.0, abs=1e-9)  # straight along the optical axis
    # Travelling 1 deg below, then 1 deg above the axis, about a 2-deg mounting angle.
    bumpy = [np.eye(4)]
    for k in range(10):
        step = np.eye(4)
        step[1:3, 3] = np.sin(np.radians(2.0 + (-1) ** k)), np.cos(np.radians(2.0 + (-1) ** k))
        bumpy.append(bumpy[-1] @ step)
    assert motion_statistics(np.stack(bumpy))["off_axis_p99"] == pytest.approx(1.0)
    assert np.isnan(motion_statistics(np.tile(np.eye(4), (3, 1, 1)))["off_axis_p99"])  # never moves
    pooled = motion_statistics([np.stack(T), np.stack(T[:3])])
    assert pooled["pairs"] == 12 and pooled["stopped_share"] == pytest.approx(2 / 12)
    with pytest.raises(ValueError, match="trajectory 1: expected poses"):
        motion_statistics([np.stack(T), np.eye(4)[None]])
    with pytest.raises(ValueError, match="not all finite"):
        motion_statistics(np.full((3, 4, 4), np.nan))


def test_the_table_says_why_kittis_errors_are_missing_on_a_short_drive():
    from sdjax.evaluation.pose import format_table
    short = GT09[:60]  # about 60 m: no 100 m segment
    assert np.linalg.norm(short[-1, :3, 3] - short[0, :3, 3]) < 100
    long_ = evaluate_pose(GT09[:200], relative_poses(GT09[:200]))
    table = format_table({"long": long_, "short": evaluate_pose(short, relative_poses(short))})
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in table.splitlines() if line.startswith("| ")}
    assert rows["short"][4:6] == ["n/a", "n/a"] and rows["long"][4] == f"{long_['t_err']:.2f}"
    assert "nan" not in table and "n/a: KITTI's t_err and r_err need a trajectory of at least 100 m" in table
    assert "n/a" not in format_table({"long": long_})


def test_mean_odom_over_the_training_sequences_is_the_papers_table_2_row():
    from sdjax.evaluation import mean_odometry

    # The paper's (and SfMLearner's) "dataset mean of car motion": KITTI 00-08's ground truth.
    train = [load_kitti_poses(f"{i:02d}") for i in range(9)]
    r09 = evaluate_pose(GT09, mean_odometry(GT09, over=train))
    assert (round(r09["ate_5_mean"], 3), round(r09["ate_5_std"], 3)) == (0.032, 0.026)  # Table 2, as printed
    gt10 = load_kitti_poses("10")
    r10 = evaluate_pose(gt10, mean_odometry(gt10, over=train))
    # Printed 0.028 +- 0.023: the spread agrees, the mean does not (said in the docstring).
    assert (round(r10["ate_5_mean"], 3), round(r10["ate_5_std"], 3)) == (0.024, 0.023)
    # The default averages the scored trajectory's own pairs: on 09 a stronger baseline per
    # 150-frame drive, as the synthetic held-out drives are.
    own = np.mean([evaluate_pose(GT09[s:s + 150], mean_odometry(GT09[s:s + 150]))["ate_5_mean"]
                   for s in range(0, 1500, 150)])
    paper = np.mean([evaluate_pose(GT09[s:s + 150], mean_odometry(GT09[s:s + 150], over=train))["ate_5_mean"]
                     for s in range(0, 1500, 150)])
    assert own < 0.8 * paper


def test_mean_odom_pools_the_pairs_it_is_given_and_refuses_bad_poses():
    from sdjax.evaluation import mean_odometry

    slow = chain(np.stack([_translation([0.0, 0.0, 0.5])] * 9))
    fast = chain(np.stack([_translation([0.0, 0.0, 1.5])] * 3))
    M = mean_odometry(slow, over=[slow, fast])
    assert M.shape == (9, 4, 4)
    assert M[0, 2, 3] == pytest.approx((9 * 0.5 + 3 * 1.5) / 12)
    np.testing.assert_allclose(mean_odometry(slow), mean_odometry(slow, over=slow))
    with pytest.raises(ValueError, match=r"over 1: expected poses \[N >= 2, 4, 4\], got shape \(4, 4\)"):
        mean_odometry(slow, over=[slow, np.eye(4)])
    bad = fast.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"over 0: the poses are not all finite"):
        mean_odometry(slow, over=[bad])
    with pytest.raises(ValueError, match=r"T_w_c \[N >= 2, 4, 4\].*\(1, 4, 4\)"):
        mean_odometry(slow[:1])


def test_ate_parts_find_the_one_wrong_part_of_a_prediction():
    from sdjax.evaluation import ate_parts

    gt_rel = relative_poses(GT09[0:41])  # real turns, real speed changes
    tilt = _yaw(np.radians(3.0))[:3, :3]
    parts = {"direction": gt_rel.copy(), "length": gt_rel.copy(), "rotation": gt_rel.copy()}
    parts["direction"][:, :3, 3] = gt_rel[:, :3, 3] @ tilt.T  # travels 3 deg to the side
    parts["length"][:, :3, 3] *= np.linspace(0.6, 1.4, len(gt_rel))[:, None]  # a drifting scale
    parts["rotation"][:, :3, :3] = np.eye(3)  # drives straight through the turns
    for wrong, pred in parts.items():
        r = ate_parts(gt_rel, pred)
        assert r["prediction"] > 1e-3, wrong
        assert r[f"true {wrong}"] == pytest.approx(0.0, abs=1e-9), (wrong, r)
        assert all(r[k] > 1e-4 for k in ("true rotation", "true direction", "true length") if k != f"true {wrong}"), r
        assert r["prediction"] == pytest.approx(np.mean(snippet_ate(gt_rel, pred, 5)))
    # A pair standing still keeps a defined result (no division by a zero length).
    still = gt_rel.copy()
    still[3, :3, 3] = 0.0
    assert np.isfinite(list(ate_parts(gt_rel, still).values())).all()
    with pytest.raises(ValueError, match=r"ate_parts: expected two \[N, 4, 4\] pair poses, got \(40, 4, 4\) and \(39, 4, 4\)"):
        ate_parts(gt_rel, gt_rel[1:])
