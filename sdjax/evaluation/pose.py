"""Pose metrics: SfMLearner's snippet ATE (the paper's Table 2), the full trajectory's
ATE after Umeyama Sim(3) alignment, and the KITTI odometry errors.

Poses are camera-to-world ``T_w_c [N, 4, 4]`` (KITTI's pose files); the pose network's
outputs are the adjacent-pair transforms ``T_i_j`` with ``j = i + 1`` (frame ``i+1`` into
frame ``i``), chained into a trajectory by ``chain``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.geometry.se3 import so3_exp, so3_log

LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)  # KITTI odometry segment lengths (m)
ALIGNMENTS = ("sim3", "se3", "none")


def relative_poses(T_w_c: np.ndarray) -> np.ndarray:
    """``[N, 4, 4]`` -> ``[N - 1, 4, 4]``: ``T_i_{i+1} = inv(T_w_i) T_w_{i+1}``."""
    T = np.asarray(T_w_c, np.float64)
    return np.linalg.inv(T[:-1]) @ T[1:]


def chain(T_rel: np.ndarray) -> np.ndarray:
    """``[M, 4, 4]`` adjacent-pair transforms -> ``[M + 1, 4, 4]`` poses, the first the identity."""
    out = [np.eye(4)]
    for T in np.asarray(T_rel, np.float64):
        out.append(out[-1] @ T)
    return np.stack(out)


def snippet_ate(gt_rel: np.ndarray, pred_rel: np.ndarray, length: int) -> np.ndarray:
    """SfMLearner's ATE of every ``length``-frame snippet (as Monodepth2's ``evaluate_pose``).

    Each snippet's positions, chained from its ``length - 1`` pair transforms with its first
    frame at the origin, are aligned at the first frame and scaled by the least-squares
    factor; the error is SfMLearner's ``sqrt(sum |e|^2) / length`` (not an RMSE over
    frames: their formula, kept so the numbers compare). Only full snippets are scored.
    """
    gt_rel, pred_rel = np.asarray(gt_rel, np.float64), np.asarray(pred_rel, np.float64)
    if gt_rel.shape != pred_rel.shape:
        raise ValueError(f"snippet_ate: {len(pred_rel)} predicted pair poses but {len(gt_rel)} ground-truth ones")
    if len(gt_rel) < length - 1:
        raise ValueError(f"snippet_ate: {len(gt_rel) + 1} frames are too few for {length}-frame snippets")
    out = []
    for i in range(len(gt_rel) - length + 2):
        gt = chain(gt_rel[i : i + length - 1])[:, :3, 3]
        pred = chain(pred_rel[i : i + length - 1])[:, :3, 3]
        pred = pred + (gt[0] - pred[0])
        denom = np.sum(pred**2)
        scale = np.sum(gt * pred) / denom if denom > 0 else 0.0
        out.append(np.sqrt(np.sum((pred * scale - gt) ** 2)) / length)
    return np.array(out)


def umeyama(src: np.ndarray, dst: np.ndarray, *, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, R, t)`` minimising ``sum |dst - (s R src + t)|^2`` (Umeyama, TPAMI 1991).

    ``src, dst``: ``[N, 3]``. Without scale, ``s = 1`` (the SE(3) alignment).
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, d, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    var = np.mean(np.sum(xs**2, axis=1))
    s = float(np.trace(np.diag(d) @ S) / var) if with_scale and var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def align(pred_T_w_c: np.ndarray, gt_T_w_c: np.ndarray, *, method: str = "sim3") -> np.ndarray:
    """The predicted trajectory mapped onto the ground truth's by the similarity (``sim3``)
    or rigid motion (``se3``) that best fits the positions, or unchanged (``none``)."""
    if method not in ALIGNMENTS:
        raise ValueError(f"align: method must be one of {ALIGNMENTS}, got {method!r}")
    pred = np.asarray(pred_T_w_c, np.float64).copy()
    if method == "none":
        return pred
    s, R, t = umeyama(pred[:, :3, 3], gt_T_w_c[:, :3, 3], with_scale=method == "sim3")
    pred[:, :3, 3] = s * pred[:, :3, 3] @ R.T + t
    pred[:, :3, :3] = R @ pred[:, :3, :3]
    return pred


def ate_rmse(pred_T_w_c: np.ndarray, gt_T_w_c: np.ndarray) -> float:
    """Root-mean-square position error (metres) of two (aligned) trajectories."""
    e = np.asarray(pred_T_w_c)[:, :3, 3] - np.asarray(gt_T_w_c)[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def kitti_errors(gt_T_w_c: np.ndarray, pred_T_w_c: np.ndarray, *, lengths=LENGTHS, step: int = 10):
    """The KITTI odometry devkit's errors (``evaluate_odometry.cpp``).

    For every 10th first frame and each segment length, the last frame is the first whose
    travelled distance (on the ground truth) exceeds the length; the error of the relative
    motion over the segment, ``inv(inv(P_f) P_l) inv(G_f) G_l``, gives a translation and a
    rotation error per metre. Returns ``(t_err, r_err, segments)``: translation in percent,
    rotation in degrees per 100 m, averaged over all segments (NaN when the trajectory is
    shorter than the shortest length).
    """
    gt, pred = np.asarray(gt_T_w_c, np.float64), np.asarray(pred_T_w_c, np.float64)
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1))])
    t_errs, r_errs = [], []
    for first in range(0, len(gt), step):
        for length in lengths:
            beyond = np.nonzero(dist[first:] > dist[first] + length)[0]
            if not beyond.size:
                continue
            last = first + int(beyond[0])
            delta_gt = np.linalg.inv(gt[first]) @ gt[last]
            delta_pred = np.linalg.inv(pred[first]) @ pred[last]
            err = np.linalg.inv(delta_pred) @ delta_gt
            cos = np.clip(0.5 * (np.trace(err[:3, :3]) - 1.0), -1.0, 1.0)
            r_errs.append(np.arccos(cos) / length)
            t_errs.append(np.linalg.norm(err[:3, 3]) / length)
    if not t_errs:
        return float("nan"), float("nan"), 0
    return float(np.mean(t_errs) * 100), float(np.degrees(np.mean(r_errs)) * 100), len(t_errs)


def translation_angles(gt_rel: np.ndarray, pred_rel: np.ndarray) -> np.ndarray:
    """Degrees between the predicted and the true translation of each adjacent pair.

    Scale-free, so it separates a wrong *direction* (the sideways basin of a monocular
    pose net) from the unknown scale. Pairs with no true motion give NaN.
    """
    a, b = np.asarray(gt_rel)[:, :3, 3], np.asarray(pred_rel)[:, :3, 3]
    n = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(n > 0, np.sum(a * b, axis=-1) / n, np.nan)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def rotation_gain(gt_rel: np.ndarray, pred_rel: np.ndarray) -> float:
    """How much of the true frame-to-frame rotation the prediction has: the least-squares
    factor ``g`` in ``w_pred ~ g w_gt`` over the adjacent pairs' rotation vectors
    (``so3_log``, radians), ``sum(w_pred . w_gt) / sum(|w_gt|^2)``.

    1 is the true rotation, 0 a pose net that predicts none (or none correlated with the
    truth: it then drives straight through the turns, which the trajectory ATE and r_err
    show only as a total), 2 twice the rotation. Rotation needs no scale, so the factor
    is that of the raw prediction. NaN where the truth does not rotate (below 1e-9 rad in
    all).
    """
    gt_rel, pred_rel = np.asarray(gt_rel, np.float64), np.asarray(pred_rel, np.float64)
    with jax.enable_x64(True):
        w_gt, w_pred = (np.asarray(jax.vmap(so3_log)(jnp.asarray(T[:, :3, :3], jnp.float64))) for T in (gt_rel, pred_rel))
    norm = float(np.sum(w_gt * w_gt))
    return float(np.sum(w_pred * w_gt) / norm) if norm > 1e-18 else float("nan")


#: ``ate_parts``' keys: the prediction, then each part of it replaced by the truth.
ATE_PARTS = ("prediction", "true rotation", "true direction", "true length")


def ate_parts(gt_rel: np.ndarray, pred_rel: np.ndarray, *, length: int = 5) -> dict[str, float]:
    """Which part of a pose prediction its snippet ATE comes from: the mean ``length``-frame
    ``snippet_ate`` of the prediction, and of the prediction with one part of every pair
    ``[N, 4, 4]`` replaced by the truth: its rotation (``"true rotation"``), its
    translation's direction at the predicted length (``"true direction"``), its
    translation's length in the predicted direction (``"true length"``). The part whose
    truth lowers the ATE most is what keeps the prediction from the truth; a prediction
    right but for one part scores 0 with that part true. Where a direction is undefined (a
    translation of length 0), ``"true direction"`` keeps the predicted translation and
    ``"true length"`` takes the true one.
    """
    gt_rel, pred_rel = np.asarray(gt_rel, np.float64), np.asarray(pred_rel, np.float64)
    if gt_rel.shape != pred_rel.shape or gt_rel.ndim != 3 or gt_rel.shape[1:] != (4, 4):
        raise ValueError(f"ate_parts: expected two [N, 4, 4] pair poses, got {gt_rel.shape} and {pred_rel.shape}")
    t_gt, t_pred = gt_rel[:, :3, 3], pred_rel[:, :3, 3]
    n_gt, n_pred = (np.linalg.norm(t, axis=1, keepdims=True) for t in (t_gt, t_pred))
    both = (n_gt > 0) & (n_pred > 0)
    safe = lambda n: np.where(n > 0, n, 1.0)  # noqa: E731
    variants = {"prediction": pred_rel, "true rotation": pred_rel.copy(), "true direction": pred_rel.copy(),
                "true length": pred_rel.copy()}
    variants["true rotation"][:, :3, :3] = gt_rel[:, :3, :3]
    variants["true direction"][:, :3, 3] = np.where(both, t_gt / safe(n_gt) * n_pred, t_pred)
    variants["true length"][:, :3, 3] = np.where(both, t_pred / safe(n_pred) * n_gt, t_gt)
    return {key: float(np.mean(snippet_ate(gt_rel, v, length))) for key, v in variants.items()}


#: Below this many metres per frame a frame counts as stopped (KITTI drives at ~1 m/frame).
STOPPED_M_PER_FRAME = 0.1


def yaw_degrees(T_rel: np.ndarray) -> np.ndarray:
    """``[..., 4, 4]`` transforms -> ``[...]`` their signed rotation about the camera's
    vertical axis (y down), degrees."""
    T_rel = np.asarray(T_rel, np.float64)
    return np.degrees(np.arctan2(T_rel[..., 0, 2], T_rel[..., 2, 2]))


def sideways_coupling(gt_rel: np.ndarray, pred_rel: np.ndarray) -> dict:
    """Where a prediction's sideways travel goes wrong, over the adjacent pairs ``[N, 4, 4]``
    where the camera moves (at least ``STOPPED_M_PER_FRAME``): the least-squares fit

        sideways error = a * true yaw + b * yaw error + c  (degrees; the error predicted - true)

    of the translation's horizontal angle off the optical axis (``atan2(t_x, |t_z|)``) on
    the true yaw and the prediction's yaw error (``yaw_degrees``).

    ``per_true_yaw`` (a): sideways error per degree of the true turn at the right rotation
    (a net that swings its travel into or out of the turn); ``per_yaw_error`` (b): per
    degree of yaw error, the trade of rotation for sideways travel that the flow of a
    distant scene allows; ``offset`` (c); ``residual_std``, what the three leave of the
    error's ``error_std``. A camera ahead of the car's rear axle truly travels into the
    turn (KITTI: about 1.6-2 times the yaw): the fit is of the error, not of the travel.
    NaN coefficients where the true yaw and the yaw error do not span the fit (no turn).
    """
    gt_rel, pred_rel = np.asarray(gt_rel, np.float64), np.asarray(pred_rel, np.float64)
    moving = np.linalg.norm(gt_rel[:, :3, 3], axis=1) >= STOPPED_M_PER_FRAME
    side = lambda T: np.degrees(np.arctan2(T[:, 0, 3], np.abs(T[:, 2, 3])))  # noqa: E731
    gt, pred = gt_rel[moving], pred_rel[moving]
    error, yaw = side(pred) - side(gt), yaw_degrees(gt)
    A = np.stack([yaw, yaw_degrees(pred) - yaw, np.ones_like(yaw)], axis=1)
    out = {"pairs": int(moving.sum()), "error_std": float(error.std()) if len(error) else float("nan")}
    if len(error) < 4 or np.linalg.matrix_rank(A) < 3:
        return out | dict.fromkeys(("per_true_yaw", "per_yaw_error", "offset", "residual_std"), float("nan"))
    coef = np.linalg.lstsq(A, error, rcond=None)[0]
    return out | {"per_true_yaw": float(coef[0]), "per_yaw_error": float(coef[1]), "offset": float(coef[2]),
                  "residual_std": float(np.std(error - A @ coef))}


#: The fewest poses a trajectory is scored on: one snippet of the paper's 5-frame ATE.
MIN_POSES = 5


def evaluate_pose(gt_T_w_c: np.ndarray, pred_rel: np.ndarray, *, alignment: str = "sim3") -> dict:
    """All the pose numbers of one sequence from the predicted adjacent-pair transforms.

    Returns ``ate_5_mean/std`` and ``ate_3_mean/std`` (snippets), ``ate_rmse`` (the chained
    trajectory after ``alignment``), ``t_err`` (%) and ``r_err`` (deg/100 m), ``segments``,
    ``t_angle_mean`` / ``t_angle_median`` (degrees between predicted and true pair
    translations, ``translation_angles``), ``rotation_gain`` (the share of the true rotation
    the prediction has, ``rotation_gain``), ``frames`` and the aligned trajectory under
    ``"trajectory"`` (``[N, 4, 4]``).
    """
    gt = np.asarray(gt_T_w_c, np.float64)
    pred_rel = np.asarray(pred_rel, np.float64)
    if len(pred_rel) != len(gt) - 1:
        raise ValueError(f"evaluate_pose: {len(pred_rel)} predicted pair poses for {len(gt)} ground-truth poses "
                         f"(expected {len(gt) - 1}: one per adjacent pair)")
    if len(gt) < MIN_POSES:
        raise ValueError(f"evaluate_pose: {len(gt)} poses; at least {MIN_POSES} are needed (one 5-frame snippet)")
    path_length = float(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum())
    if path_length < 1e-6:
        raise ValueError(f"evaluate_pose: the ground truth does not move (path length {path_length:.2g} m over "
                         f"{len(gt)} poses); a scale-aligned ATE is 0 for any prediction there, so it scores nothing")
    gt_rel = relative_poses(gt)
    out = {}
    for n in (5, 3):
        ates = snippet_ate(gt_rel, pred_rel, n) if len(gt) >= n else np.array([np.nan])
        out[f"ate_{n}_mean"], out[f"ate_{n}_std"] = float(np.mean(ates)), float(np.std(ates))
    angles = translation_angles(gt_rel, pred_rel)
    angles = angles[np.isfinite(angles)]  # pairs where either does not move have no direction
    out["t_angle_mean"], out["t_angle_median"] = ((float(np.mean(angles)), float(np.median(angles))) if angles.size
                                                  else (float("nan"), float("nan")))
    out["rotation_gain"] = rotation_gain(gt_rel, pred_rel)
    pred = align(gt[0] @ chain(pred_rel), gt, method=alignment)
    out["ate_rmse"] = ate_rmse(pred, gt)
    out["t_err"], out["r_err"], out["segments"] = kitti_errors(gt, pred)
    out["frames"] = len(gt)
    out["trajectory"] = pred
    return out


def _pooled_pairs(trajectories, what: str) -> np.ndarray:
    """One ``T_w_c [N, 4, 4]`` or a list of them -> their adjacent-pair transforms, pooled
    (``[sum(N - 1), 4, 4]``); each checked (shape, N >= 2, finite), an error naming
    ``what`` and the trajectory's index."""
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 3:
        trajectories = [trajectories]
    rels = []
    for k, T in enumerate(trajectories):
        T = np.asarray(T, np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) < 2:
            raise ValueError(f"{what} {k}: expected poses [N >= 2, 4, 4], got shape {T.shape}")
        if not np.isfinite(T).all():
            raise ValueError(f"{what} {k}: the poses are not all finite")
        rels.append(relative_poses(T))
    if not rels:
        raise ValueError(f"{what}: none given")
    return np.concatenate(rels)


