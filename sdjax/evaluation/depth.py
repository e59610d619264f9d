"""Depth metrics of Eigen et al. (NeurIPS 2014) under the monocular protocol of the paper,
SfMLearner and Monodepth2.

Per image: the prediction is resized to the ground truth's size (the disparity is
resized, then inverted, as Monodepth2 does), pixels with ground truth in
``(min_depth, max_depth)`` inside the Garg crop are kept, the prediction is scaled by
the ratio of medians (the paper: "the ratio of the median of ground truth to the median
of the predicted depth map") and clipped to ``[min_depth, max_depth]``; the seven metrics
are computed per image and averaged over images.

Beyond the papers: the same errors restricted to each semantic class and to pixels of
moving objects, where the data has those labels (the synthetic world does). Those are
computed over all pixels of the class pooled across images (after each image's own
scaling), so small classes are not dominated by the images where they cover few pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from sdjax import semantics as sem

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
#: Garg et al.'s crop (ECCV 2016) as fractions of the image: rows, then columns.
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)
SCALINGS = ("median", "global", "none")
CROPS = ("garg", "none")


def compute_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The seven metrics on matching 1-D arrays of positive depths (metres)."""
    gt, pred = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    if gt.shape != pred.shape or gt.ndim != 1 or gt.size == 0:
        raise ValueError(f"compute_errors: expected two equal, non-empty 1-D arrays, got {gt.shape} and {pred.shape}")
    thresh = np.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": float(np.mean(np.abs(gt - pred) / gt)),
        "sq_rel": float(np.mean((gt - pred) ** 2 / gt)),
        "rmse": float(np.sqrt(np.mean((gt - pred) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def crop_mask(height: int, width: int, crop: str = "garg") -> np.ndarray:
    """``[H, W]`` bool: Garg's crop (Monodepth2's integer bounds), or everything."""
    if crop not in CROPS:
        raise ValueError(f"crop_mask: crop must be one of {CROPS}, got {crop!r}")
    mask = np.zeros((height, width), bool)
    if crop == "none":
        mask[:] = True
        return mask
    r0, r1, c0, c1 = (np.array(GARG_CROP) * [height, height, width, width]).astype(np.int32)
    mask[r0:r1, c0:c1] = True
    return mask


def resize_to(pred_depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resizes a depth map to ``shape`` through its disparity (Monodepth2's order)."""
    if pred_depth.shape == tuple(shape):
        return pred_depth
    disp = cv2.resize(1.0 / np.maximum(pred_depth, 1e-6).astype(np.float32), (shape[1], shape[0]),
                      interpolation=cv2.INTER_LINEAR)
    return 1.0 / np.maximum(disp, 1e-6)


def _valid(pred_depths, gt_depths, min_depth, max_depth, crop, gt_max_depth=None) -> list:
    """``(index, gt, pred resized to it, evaluated mask)`` per image, float64."""
    kept = []
    gt_max = max_depth if gt_max_depth is None else gt_max_depth
    for i, (pred, gt) in enumerate(zip(pred_depths, gt_depths)):
        gt = np.asarray(gt, np.float64)
        pred = resize_to(np.asarray(pred, np.float64), gt.shape)
        mask = (gt > min_depth) & (gt < gt_max) & crop_mask(*gt.shape, crop)
        if not mask.any():
            raise ValueError(f"evaluate_depth: image {i} has no ground truth in ({min_depth}, {gt_max}) m inside the crop")
        kept.append((i, gt, pred, mask))
    return kept


def _ratios(kept, scaling: str) -> np.ndarray:
    if scaling == "global":
        all_gt = np.concatenate([gt[m] for _, gt, _, m in kept])
        all_pred = np.concatenate([pred[m] for _, _, pred, m in kept])
        return np.full(len(kept), np.median(all_gt) / np.median(all_pred))
    if scaling == "none":
        return np.ones(len(kept))
    return np.array([np.median(gt[m]) / np.median(pred[m]) for _, gt, pred, m in kept])


def row_prior(gt_depths, shape: tuple[int, int], *, min_depth: float = 1e-3, max_depth: float = 80.0) -> np.ndarray:
    """A depth map that varies only with the image row: the ground plane's profile as a baseline.

    Row ``i`` of the ``[h, w]`` result is the median of every ground-truth depth in
    ``(min_depth, max_depth)`` over ``gt_depths`` whose row falls in the ``i``-th of ``h``
    equal bands of the image height (maps of other heights line up by the fraction of
    their height); rows no ground truth reaches take the nearest rows' values (linear
    between them, held at the ends). Scored with ``evaluate_depth`` (median scaling), it
    shows what a predictor that knows nothing but each row's typical depth gets: the
    clip's own LiDAR gives an oracle for such predictors, another clip's LiDAR a
    transfer of the road's profile alone (``sdjax.jobs.clips.row_prior``).

    Args:
      gt_depths: ``[H_i, W_i]`` ground-truth depth maps in metres (0 where none).
      shape: ``(h, w)`` of the result.
      min_depth, max_depth: the ground truth used, as ``evaluate_depth`` keeps it.
    """
    h, w = (int(v) for v in shape)
    if h < 1 or w < 1:
        raise ValueError(f"row_prior: shape must be two positive sizes, got {tuple(shape)}")
    bands: list[list[np.ndarray]] = [[] for _ in range(h)]
    for i, gt in enumerate(gt_depths):
        gt = np.asarray(gt, np.float64)
        if gt.ndim != 2:
            raise ValueError(f"row_prior: gt_depths[{i}] must be a [H, W] depth map, got shape {gt.shape}")
        band = np.minimum(((np.arange(gt.shape[0]) + 0.5) * h / gt.shape[0]).astype(int), h - 1)
        keep = (gt > min_depth) & (gt < max_depth)
        for r in np.flatnonzero(keep.any(axis=1)):
            bands[band[r]].append(gt[r][keep[r]])
    have = np.array([bool(b) for b in bands])
    if not have.any():
        raise ValueError(f"row_prior: no ground truth in ({min_depth}, {max_depth}) m in any of the maps given")
    profile = np.array([np.median(np.concatenate(b)) if b else np.nan for b in bands])
    rows = np.arange(h)
    profile = np.interp(rows, rows[have], profile[have])
    return np.repeat(profile[:, None], w, axis=1).astype(np.float32)


def scale_ratios(pred_depths, gt_depths, *, min_depth: float = 1e-3, max_depth: float = 80.0, crop: str = "garg",
                 scaling: str = "median", gt_max_depth: float | None = None) -> np.ndarray:
    """The ``[N]`` factors ``evaluate_depth`` multiplies each prediction by (same arguments):
    per-image ratios of medians, one ratio for the set, or ones."""
    if scaling not in SCALINGS:
        raise ValueError(f"scale_ratios: scaling must be one of {SCALINGS}, got {scaling!r}")
    return _ratios(_valid(pred_depths, gt_depths, min_depth, max_depth, crop, gt_max_depth), scaling)


def evaluate_depth(pred_depths, gt_depths, *, min_depth: float = 1e-3, max_depth: float = 80.0,
                   crop: str = "garg", scaling: str = "median", semantics=None, dynamic=None,
                   gt_max_depth: float | None = None) -> dict:
    """Scores predictions against ground truth, image by image.

    Args:
      pred_depths: ``N`` predicted depth maps (any size; resized to each ground truth).
      gt_depths: ``N`` ground-truth maps (0 where unknown).
      min_depth, max_depth: the evaluated range (the paper: 80 m cap); predictions are
        clipped to it.
      gt_max_depth: the cap on the ground truth, when it is not ``max_depth``:
        monodepth2 scores KITTI's annotated maps (``eigen_benchmark``) on every pixel with
        ground truth (``np.inf`` here, and ``crop="none"``) and still clips predictions to 80 m.
      crop: ``"garg"`` or ``"none"``.
      scaling: ``"median"`` (per image), ``"global"`` (one ratio of medians over all valid
        pixels of the set), or ``"none"`` (a prediction in metres).
      semantics: optional ``N`` label maps (trainIds, the ground truth's size) for the
        per-class breakdown.
      dynamic: optional ``N`` boolean maps of moving-object pixels.

    Returns:
      A dict of ``abs_rel`` ... ``a3``, ``images`` (N), ``scale_ratio_median`` and
      ``scale_ratio_std``, and, when given and present, ``per_class`` (class name ->
      metrics and pixels) and ``dynamic`` (metrics and pixels).
    """
    if scaling not in SCALINGS:
        raise ValueError(f"evaluate_depth: scaling must be one of {SCALINGS}, got {scaling!r}")
    if len(pred_depths) != len(gt_depths):
        raise ValueError(f"evaluate_depth: {len(pred_depths)} predictions but {len(gt_depths)} ground-truth maps")
    for name, extra in (("semantics", semantics), ("dynamic", dynamic)):
        if extra is not None and len(extra) != len(gt_depths):
            raise ValueError(f"evaluate_depth: {len(extra)} {name} maps for {len(gt_depths)} images")
    kept = _valid(pred_depths, gt_depths, min_depth, max_depth, crop, gt_max_depth)
    ratios = _ratios(kept, scaling)
    per_image, pooled_gt, pooled_pred = [], [], []
    for (i, gt, pred, mask), r in zip(kept, ratios):
        scaled = np.clip(pred * r, min_depth, max_depth)
        per_image.append(compute_errors(gt[mask], scaled[mask]))
        pooled_gt.append((i, gt, mask))
        pooled_pred.append(scaled)
    out = {k: float(np.mean([e[k] for e in per_image])) for k in METRICS}
    out.update(images=len(kept), scale_ratio_median=float(np.median(ratios)), scale_ratio_std=float(np.std(ratios)))
    if semantics is not None:
        out["per_class"] = {}
        for c, name in enumerate(sem.CLASSES):
            sel = [(gt[m & (np.asarray(semantics[i]) == c)], p[m & (np.asarray(semantics[i]) == c)])
                   for (i, gt, m), p in zip(pooled_gt, pooled_pred)]
            g = np.concatenate([s[0] for s in sel])
            if g.size:
                out["per_class"][name] = compute_errors(g, np.concatenate([s[1] for s in sel])) | {"pixels": int(g.size)}
    if dynamic is not None:
        sel = [(gt[m & np.asarray(dynamic[i], bool)], p[m & np.asarray(dynamic[i], bool)])
               for (i, gt, m), p in zip(pooled_gt, pooled_pred)]
        g = np.concatenate([s[0] for s in sel])
        if g.size:
            out["dynamic"] = compute_errors(g, np.concatenate([s[1] for s in sel])) | {"pixels": int(g.size)}
    return out


def range_statistics(pred_depths, gt_depths, depth_range: tuple[float, float], *, min_depth: float = 1e-3,
                     max_depth: float = 80.0) -> dict[str, float]:
    """Whether the predicted depth uses its range: on pixels with valid ground truth, the
    fraction of raw predictions within 2 % of the network's nearest (``at_floor``) and
    farthest (``at_ceiling``) depth, and the spread ``p95 / p5`` of the predictions
    (``range_p95_p5``) against the ground truth's (``gt_range_p95_p5``; scale-free).

    A scale trapped at the floor, or a region pushed to the ceiling, shows here even when
    median scaling hides it from the error metrics.
    """
    lo, hi = depth_range
    preds, gts = [], []
    for pred, gt in zip(pred_depths, gt_depths):
        gt = np.asarray(gt, np.float64)
        pred = resize_to(np.asarray(pred, np.float64), gt.shape)
        m = (gt > min_depth) & (gt < max_depth)
        preds.append(pred[m])
        gts.append(gt[m])
    pred, gt = np.concatenate(preds), np.concatenate(gts)
    spread = lambda x: float(np.percentile(x, 95) / np.percentile(x, 5))  # noqa: E731
    return {"at_floor": float(np.mean(pred <= lo * 1.02)), "at_ceiling": float(np.mean(pred >= hi / 1.02)),
            "range_p95_p5": spread(pred), "gt_range_p95_p5": spread(gt)}


def format_table(results: dict[str, dict], *, title: str = "") -> str:
    """A markdown table like the paper's Table 1: one row per named result."""
    lines = [f"**{title}**", ""] if title else []
    lines += ["| | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{r[k]:.3f}" for k in METRICS) + " |")
    return "\n".join(lines)
