"""Pictures: colour maps for depth and errors, and the one PNG writer.

Every figure sdjax writes goes through ``write_rgb`` (RGB in, the parent folder made, the
path back), so the BGR order OpenCV wants is handled in one place. The colour maps are
matplotlib's (magma on disparity, as Monodepth2; inferno for errors).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib
import numpy as np


def depth_colour(depth: np.ndarray, *, sky: np.ndarray | None = None) -> np.ndarray:
    """``[H, W]`` depth -> ``[H, W, 3]`` uint8 RGB, magma on disparity scaled to its 95th percentile.

    Pixels with depth <= 0 (unknown) get disparity 0 (black); ``sky`` (``[H, W]`` bool)
    is painted black too.
    """
    disp = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), 0.0)
    vmax = np.percentile(disp[disp > 0], 95) if np.any(disp > 0) else 1.0
    rgb = matplotlib.colormaps["magma"](np.clip(disp / vmax, 0, 1))[..., :3]
    if sky is not None:
        rgb[sky] = 0.0
    return (rgb * 255).astype(np.uint8)


def error_colour(error: np.ndarray, valid: np.ndarray, *, vmax: float = 0.3) -> np.ndarray:
    """``[H, W]`` errors -> ``[H, W, 3]`` uint8 RGB, inferno from 0 (black) to ``vmax``
    (yellow); pixels where ``valid`` is False are black."""
    rgb = matplotlib.colormaps["inferno"](np.clip(error / vmax, 0, 1))[..., :3]
    rgb[~valid] = 0.0
    return (rgb * 255).astype(np.uint8)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """``[H, W, 3]`` float RGB in [0, 1] -> uint8 (clipped)."""
    return (np.clip(image, 0, 1) * 255).astype(np.uint8)


def write_rgb(path: str | Path, rgb: np.ndarray) -> Path:
    """Writes a ``[H, W, 3]`` uint8 RGB picture (PNG, or what the suffix says), making the
    folder; returns the path. A failed write is an ``OSError`` naming the file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write the image (unsupported suffix {path.suffix!r}?)")
    return path


def depth_overlay(image: np.ndarray, sparse_depth: np.ndarray, *, near: float = 3.0, far: float = 60.0,
                  radius: int = 1) -> np.ndarray:
    """Sparse depth (e.g. LiDAR points, 0 where none) drawn over its ``[H, W, 3]`` image in
    [0, 1]: ``[H, W, 3]`` uint8, points coloured by log depth from ``near`` (red) to
    ``far`` (blue) on turbo's bright middle, each a ``(2 radius + 1)``-pixel square, nearer
    points on top; the image dimmed."""
    H, W = sparse_depth.shape
    out = (np.clip(image, 0, 1) * 0.6 * 255).astype(np.uint8)
    v, u = np.nonzero(sparse_depth > 0)
    d = sparse_depth[v, u]
    order = np.argsort(-d)  # far first, so near points are drawn last
    t = np.clip(np.log(d[order] / near) / np.log(far / near), 0, 1)
    colours = (matplotlib.colormaps["turbo"](0.9 - 0.8 * t)[:, :3] * 255).astype(np.uint8)
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            vv, uu = np.clip(v[order] + dv, 0, H - 1), np.clip(u[order] + du, 0, W - 1)
            out[vv, uu] = colours
    return out
