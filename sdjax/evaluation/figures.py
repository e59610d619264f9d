"""Pictures of results: a depth comparison strip and a top view of trajectories."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from matplotlib.figure import Figure

from sdjax.visual import depth_colour, error_colour, to_uint8, write_rgb


def _at_gt_size(image, pred, gt):
    """The image and prediction resized to the ground truth's size, and where it is known."""
    H, W = gt.shape
    image = cv2.resize(np.asarray(image, np.float32), (W, H), interpolation=cv2.INTER_AREA)
    pred = cv2.resize(np.asarray(pred, np.float32), (W, H), interpolation=cv2.INTER_NEAREST)
    return image, pred, gt > 0


def depth_strip(path, rows) -> Path:
    """Writes a PNG with one row per example: image | prediction | ground truth | abs-rel error.

    ``rows``: ``(image [H, W, 3] in [0, 1], pred [H, W], gt [H, W])`` triples, the
    prediction already scaled (e.g. by the median ratio); ground truth 0 where unknown
    (sparse LiDAR points are dilated so they show). The error panel maps
    ``|pred - gt| / gt`` from 0 (black) to 0.3 (yellow).
    """
    out = []
    for image, pred, gt in rows:
        image, pred, valid = _at_gt_size(image, pred, gt)
        if valid.mean() < 0.2:  # sparse LiDAR: grow each point to 3x3 so it can be seen
            grown = cv2.dilate(np.where(valid, gt, 0).astype(np.float32), np.ones((3, 3), np.uint8))
            gt, valid = grown, grown > 0
        error = np.where(valid, np.abs(pred - gt) / np.maximum(gt, 1e-6), 0)
        gt_rgb = depth_colour(gt)
        gt_rgb[~valid] = 0
        out.append(np.concatenate([to_uint8(image), depth_colour(pred), gt_rgb,
                                   error_colour(error, valid)], axis=1))
    return write_rgb(path, np.concatenate(out, axis=0))


def lidar_error_strip(path, rows, *, vmax: float = 0.3) -> Path:
    """Writes a PNG with one row per example: image | prediction | the LiDAR points' abs-rel
    error drawn on the (dimmed) image, 0 black to ``vmax`` yellow (inferno).

    ``rows``: ``(image [H, W, 3] in [0, 1], pred [H, W], gt [H, W])`` as ``depth_strip``,
    ground truth sparse (0 where no point); each point is drawn 3x3 pixels.
    """
    out = []
    for image, pred, gt in rows:
        image, pred, valid = _at_gt_size(image, pred, gt)
        error = np.where(valid, np.abs(pred - gt) / np.maximum(gt, 1e-6), 0).astype(np.float32)
        kernel = np.ones((3, 3), np.uint8)
        grown_valid = cv2.dilate(valid.astype(np.uint8), kernel) > 0
        grown_error = cv2.dilate(error, kernel)  # the worst error of a 3x3 neighbourhood shows
        drawn = (np.clip(image, 0, 1) * 0.5 * 255).astype(np.uint8)
        drawn[grown_valid] = error_colour(grown_error, grown_valid, vmax=vmax)[grown_valid]
        out.append(np.concatenate([to_uint8(image), depth_colour(pred), drawn], axis=1))
    return write_rgb(path, np.concatenate(out, axis=0))


def trajectory_plot(path, trajectories: dict[str, np.ndarray], *, title: str = "") -> Path:
    """Writes a top view (x right, z forward: KITTI's ground plane) of named ``[N, 4, 4]``
    camera-to-world trajectories; the first is drawn as the reference."""
    fig = Figure(figsize=(6, 6), dpi=110)
    ax = fig.subplots()
    for k, (name, T) in enumerate(trajectories.items()):
        xyz = np.asarray(T)[:, :3, 3]
        ax.plot(xyz[:, 0], xyz[:, 2], "k--" if k == 0 else "-", lw=1.5, label=name)
        ax.plot(xyz[:1, 0], xyz[:1, 2], "ko", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    return path
