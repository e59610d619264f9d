r"""Pinhole camera: pixel grid, back-projection, projection and intrinsics scaling.

Conventions (see docs/architecture.md): camera frame x right, y down, z forward (KITTI); pixel
coordinates ``(u, v) = (column, row)`` with pixel *centres* at integers, so the image
``[H, W]`` covers ``u in [-0.5, W - 0.5]`` and the centre of the top-left pixel is
``(0, 0)`` (the ``align_corners=True`` convention of ``sdjax.sampling``). Depth is the
distance along the optical axis (camera ``z``), in metres.

These are the paper's ``P_t ~ D_t(p_t) K^{-1} p_t`` (``backproject``) and the ``K (.)``
of ``p_{t'} ~ K T D K^{-1} p_t`` (``project``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from sdjax._checks import Contract
from sdjax.geometry.se3 import affine

__all__ = ["backproject", "intrinsics", "pixel_grid", "project", "scale_intrinsics", "unproject"]

#: Default smallest camera depth (metres) that ``project`` divides by. Points closer than
#: this, or behind the camera, are projected as if at this depth (finite, gradient-safe)
#: and reported invalid by ``reproject``. One millimetre is far below any depth a driving
#: scene or a depth network (min depth 0.1 m in Monodepth2) produces.
MIN_DEPTH = 1e-3


def pixel_grid(h: int, w: int, *, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """Pixel-centre coordinates of an ``h x w`` image.

    Args:
      h: image height (rows).
      w: image width (columns).
      dtype: floating dtype of the result.

    Returns:
      ``[h, w, 2]`` with ``grid[v, u] == (u, v)``.
    """
    c = Contract("pixel_grid")
    h = c.positive_int("h", h)
    w = c.positive_int("w", w)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise ValueError(f"pixel_grid: argument `dtype` must be a floating dtype, got {dtype}")
    u, v = jnp.meshgrid(jnp.arange(w, dtype=dtype), jnp.arange(h, dtype=dtype), indexing="xy")
    return jnp.stack([u, v], axis=-1)


def intrinsics(fx: ArrayLike, fy: ArrayLike, cx: ArrayLike, cy: ArrayLike, *,
               dtype: DTypeLike = jnp.float32) -> jax.Array:
    """The ``[3, 3]`` matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` from four scalars."""
    c = Contract("intrinsics")
    fx, fy, cx, cy = (c.shape(n, jnp.asarray(x, dtype), "") for n, x in zip(("fx", "fy", "cx", "cy"), (fx, fy, cx, cy)))
    z = jnp.zeros((), dtype)
    o = jnp.ones((), dtype)
    return jnp.stack([jnp.stack([fx, z, cx]), jnp.stack([z, fy, cy]), jnp.stack([z, z, o])])


def backproject(depth: ArrayLike, K: ArrayLike) -> jax.Array:
    r"""3D point of every pixel: ``P = depth(p) K^{-1} p`` (the paper's ``P_t``).

    Args:
      depth: ``[h, w]`` depth (camera ``z``) per pixel.
      K: ``[3, 3]`` intrinsics (last row ``[0, 0, 1]``).

    Returns:
      ``[h, w, 3]`` points in the camera frame; their ``z`` equals ``depth``.
    """
    c = Contract("backproject")
    depth = c.floating("depth", depth, "h w")
    K = c.floating("K", K, "3 3", like=depth)
    return _unproject(pixel_grid(*depth.shape, dtype=depth.dtype), depth, K)


def _unproject(uv, z, K):
    K_inv = jnp.linalg.inv(K)
    return affine(K_inv[:, :2], uv, offset=K_inv[:, 2], scale=z)


def unproject(uv: ArrayLike, z: ArrayLike, K: ArrayLike) -> jax.Array:
    r"""3D points of pixels at arbitrary (sub-pixel) coordinates: ``P = z K^{-1} [u, v, 1]``.

    ``backproject`` is the special case ``uv = pixel_grid(h, w)``. The paper's 3D point
    loss needs this form for :math:`P_{t'} = \hat D_{t'}(p_{t'}) K^{-1} p_{t'}`, where
    ``p_{t'}`` is a reprojected, non-integer location.

    Args:
      uv: ``[..., 2]`` pixel coordinates.
      z: ``[...]`` depth (camera ``z``) of each.
      K: ``[3, 3]`` intrinsics.

    Returns:
      ``[..., 3]`` points in the camera frame.
    """
    c = Contract("unproject")
    uv = c.floating("uv", uv, "... 2")
    z = c.floating("z", z, "...", like=uv)
    K = c.floating("K", K, "3 3", like=uv)
    if z.shape != uv.shape[:-1]:
        raise ValueError(
            f"unproject: argument `z` must have shape {tuple(uv.shape[:-1])} (uv's without its "
            f"last axis), got shape {tuple(z.shape)}"
        )
    return _unproject(uv, z, K)


def project(points: ArrayLike, K: ArrayLike, *, eps: float = MIN_DEPTH) -> tuple[jax.Array, jax.Array]:
    r"""Pixel coordinates of 3D camera-frame points: ``p ~ K P``.

    The depth is clamped to ``eps`` before dividing, so points behind the camera or on
    its centre give finite coordinates and finite gradients (check ``z > eps`` to know
    whether a projection is real).

    Args:
      points: ``[..., 3]`` points in the camera frame.
      K: ``[3, 3]`` intrinsics.
      eps: smallest depth divided by.

    Returns:
      ``(uv [..., 2], z [...])``: pixel coordinates and the points' (unclamped) depth.
    """
    c = Contract("project")
    points = c.floating("points", points, "... 3")
    K = c.floating("K", K, "3 3", like=points)
    z = points[..., 2]
    z_safe = jnp.maximum(z, jnp.asarray(eps, points.dtype))
    uv = affine(K[:2, :2], points[..., :2], scale=1.0 / z_safe) + K[:2, 2]
    return uv, z


def scale_intrinsics(K: ArrayLike, sx: ArrayLike, sy: ArrayLike) -> jax.Array:
    r"""Intrinsics of the same camera after resizing its image by ``(sx, sy)``.

    With pixel centres at integers, the image edges ``-0.5`` and ``W - 0.5`` must map to
    the new edges, so ``u' = sx (u + 0.5) - 0.5``: ``fx' = sx fx`` and
    ``cx' = sx (cx + 0.5) - 0.5`` (likewise for ``y``). This is the mapping OpenCV's
    ``cv2.resize`` uses. (SfMLearner and Monodepth2 scale ``cx`` by ``sx`` alone, which
    is the convention of pixel *corners* at integers; the two differ by
    ``(sx - 1) / 2`` pixels.)

    Args:
      K: ``[3, 3]`` intrinsics of the original image.
      sx: new width / old width.
      sy: new height / old height.

    Returns:
      ``[3, 3]`` intrinsics of the resized image.
    """
    c = Contract("scale_intrinsics")
    K = c.floating("K", K, "3 3")
    sx = c.positive_float("sx", sx)
    sy = c.positive_float("sy", sy)
    sx, sy = jnp.asarray(sx, K.dtype), jnp.asarray(sy, K.dtype)
    zero, one = jnp.zeros((), K.dtype), jnp.ones((), K.dtype)
    S = jnp.stack(
        [
            jnp.stack([sx, zero, 0.5 * (sx - 1.0)]),
            jnp.stack([zero, sy, 0.5 * (sy - 1.0)]),
            jnp.stack([zero, zero, one]),
        ]
    )
    return S @ K