def mean_odometry(T_w_c: np.ndarray, *, over=None) -> np.ndarray:
    """The "Mean Odom." baseline for a ground-truth trajectory ``T_w_c [N, 4, 4]``:
    ``[N - 1, 4, 4]`` adjacent-pair transforms, every one the same mean ground-truth pair
    motion (translation and rotation vector averaged), in float64.

    ``over``: the trajectories (one ``[M, 4, 4]`` or a list) whose pairs, pooled, give that
    mean. The paper (and SfMLearner before it) uses "the dataset mean of car motion": over
    the training sequences' ground truth, KITTI 00-08, that reproduces its Table 2 row on
    sequence 09 to the digits printed (0.032 +- 0.026 m; 10: 0.024 +- 0.023 m against the
    printed 0.028 +- 0.023; tested). ``None`` (the default, sdjax's "Mean Odom."): the
    scored trajectory's own pairs, a baseline that knows each drive's mean speed, heading
    change and mounting direction: the stronger one on a drive that keeps turning one way
    (real 150-frame cuts of 09: 0.025 m against the training mean's 0.031; tested), not on
    every set of drives.
    """
    T_w_c = np.asarray(T_w_c, np.float64)
    if T_w_c.ndim != 3 or T_w_c.shape[1:] != (4, 4) or len(T_w_c) < 2:
        raise ValueError(f"mean_odometry: expected poses T_w_c [N >= 2, 4, 4], got shape {T_w_c.shape}")
    rel = _pooled_pairs([T_w_c] if over is None else over, "mean_odometry: over")
    T = np.eye(4)
    T[:3, 3] = rel[:, :3, 3].mean(0)
    with jax.enable_x64(True):
        w = jax.vmap(so3_log)(jnp.asarray(rel[:, :3, :3], jnp.float64)).mean(0)
        T[:3, :3] = np.asarray(so3_exp(w))
    return np.repeat(T[None], len(T_w_c) - 1, axis=0)


