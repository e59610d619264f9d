r"""The paper's 3D point loss ``L_3D`` (Sec. 3.3, Eqs. 11-14)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from sdjax import geometry as G
from sdjax import sampling
from sdjax._checks import Contract

__all__ = ["POINT_ERRORS", "point_error", "point_loss"]

#: ``pe`` in metres (the paper) or relative to the points' depth (sdjax's default).
POINT_ERRORS = ("relative", "metric")


def point_error(points_tgt: ArrayLike, depth_src: ArrayLike, uv_src: ArrayLike, T_tgt_src: ArrayLike, K: ArrayLike, *,
                relative: bool = False) -> jax.Array:
    r"""``pe(P_t, P_hat_{t'->t}) = |P_t - T_{t'->t} P_{t'}|_1`` per target pixel.

    ``P_t = D_t(p_t) K^{-1} p_t`` (Eq. 11) is the target pixel's point;
    ``P_{t'} = D_{t'}(p_{t'}) K^{-1} p_{t'}`` (Eq. 12) lifts the reprojected location
    ``p_{t'}`` with the *source* depth map sampled bilinearly there; ``T_tgt_src`` (the
    paper's :math:`\hat T_{t' \to t}`) brings it back into the target frame (Eq. 13).

    ``relative``: divide by the mean depth of the two points,
    ``pe / ((z(P_t) + |z(P_hat)|) / 2)`` (floored at ``geometry.MIN_DEPTH``). In metres, a
    monocular network can lower ``pe`` at no cost to any other term by shrinking the whole
    scene (depth and translation together), which drives depth to its floor; the relative
    error is invariant to that scale and keeps the paper's geometry otherwise
    (docs/measurements.md, "L_3D").

    Args:
      points_tgt: ``[h, w, 3]`` target points ``P_t`` (``backproject(depth_tgt, K)``).
      depth_src: ``[h, w]`` depth map of the source frame.
      uv_src: ``[h, w, 2]`` reprojected source coordinates (from ``reproject``).
      T_tgt_src: ``[4, 4]`` source-to-target transform.
      K: ``[3, 3]`` intrinsics.

    Returns:
      ``[h, w]`` L1 distance (summed over x, y, z) in metres, or relative.
    """
    c = Contract("point_error")
    points_tgt = c.floating("points_tgt", points_tgt, "h w 3")
    depth_src = c.floating("depth_src", depth_src, "H W", like=points_tgt)
    uv_src = c.floating("uv_src", uv_src, "h w 2", like=points_tgt)
    T_tgt_src = c.floating("T_tgt_src", T_tgt_src, "4 4", like=points_tgt)
    K = c.floating("K", K, "3 3", like=points_tgt)
    d_src, _ = sampling.bilinear(depth_src[..., None], uv_src)
    points_src = G.unproject(uv_src, d_src[..., 0], K)
    points_hat = G.transform_points(T_tgt_src, points_src)
    pe = jnp.sum(jnp.abs(points_tgt - points_hat), axis=-1)
    if relative:
        z = 0.5 * (points_tgt[..., 2] + jnp.abs(points_hat[..., 2]))
        pe = pe / jnp.maximum(z, G.MIN_DEPTH)
    return pe


def point_loss(points_tgt: ArrayLike, depths_src: ArrayLike, uvs_src: ArrayLike, T_tgt_src: ArrayLike,
               mismatch: ArrayLike, K: ArrayLike, *, h: float = 1000.0, error: str = 'relative',
               weight: ArrayLike | None = None) -> tuple[jax.Array, dict[str, jax.Array]]:
    r"""``L_3D``, the paper's Eq. (14): masked minimum over sources of ``mpe = pe + h M``.

    .. math::
       L_{3D} = \sum_{u,v} \Big[\min_{t'} mpe < h\Big] \min_{t'} mpe,\qquad
       mpe = pe(P_t, \hat P_{t'\to t}) + h M_{t'}

    ``h`` must exceed every ``pe``: then a pixel masked in one source takes the other, and
    a pixel masked in both drops out. ``pe`` is in metres and bounded by the depth range
    (a few hundred metres at most for depth in [0.1, 100]), so the default ``h = 1000``
    does. The paper sums over pixels; here the sum is divided by the pixel count.

    Args:
      points_tgt: ``[h, w, 3]`` target points ``P_t``.
      depths_src: ``[S, h, w]`` source depth maps.
      uvs_src: ``[S, h, w, 2]`` reprojected coordinates per source.
      T_tgt_src: ``[S, 4, 4]`` source-to-target transforms.
      mismatch: ``[S, h, w]`` ``M_{t'}`` (1 = exclude).
      K: ``[3, 3]`` intrinsics.
      h: the paper's constant ``h``.
      error: "metric" (the paper's ``pe``, metres) or "relative" (see ``point_error``;
        bounded by a few units for points in front of the cameras, so ``h`` still exceeds it).
      weight: optional ``[h, w]`` gate in [0, 1] (the objective's auto-mask): a gated-off
        pixel keeps its value but passes no gradient (``stop_gradient``), so the gate
        changes what is learned, not what is reported.

    Returns:
      ``(value, maps)`` with maps ``loss``, ``pe`` ``[S, h, w]``, ``min_mpe``, ``keep``.
    """
    c = Contract("point_loss")
    if error not in POINT_ERRORS:
        raise ValueError(f"point_loss: argument `error` must be one of {POINT_ERRORS}, got {error!r}")
    points_tgt = c.floating("points_tgt", points_tgt, "h w 3")
    depths_src = c.floating("depths_src", depths_src, "S h w", like=points_tgt)
    uvs_src = c.floating("uvs_src", uvs_src, "S h w 2", like=points_tgt)
    T_tgt_src = c.floating("T_tgt_src", T_tgt_src, "S 4 4", like=points_tgt)
    mismatch = c.shape("mismatch", mismatch, "S h w").astype(points_tgt.dtype)
    relative = error == "relative"
    pe = jax.vmap(lambda d, uv, T: point_error(points_tgt, d, uv, T, K, relative=relative))(depths_src, uvs_src,
                                                                                         T_tgt_src)
    min_mpe = jnp.min(pe + h * mismatch, axis=0)
    keep = (min_mpe < h).astype(points_tgt.dtype)
    loss_map = keep * min_mpe
    if weight is not None:
        w = c.shape("weight", weight, "h w").astype(points_tgt.dtype)
        loss_map = w * loss_map + (1 - w) * jax.lax.stop_gradient(loss_map)
    return jnp.mean(loss_map), {"loss": loss_map, "pe": pe, "min_mpe": min_mpe, "keep": keep}
