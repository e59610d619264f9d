r"""Semantic terms: the mismatch mask ``M_{t'}``, ``L_ss`` and the road prior ``L_road``.

Paper, Sec. 3.2: Eqs. (6) ``L_ss``, (7) ``M_{t'}`` and (9) ``L_road``. Each written with an
Iverson bracket, which is piecewise constant and passes no gradient; as DESIGN.md asks,
the exact form is kept for reporting and a differentiable surrogate stands beside it for
training. Per-example kernels; sources stacked on a leading axis ``S``.
"""

from __future__ import annotations

import jax.numpy as jnp

from sdjax._checks import Contract
from sdjax.data import semantics as sem

__all__ = ["road_loss", "semantic_loss", "semantic_mismatch_mask"]


def semantic_mismatch_mask(labels_tgt, labels_warped, valid, *, ignore_label: int = sem.IGNORE):
    r"""The paper's Eq. (7), ``M_{t'} = [S_t != S_hat_{t'->t}]``, with invalid samples masked.

    1 where the nearest-neighbour warped source label differs from the target label, or
    where the sample is not usable (outside the source image or behind the source camera,
    ``valid`` False). Pixels whose target or warped label is ``ignore_label`` carry no
    semantic evidence and are not masked for that reason (a choice the paper does not
    discuss: an unlabelled pixel should not silence the photometric loss).

    Args:
      labels_tgt: ``[h, w]`` integer target labels ``S_t``.
      labels_warped: ``[S, h, w]`` integer warped source labels.
      valid: ``[S, h, w]`` bool, sample inside the source image and in front of its camera.
      ignore_label: the label that means "unknown".

    Returns:
      ``[S, h, w]`` float mask (1 = exclude), float32.
    """
    c = Contract("semantic_mismatch_mask")
    labels_tgt = c.integer("labels_tgt", labels_tgt, "h w")
    labels_warped = c.integer("labels_warped", labels_warped, "S h w")
    valid = c.shape("valid", valid, "S h w")
    known = (labels_tgt != ignore_label) & (labels_warped != ignore_label)
    differ = (labels_warped != labels_tgt) & known
    return (differ | ~valid.astype(bool)).astype(jnp.float32)


def semantic_loss(labels_tgt, labels_warped, *, onehot_warped=None, agreement=None, ignore_label: int = sem.IGNORE):
    r"""``L_ss``, the paper's Eq. (6), exact and as a differentiable surrogate.

    Exact (as written): :math:`L_{ss} = \sum_{u,v} \min_{t'} [S_t \ne \hat S_{t'\to t}]`
    with the nearest-neighbour warp. Piecewise constant in depth and pose: its gradient is
    zero almost everywhere.

    Surrogate (for training): :math:`\min_{t'} \big(1 - \langle \mathrm{onehot}(S_t),
    \mathrm{bilinear}(\mathrm{onehot}(S_{t'}))(p_{t'}) \rangle\big)`, the share of the
    bilinearly interpolated source labels that disagree with the target. Where the warp
    lands on pixel centres the interpolated one-hot *is* the nearest label's one-hot, so
    the surrogate equals the exact term; between centres it moves smoothly and its
    gradient pulls a pixel towards source pixels of its class.

    Samples outside the source image take the border's labels in both forms (border
    padding, as for the images). The paper's bracket says nothing about such samples;
    counting them as mismatches instead would make the surrogate jump from ``1 - agree``
    to 1 as a sample crosses the edge, and its gradient would not see those jumps. (The
    mask ``M_{t'}`` does mark them, so ``L_img`` and ``L_3D`` skip them.)

    Target pixels labelled ``ignore_label`` are left out of both means; a warped source
    label ``ignore_label`` counts as a disagreement in both (its one-hot is all zeros).
    The paper sums over pixels; here the sum is divided by the labelled pixel count.

    Args:
      labels_tgt: ``[h, w]`` integer target labels ``S_t``.
      labels_warped: ``[S, h, w]`` integer nearest-neighbour warped source labels.
      onehot_warped: ``[S, h, w, C]`` bilinearly warped one-hot source labels.
      agreement: instead of ``onehot_warped``, the ``[S, h, w]`` inner products
        ``<onehot(S_t), onehot_warped>`` themselves
        (``sampling.bilinear_label_agreement``: the same numbers without the one-hot maps).

    Returns:
      ``(value, maps)``: ``value`` is the surrogate; maps ``loss`` (surrogate per pixel),
      ``exact`` (per pixel) and the scalar ``exact_value``.
    """
    c = Contract("semantic_loss")
    labels_tgt = c.integer("labels_tgt", labels_tgt, "h w")
    labels_warped = c.integer("labels_warped", labels_warped, "S h w")
    if (onehot_warped is None) == (agreement is None):
        raise ValueError("semantic_loss: pass exactly one of `onehot_warped` and `agreement`")
    if agreement is None:
        onehot_warped = c.floating("onehot_warped", onehot_warped, "S h w C")
        dtype = onehot_warped.dtype
        onehot_tgt = (labels_tgt[..., None] == jnp.arange(onehot_warped.shape[-1])).astype(dtype)
        agree = jnp.sum(onehot_warped * onehot_tgt, axis=-1)
    else:
        agree = c.floating("agreement", agreement, "S h w")
        dtype = agree.dtype
    labelled = (labels_tgt != ignore_label).astype(dtype)
    surrogate = jnp.min(1.0 - agree, axis=0) * labelled
    exact = jnp.min((labels_warped != labels_tgt).astype(dtype), axis=0) * labelled
    n = jnp.maximum(jnp.sum(labelled), 1.0)
    maps = {"loss": surrogate, "exact": exact, "exact_value": jnp.sum(exact) / n}
    return jnp.sum(surrogate) / n, maps


