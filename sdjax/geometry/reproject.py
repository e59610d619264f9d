r"""Target pixel -> source pixel: the paper's Eq. (1), ``p_{t'} ~ K T_{t->t'} D_t(p_t) K^{-1} p_t``."""

from __future__ import annotations

import jax
from jax.typing import ArrayLike

from sdjax._checks import Contract
from sdjax.geometry.camera import MIN_DEPTH, backproject, project
from sdjax.geometry.se3 import transform_points

__all__ = ["reproject"]


def reproject(depth_tgt: ArrayLike, T_src_tgt: ArrayLike, K: ArrayLike, *,
              eps: float = MIN_DEPTH) -> tuple[jax.Array, jax.Array, jax.Array]:
    r"""Where every target pixel lands in the source image (the paper's Eq. 1).

    Back-projects each target pixel with its depth, moves the point into the source
    camera frame with ``T_src_tgt`` (the paper's :math:`\hat T_{t \to t'}`), and projects
    it with the same intrinsics.

    Args:
      depth_tgt: ``[h, w]`` depth of the target frame.
      T_src_tgt: ``[4, 4]`` transform from the target camera frame to the source one.
      K: ``[3, 3]`` intrinsics shared by both frames.
      eps: smallest source depth divided by (see ``project``).

    Returns:
      ``(uv_src [h, w, 2], points_src [h, w, 3], valid [h, w])``: source pixel
      coordinates (pixel centres at integers; not clipped to the image), the 3D point in
      the source camera frame, and whether it lies in front of the source camera
      (``z > eps``). Whether ``uv_src`` falls inside the image is for the sampler to say.
    """
    c = Contract("reproject")
    depth_tgt = c.floating("depth_tgt", depth_tgt, "h w")
    T_src_tgt = c.floating("T_src_tgt", T_src_tgt, "4 4", like=depth_tgt)
    K = c.floating("K", K, "3 3", like=depth_tgt)
    points_src = transform_points(T_src_tgt, backproject(depth_tgt, K))
    uv_src, z_src = project(points_src, K, eps=eps)
    return uv_src, points_src, z_src > eps
