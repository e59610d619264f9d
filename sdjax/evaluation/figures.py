"""Pictures of results: a depth comparison strip and a top view of trajectories."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sdjax.data.synthetic.preview import depth_colour


def _error_colour(error: np.ndarray, valid: np.ndarray, vmax: float = 0.3) -> np.ndarray:
    import matplotlib

    rgb = matplotlib.colormaps["inferno"](np.clip(error / vmax, 0, 1))[..., :3]
    rgb[~valid] = 0.0
    return (rgb * 255).astype(np.uint8)


def depth_strip(path, rows) -> Path:
    """Writes a PNG with one row per example: image | prediction | ground truth | abs-rel error.

    ``rows``: ``(image [H, W, 3] in [0, 1], pred [H, W], gt [H, W])`` triples, the
    prediction already scaled (e.g. by the median ratio); ground truth 0 where unknown
    (sparse LiDAR points are dilated so they show). The error panel maps
    ``|pred - gt| / gt`` from 0 (black) to 0.3 (yellow).
    """
    out = []
    for image, pred, gt in rows:
        H, W = gt.shape
        image = cv2.resize(np.asarray(image, np.float32), (W, H), interpolation=cv2.INTER_AREA)
        pred = cv2.resize(np.asarray(pred, np.float32), (W, H), interpolation=cv2.INTER_NEAREST)
        valid = gt > 0
        if valid.mean() < 0.2:  # sparse LiDAR: grow each point to 3x3 so it can be seen
            grown = cv2.dilate(np.where(valid, gt, 0).astype(np.float32), np.ones((3, 3), np.uint8))
            gt, valid = grown, grown > 0
        error = np.where(valid, np.abs(pred - gt) / np.maximum(gt, 1e-6), 0)
        gt_rgb = depth_colour(gt)
        gt_rgb[~valid] = 0
        out.append(np.concatenate([(np.clip(image, 0, 1) * 255).astype(np.uint8), depth_colour(pred), gt_rgb,
                                   _error_colour(error, valid)], axis=1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(out, axis=0), cv2.COLOR_RGB2BGR))
    return path


def trajectory_plot(path, trajectories: dict[str, np.ndarray], *, title: str = "") -> Path:
    """Writes a top view (x right, z forward: KITTI's ground plane) of named ``[N, 4, 4]``
    camera-to-world trajectories; the first is drawn as the reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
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
    plt.close(fig)
    return path