def road_loss(depth, labels, *, classes=(sem.ROAD, sem.SIDEWALK)):
    r"""``L_road``, the paper's Eq. (9): on roads, the pixel above must not be nearer.

    Exact: :math:`\sum_{u,v} R^{u,v} R^{u,v-1} [D^{u,v} > D^{u,v-1}]`, where row ``v - 1``
    is the pixel directly above and ``R`` marks road and sidewalk pixels: the fraction of
    vertical road pairs whose lower pixel is deeper than the upper one.

    Surrogate (for training): a hinge on log depth, ``R R' max(0, log D^{u,v} -
    log D^{u,v-1})``. Zero exactly where the ordering holds, like the bracket; in log depth
    so that it is invariant to the global scale a monocular network cannot know, and so
    that far road pixels (large absolute depth steps) do not outweigh near ones.

    Both are averaged over all vertical pixel pairs (the paper sums; a constant factor).

    Args:
      depth: ``[h, w]`` positive depth.
      labels: ``[h, w]`` integer labels.
      classes: the label values counted as road (``R = 1``).

    Returns:
      ``(value, maps)``: ``value`` is the hinge; maps ``loss`` ``[h, w]`` (the hinge,
      placed on the lower pixel, row 0 zero), ``exact`` ``[h, w]``, scalar ``exact_value``
      and ``pairs`` (the number of road pairs).
    """
    c = Contract("road_loss")
    depth = c.floating("depth", depth, "h w")
    labels = c.integer("labels", labels, "h w")
    road = jnp.isin(labels, jnp.asarray(classes))
    pair = (road[1:] & road[:-1]).astype(depth.dtype)  # lower pixel row v, upper row v - 1
    log_d = jnp.log(depth)
    hinge = pair * jnp.maximum(log_d[1:] - log_d[:-1], 0.0)
    exact = pair * (depth[1:] > depth[:-1]).astype(depth.dtype)
    pad = lambda x: jnp.concatenate([jnp.zeros_like(x[:1]), x], axis=0)  # noqa: E731
    n = pair.size
    maps = {"loss": pad(hinge), "exact": pad(exact), "exact_value": jnp.sum(exact) / n, "pairs": jnp.sum(pair)}
    return jnp.sum(hinge) / n, maps