def motion_statistics(trajectories) -> dict:
    """How trajectories move, frame to frame: one ``T_w_c [N, 4, 4]`` (N >= 2) or a list of
    them, their frame pairs pooled. The speed (metres per frame) mean and std, the share of
    frames below ``STOPPED_M_PER_FRAME``, and the 50th, 90th and 99th percentiles of the yaw
    rate (degrees per frame, unsigned: the rotation about the camera's vertical axis, y
    down); and ``off_axis_p99``, the 99th percentile of how far the camera travels above or
    below its usual direction (each moving pair's translation's vertical angle in the
    camera frame, about their median: a camera on a car travels along its mounting angle;
    nan without a moving pair)."""
    rel = _pooled_pairs(trajectories, "motion_statistics: trajectory")
    speed = np.linalg.norm(rel[:, :3, 3], axis=1)
    yaw = np.abs(yaw_degrees(rel))
    p50, p90, p99 = np.percentile(yaw, [50, 90, 99])
    t = rel[speed >= STOPPED_M_PER_FRAME, :3, 3]
    vertical = np.degrees(np.arctan2(t[:, 1], np.abs(t[:, 2])))
    off_axis = float(np.percentile(np.abs(vertical - np.median(vertical)), 99)) if len(t) else float("nan")
    return {"pairs": len(rel), "speed_mean": float(speed.mean()), "speed_std": float(speed.std()),
            "stopped_share": float((speed < STOPPED_M_PER_FRAME).mean()), "yaw_rate_p50": float(p50),
            "yaw_rate_p90": float(p90), "yaw_rate_p99": float(p99), "off_axis_p99": off_axis}


