r"""Sampling an image at continuous pixel coordinates: bilinear (differentiable) and nearest.

Conventions: pixel coordinates ``uv = (u, v) = (column, row)`` with pixel centres at
integers, so ``bilinear(image, pixel_grid(H, W))`` returns ``image`` exactly (PyTorch's
``grid_sample(..., align_corners=True)``). Outside the image the border is replicated
(``padding_mode="border"``, OpenCV's ``BORDER_REPLICATE``); the returned ``in_bounds``
mask says where a sample lies inside ``[0, W - 1] x [0, H - 1]``. ``nearest`` uses the
same bounds, so an image warp and a label warp agree on which pixels are valid.

This is the differentiable bilinear sampler of Jaderberg et al. that the paper uses to
synthesise :math:`\hat I_{t' \to t}`, and the nearest-neighbour sampler it uses for
:math:`\hat S_{t' \to t}`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from sdjax._checks import Contract

__all__ = ["bilinear", "bilinear_label_agreement", "nearest"]


def _in_bounds(u, v, h: int, w: int):
    return (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)


def bilinear(image: ArrayLike, uv: ArrayLike) -> tuple[jax.Array, jax.Array]:
    r"""Samples ``image`` at ``uv`` by bilinear interpolation with border padding.

    Differentiable in both ``image`` and ``uv``. Inside a pixel cell the gradient with
    respect to ``uv`` is the usual one; outside the image it is zero (the coordinate is
    clamped to the border, as in ``grid_sample(padding_mode="border")``).

    Args:
      image: ``[H, W, C]`` floating image.
      uv: ``[..., 2]`` pixel coordinates ``(u, v)``, typically ``[h, w, 2]``.

    Returns:
      ``(values [..., C], in_bounds [...])``.
    """
    c = Contract("bilinear")
    image = c.floating("image", image, "H W C")
    uv = c.floating("uv", uv, "... 2")
    H, W, _ = image.shape
    corners, (fu, fv) = _corners(uv, H, W)
    fu, fv = fu[..., None].astype(image.dtype), fv[..., None].astype(image.dtype)
    values = _blend(lambda i, j: image[i, j], corners, fu, fv)
    return values, _in_bounds(uv[..., 0], uv[..., 1], H, W)


def _corners(uv, H: int, W: int):
    """The four neighbours' indices ``(v0, v1, u0, u1)`` and the weights ``(fu, fv)`` of
    the upper ones, border-clamped."""
    u, v = uv[..., 0], uv[..., 1]
    uc = jnp.clip(u, 0, W - 1)
    vc = jnp.clip(v, 0, H - 1)
    # The lower corner stops one short of the last column, so the upper one always exists;
    # on the last column itself the weight of the upper corner is then exactly 1.
    u0 = jnp.clip(jnp.floor(uc), 0, max(W - 2, 0))
    v0 = jnp.clip(jnp.floor(vc), 0, max(H - 2, 0))
    iu0 = u0.astype(jnp.int32)
    iv0 = v0.astype(jnp.int32)
    return (iv0, jnp.minimum(iv0 + 1, H - 1), iu0, jnp.minimum(iu0 + 1, W - 1)), (uc - u0, vc - v0)


def _blend(corner, corners, fu, fv):
    """Bilinear blend of ``corner(row, col)`` at the four neighbours from ``_corners``."""
    iv0, iv1, iu0, iu1 = corners
    top = corner(iv0, iu0) * (1 - fu) + corner(iv0, iu1) * fu
    bottom = corner(iv1, iu0) * (1 - fu) + corner(iv1, iu1) * fu
    return top * (1 - fv) + bottom * fv


def bilinear_label_agreement(labels: ArrayLike, uv: ArrayLike, labels_tgt: ArrayLike, *,
                             dtype: DTypeLike = jnp.float32) -> jax.Array:
    r"""``<onehot(labels_tgt), bilinear(onehot(labels), uv)>`` without the one-hot maps.

    The bilinearly interpolated one-hot of ``labels``, read at the class ``labels_tgt``:
    the sum of the four corner weights whose label equals the target's. The same values
    and ``uv``-gradients as ``bilinear`` on the one-hot image (to float rounding), with
    four integer gathers instead of ``4 C`` float ones.

    Args:
      labels: ``[H, W]`` integer labels.
      uv: ``[h, w, 2]`` pixel coordinates.
      labels_tgt: ``[h, w]`` integer labels to compare with.
      dtype: of the result.

    Returns:
      ``[h, w]`` agreement in [0, 1].
    """
    c = Contract("bilinear_label_agreement")
    labels = c.integer("labels", labels, "H W")
    uv = c.floating("uv", uv, "h w 2")
    labels_tgt = c.integer("labels_tgt", labels_tgt, "h w")
    H, W = labels.shape
    corners, (fu, fv) = _corners(uv, H, W)
    return _blend(lambda i, j: (labels[i, j] == labels_tgt).astype(dtype), corners, fu.astype(dtype), fv.astype(dtype))


def nearest(labels: ArrayLike, uv: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Samples an integer label map at ``uv``, taking the nearest pixel centre.

    Never invents a label: every output is a value of ``labels``. Ties (a coordinate
    exactly half-way) go to the higher index, ``floor(u + 0.5)``; outside the image the
    border is replicated.

    Args:
      labels: ``[H, W]`` integer label map (e.g. Cityscapes trainIds).
      uv: ``[..., 2]`` pixel coordinates ``(u, v)``.

    Returns:
      ``(labels [...], in_bounds [...])`` with ``labels``'s dtype.
    """
    c = Contract("nearest")
    labels = c.integer("labels", labels, "H W")
    uv = c.floating("uv", uv, "... 2")
    H, W = labels.shape
    u, v = uv[..., 0], uv[..., 1]
    iu = jnp.clip(jnp.floor(u + 0.5), 0, W - 1).astype(jnp.int32)
    iv = jnp.clip(jnp.floor(v + 0.5), 0, H - 1).astype(jnp.int32)
    return labels[iv, iu], _in_bounds(u, v, H, W)
