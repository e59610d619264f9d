"""Coloured point clouds from depth maps, written as PLY (``plyfile``).

A depth map and the intrinsics of its image give every pixel's 3D point in the camera
frame (``sdjax.geometry.backproject``: x right, y down, z forward; integer pixel
coordinates at pixel centres), coloured by the image. ``write_ply`` stores them as a
binary little-endian PLY with ``float32 x y z`` and ``uint8 red green blue`` per vertex,
and header comments that say the intrinsics and the depth's scale, so a reader can tell a
median-scaled cloud from a metric one or from a network's own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from plyfile import PlyData, PlyElement

from sdjax import geometry as G
from sdjax.errors import ArgumentError

__all__ = ["KITTI_FX_PER_WIDTH", "check_intrinsics", "default_intrinsics", "point_cloud", "read_ply", "write_ply"]

#: The default focal length per image width: KITTI's (monodepth2's normalised K, fx = 0.58 W,
#: a horizontal field of view of about 81 degrees).
KITTI_FX_PER_WIDTH = 0.58


def default_intrinsics(height: int, width: int) -> np.ndarray:
    """``[3, 3]`` intrinsics for an image whose camera is unknown: square pixels, KITTI's
    horizontal field of view (``fx = fy = 0.58 width``), the principal point at the image
    centre (``((width - 1) / 2, (height - 1) / 2)``, pixel centres at integers)."""
    f = KITTI_FX_PER_WIDTH * width
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def check_intrinsics(K, *, name: str = "K") -> np.ndarray:
    """``K`` as a float64 ``[3, 3]`` pinhole matrix with finite entries and positive focal
    lengths, or an ``ArgumentError`` naming the argument ``name``."""
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ArgumentError(f"{{{name}}}: expected a [3, 3] pinhole matrix with positive focal lengths",
                            **{name: K.tolist()})
    return K


def point_cloud(depth: np.ndarray, image: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[H, W]`` depth, ``[H, W, 3]`` RGB (float in [0, 1] or uint8) and ``[3, 3]`` K of
    that image -> ``points [H * W, 3]`` float32 (camera frame, row-major pixel order) and
    ``colours [H * W, 3]`` uint8. Pixels whose depth is not positive and finite are left out."""
    depth, image, K = np.asarray(depth), np.asarray(image), check_intrinsics(K)
    if depth.ndim != 2 or image.shape != (*depth.shape, 3):
        raise ArgumentError(f"{{image}}: expected [H, W, 3] matching depth {list(depth.shape)}, got "
                            f"{list(image.shape)}", image="image")
    points = np.asarray(G.backproject(depth.astype(np.float32), K.astype(np.float32))).reshape(-1, 3)
    colours = image if image.dtype == np.uint8 else (np.clip(image, 0, 1) * 255).round().astype(np.uint8)
    keep = (np.isfinite(depth) & (depth > 0)).reshape(-1)
    return points[keep], colours.reshape(-1, 3)[keep]


def write_ply(path, points: np.ndarray, colours: np.ndarray, *, comments: Sequence[str] = ()) -> Path:
    """Writes ``[N, 3]`` points and ``[N, 3]`` uint8 colours as a binary PLY; returns the path."""
    points, colours = np.asarray(points, np.float32), np.asarray(colours, np.uint8)
    if points.ndim != 2 or points.shape[1] != 3 or colours.shape != points.shape:
        raise ArgumentError(f"{{points}}: expected [N, 3] points and [N, 3] colours, got {list(points.shape)} and "
                            f"{list(colours.shape)}", points="points")
    vertex = np.empty(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                                          ("blue", "u1")])
    for i, axis in enumerate("xyz"):
        vertex[axis] = points[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertex[channel] = colours[:, i]
    path = Path(path)
    PlyData([PlyElement.describe(vertex, "vertex")], text=False, byte_order="<", comments=list(comments)).write(str(path))
    return path


def read_ply(path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A PLY written by ``write_ply`` -> ``(points [N, 3] float32, colours [N, 3] uint8, comments)``."""
    ply = PlyData.read(str(path))
    v = ply["vertex"].data
    return (np.stack([v[a] for a in "xyz"], axis=1), np.stack([v[c] for c in ("red", "green", "blue")], axis=1),
            list(ply.comments))