def format_table(results: dict[str, dict]) -> str:
    """A markdown table like the paper's Table 2 (plus the trajectory errors). KITTI's
    ``t_err`` and ``r_err`` are ``n/a`` for a trajectory shorter than its shortest segment
    (and for a mean over such a row), with a line below the table that says so."""
    lines = ["| sequence | ATE 5-frame (m) | ATE 3-frame (m) | trajectory ATE (m) | t_err (%) | r_err (deg/100 m) "
             "| translation direction error (deg) | rotation gain |",
             "|---|---|---|---|---|---|---|---|"]
    kitti = lambda v: f"{v:.2f}" if np.isfinite(v) else "n/a"  # noqa: E731
    for name, r in results.items():
        lines.append(f"| {name} | {r['ate_5_mean']:.4f} ± {r['ate_5_std']:.4f} | {r['ate_3_mean']:.4f} ± "
                     f"{r['ate_3_std']:.4f} | {r['ate_rmse']:.3f} | {kitti(r['t_err'])} | {kitti(r['r_err'])} | "
                     f"{r.get('t_angle_mean', float('nan')):.1f} | {r.get('rotation_gain', float('nan')):.2f} |")
    if not all(np.isfinite(r["t_err"]) and np.isfinite(r["r_err"]) for r in results.values()):
        lines += ["", f"n/a: KITTI's t_err and r_err need a trajectory of at least {LENGTHS[0]} m (its shortest "
                      "segment); a mean over drives has them only where every drive does."]
    return "\n".join(lines)
