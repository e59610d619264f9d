r"""Semantic terms: the mismatch mask ``M_{t'}``, ``L_ss`` and the road prior ``L_road``.

Paper, Sec. 3.2: Eqs. (7) ``L_ss``, (8) ``M_{t'}`` and (10) ``L_road``. Each written with an
Iverson bracket, which is piecewise constant and passes no gradient; as docs/architecture.md says,
the exact form is kept for reporting and a differentiable surrogate stands beside it for
training. Per-example kernels; sources stacked on a leading axis ``S``.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from sdjax import sampling
from sdjax._checks import Contract
from sdjax import semantics as sem
from sdjax.losses import native
from sdjax.losses.photometric import box3

__all__ = ["REDUCTIONS", "road_loss", "semantic_loss", "semantic_mismatch_mask", "smoothed_label_distance"]

#: How ``L_ss`` combines its two sources: "mean" (sdjax's default) or "min" (the paper's Eq. 7).
REDUCTIONS = ("mean", "min")


def semantic_mismatch_mask(labels_tgt: ArrayLike, labels_warped: ArrayLike, valid: ArrayLike, *,
                           ignore_label: int = sem.IGNORE) -> jax.Array:
    r"""The paper's Eq. (8), ``M_{t'} = [S_t != S_hat_{t'->t}]``, with invalid samples masked.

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


def smoothed_label_distance(labels_tgt: ArrayLike, labels_src: ArrayLike, uv: ArrayLike, *,
                            num_classes: int = sem.NUM_CLASSES, dtype: DTypeLike = jnp.float32,
                            impl: str = "auto") -> jax.Array:
    r"""An unbiased differentiable label mismatch: ``0.5 |B(1_{S_t}) - bilinear(B(1_{S_{t'}}))(p_{t'})|^2``.

    ``1_S`` is the one-hot map and ``B`` the 3x3 box filter (reflection padding): both
    label maps are smoothed the same way before the source is sampled at ``uv``. Why not
    the plain bilinear one-hot (``1 - <1_{S_t}, bilinear(1_{S_{t'}})>``)? Bilinear
    interpolation of a *step* charges every label-boundary pixel in proportion to the
    warp's fractional offset, so it prefers warps landing on pixel centres (the identity
    warp scored 0.0085 against 0.0117 at the true geometry on exact labels). The smoothed
    maps are piecewise linear across a boundary, bilinear sampling reproduces them at any
    sub-pixel offset, and the squared distance is zero where the smoothed labels match,
    so the true warp is a minimum at every pixel, boundary pixels included.

    Values in [0, 1]: 0 for equal labels, 1 for different labels inside uniform regions.
    An ``ignore`` label (not in ``0..num_classes-1``) has an all-zero one-hot.

    Args:
      labels_tgt: ``[h, w]`` integer target labels.
      labels_src: ``[H, W]`` integer source labels.
      uv: ``[h, w, 2]`` source pixel coordinates of each target pixel.
      num_classes: one-hot width.
      dtype: floating dtype of the result.
      impl: "xla" (the smoothed maps and a 19-channel bilinear sample, any backend),
        "native" (``sdjax.losses.native``: one C++ kernel on the CPU, float32, the same
        values and ``uv``-gradients to rounding; the ``L_ss`` term in about a third of the
        time, ``experiments/bench_loss.py``),
        or "auto" (native on a one-device CPU backend where it builds and ``dtype`` is
        float32, else xla).

    Returns:
      ``[h, w]`` distance.
    """
    c = Contract("smoothed_label_distance")
    labels_tgt = c.integer("labels_tgt", labels_tgt, "h w")
    labels_src = c.integer("labels_src", labels_src, "H W")
    uv = c.floating("uv", uv, "h w 2")
    use = native.resolve(impl)
    if use == "native" and jnp.dtype(dtype) != jnp.float32:
        if impl == "native":
            raise ValueError(f'smoothed_label_distance: impl="native" computes float32, asked for {jnp.dtype(dtype)}')
        use = "xla"
    if use == "native":
        return native.label_distance(labels_tgt, labels_src, uv.astype(jnp.float32), num_classes=num_classes)
    classes = jnp.arange(num_classes)
    # Channels first: the box filter runs over the last two axes.
    smooth = lambda lab: box3((lab[None] == classes[:, None, None]).astype(dtype))  # noqa: E731
    src, _ = sampling.bilinear(jnp.moveaxis(smooth(labels_src), 0, -1), uv.astype(dtype))
    return 0.5 * jnp.sum((jnp.moveaxis(smooth(labels_tgt), 0, -1) - src) ** 2, axis=-1)


def semantic_loss(labels_tgt: ArrayLike, labels_warped: ArrayLike, *, onehot_warped: ArrayLike | None = None,
                  agreement: ArrayLike | None = None, distance: ArrayLike | None = None,
                  valid: ArrayLike | None = None, weight: ArrayLike | None = None, identity: ArrayLike | None = None,
                  labels_identity: ArrayLike | None = None, reduce: str = "mean",
                  ignore_label: int = sem.IGNORE) -> tuple[jax.Array, dict[str, jax.Array]]:
    r"""``L_ss``, the paper's Eq. (7), exact and as a differentiable surrogate.

    Exact (as written, ``reduce="min"``): :math:`L_{ss} = \sum_{u,v} \min_{t'} [S_t \ne
    \hat S_{t'\to t}]` with the nearest-neighbour warp. Piecewise constant in depth and
    pose: its gradient is zero almost everywhere.

    The reduction over the two sources. The paper takes the per-pixel minimum, as for
    ``L_img``. For labels that is not minimised by the true geometry: the sources are
    displaced in opposite directions by a depth or pose error, and with label noise and
    thin structures the minimum of two independent mismatch maps is *lower* after such a
    displacement than at the truth. ``reduce="mean"`` (sdjax's default) averages the
    sources and has its minimum at the truth along depth scale and every pose axis
    (``tests/losses/test_landscape.py``); ``reduce="min"`` is the paper's form. The
    measurements: docs/measurements.md, "L_ss".

    What it does not constrain: the forward speed, to within label noise (label
    boundaries expand slowly from the focus of expansion, so a small forward error moves
    them less than the noise does); the photometric term constrains it.

    Surrogates (for training), one of three per-source disagreement maps in [0, 1]:

    * ``distance``: ``smoothed_label_distance`` (sdjax's default, unbiased at label
      boundaries);
    * ``onehot_warped``: bilinearly warped one-hot source labels, disagreement
      :math:`1 - \langle 1_{S_t}, \mathrm{bilinear}(1_{S_{t'}})(p_{t'}) \rangle`;
    * ``agreement``: the same as ``onehot_warped`` from the inner products themselves
      (``sampling.bilinear_label_agreement``: the same numbers without the one-hot maps).

    Where the warp lands on pixel centres inside uniform regions every surrogate equals
    the exact term.

    Samples outside the source image (``valid`` False) are left out of the reduction: a
    pixel takes the mean (or minimum) over the sources whose sample is inside the image,
    and a pixel with none drops out of the mean; the mean is over the pixels counted, so
    pushing samples out of view lowers nothing. The paper's bracket says nothing about
    such samples; with border padding alone they count the border's labels, a mismatch
    that a shorter forward motion or a larger depth removes, which moves the minimum off
    the truth. Without ``valid`` every sample counts.
    Target pixels labelled ``ignore_label`` are left out of both means; a warped source
    label ``ignore_label`` counts as a disagreement in the exact form. The paper sums over
    pixels; here the sum is divided by the labelled pixel count.

    Args:
      labels_tgt: ``[h, w]`` integer target labels ``S_t``.
      labels_warped: ``[S, h, w]`` integer nearest-neighbour warped source labels.
      onehot_warped: ``[S, h, w, C]`` bilinearly warped one-hot source labels.
      agreement: ``[S, h, w]`` inner products ``<onehot(S_t), onehot_warped>``.
      distance: ``[S, h, w]`` per-source disagreement maps (``smoothed_label_distance``).
      valid: ``[S, h, w]`` bool, the sample lies inside the source image (None: all do).
      weight: optional ``[h, w]`` gate in [0, 1] (the objective's auto-mask): a pixel
        counts ``weight`` times its warped value plus ``1 - weight`` times its value at
        the identity warp (``identity``, ``labels_identity``; 0 if not given), as
        Monodepth2's auto-mask fills masked pixels with the identity error, so masking
        more pixels does not lower the loss.
      identity: ``[S, h, w]`` the surrogate's disagreement of the un-warped sources.
      labels_identity: ``[S, h, w]`` the un-warped source labels (for the exact form).
      reduce: "mean" or "min" over the sources (see above).

    Returns:
      ``(value, maps)``: ``value`` is the surrogate; maps ``loss`` (surrogate per pixel),
      ``exact`` (per pixel) and the scalar ``exact_value``.
    """
    c = Contract("semantic_loss")
    labels_tgt = c.integer("labels_tgt", labels_tgt, "h w")
    labels_warped = c.integer("labels_warped", labels_warped, "S h w")
    if sum(x is not None for x in (onehot_warped, agreement, distance)) != 1:
        raise ValueError("semantic_loss: pass exactly one of `onehot_warped`, `agreement` and `distance`")
    if reduce not in REDUCTIONS:
        raise ValueError(f"semantic_loss: argument `reduce` must be one of {REDUCTIONS}, got {reduce!r}")
    if onehot_warped is not None:
        onehot_warped = c.floating("onehot_warped", onehot_warped, "S h w C")
        onehot_tgt = (labels_tgt[..., None] == jnp.arange(onehot_warped.shape[-1])).astype(onehot_warped.dtype)
        disagree = 1.0 - jnp.sum(onehot_warped * onehot_tgt, axis=-1)
    elif agreement is not None:
        disagree = 1.0 - c.floating("agreement", agreement, "S h w")
    else:
        disagree = c.floating("distance", distance, "S h w")
    dtype = disagree.dtype
    v = jnp.ones(disagree.shape, dtype) if valid is None else c.shape("valid", valid, "S h w").astype(dtype)
    n_valid = jnp.sum(v, axis=0)

    def combine(x):
        if reduce == "mean":
            return jnp.sum(x * v, axis=0) / jnp.maximum(n_valid, 1.0)
        return jnp.min(jnp.where(v > 0, x, jnp.inf), axis=0)

    labelled = ((labels_tgt != ignore_label) & (n_valid > 0)).astype(dtype)
    surrogate = combine(disagree)
    exact = combine((labels_warped != labels_tgt).astype(dtype))
    if weight is not None:
        w = c.shape("weight", weight, "h w").astype(dtype)
        fill = 0.0 if identity is None else combine(c.floating("identity", identity, "S h w", like=disagree))
        fill_exact = 0.0 if labels_identity is None else combine(
            (c.integer("labels_identity", labels_identity, "S h w") != labels_tgt).astype(dtype))
        surrogate, exact = w * surrogate + (1 - w) * fill, w * exact + (1 - w) * fill_exact
    surrogate = jnp.where(labelled > 0, surrogate, 0.0)
    exact = jnp.where(labelled > 0, exact, 0.0)
    n = jnp.maximum(jnp.sum(labelled), 1.0)
    maps = {"loss": surrogate, "exact": exact, "exact_value": jnp.sum(exact) / n}
    return jnp.sum(surrogate) / n, maps


def road_loss(depth: ArrayLike, labels: ArrayLike, *, classes: Sequence[int] = (sem.ROAD, sem.SIDEWALK)
              ) -> tuple[jax.Array, dict[str, jax.Array]]:
    r"""``L_road``, the paper's Eq. (10): on roads, the pixel above must not be nearer.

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
