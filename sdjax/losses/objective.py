r"""The paper's total loss, Eq. (15) (Sec. 3.4): ``L = l1 L_img + l2 L_ss + l3 L_3D + l4 L_road + l5 L_smooth``.

One example of a three-frame snippet ``(t-1, t, t+1)``, frame 1 the target. Multi-scale,
the Monodepth2 way: each decoder scale's depth is upsampled (bilinear, half-pixel
centres) to the input resolution and every warp-based term (``L_img``, ``L_ss``,
``L_3D``) and ``L_road`` is computed there; the smoothness term is computed at each
scale's own resolution against the image resized to it and weighted by ``1 / 2^s``; the
total is the mean over scales. (The paper, in TensorFlow after SfMLearner, does not say
how it handles scales; SfMLearner computed each scale at its own resolution, Monodepth2
showed that upsampling removes texture-copy artefacts.) ``config.scales`` keeps the
finest few of the scales given (all by default).

Batch it with ``jax.vmap(functools.partial(objective, config=config))``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from sdjax import geometry as G
from sdjax import sampling
from sdjax._checks import Contract
from sdjax import semantics as sem
from sdjax.losses.photometric import AUTOMASK_FILLS, image_loss, reprojection_error
from sdjax.losses.points import POINT_ERRORS, point_loss
from sdjax.losses.semantic import REDUCTIONS, road_loss, semantic_loss, semantic_mismatch_mask, smoothed_label_distance
from sdjax.losses.smoothness import smoothness_loss

__all__ = ["TERMS", "ObjectiveConfig", "objective", "warp_source"]

#: The paper's five terms, in the order of its total loss.
TERMS = ("img", "ss", "3d", "road", "smooth")
#: The L_ss surrogates (ObjectiveConfig.ss_surrogate).
SS_SURROGATES = ("smoothed", "bilinear")
#: Frame indices of the sources and the target in a snippet (t-1, t, t+1).
SOURCES, TARGET = (0, 2), 1


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Weights, switches and constants of the total loss; defaults are the paper's."""

    # Terms computed and summed; the paper's ablations use subsets, e.g. ("img", "smooth").
    terms: tuple[str, ...] = TERMS
    # The paper's lambda_1 .. lambda_5 (L_img, L_ss, L_3D, L_road, L_smooth).
    w_img: float = 1.0
    w_ss: float = 0.1
    w_3d: float = 0.1
    w_road: float = 0.1
    w_smooth: float = 1e-3
    # Use the semantic mismatch mask M in mre and mpe (False: M only marks unusable
    # samples, i.e. Monodepth2's L_p for L_img).
    semantic_mask: bool = True
    # Monodepth2's auto-mask bracket in L_img.
    automask: bool = True
    # What an auto-masked pixel contributes to L_img: "identity" (sdjax's default,
    # Monodepth2's code: the per-pixel minimum of the warped and the un-warped error, so a
    # masked pixel costs its identity error) or "zero" (the paper's Eq. 9 as written: the
    # bracket times the error; wrong motions that mask more pixels then score lower).
    automask_fill: str = "identity"
    # Training steps at the start without the auto-mask (0: the paper, always on). At the
    # zero-motion start the auto-masked loss is lowered by *any* small motion (each pixel
    # keeps whichever of warped and identity is lower), and most by a sideways one, whose
    # uniform flow helps half the pixels at once; without the mask the true forward motion
    # wins. A short warm-up lets the pose find the true direction first.
    automask_warmup: int = 50
    # Which terms the auto-mask gates: "all" (sdjax's default: also L_ss, where a masked
    # pixel costs its un-warped value, and L_3D, where it drops out) or "img" (the paper:
    # L_img only). Objects moving with the camera look static: their labels and depths
    # match at zero flow, so ungated L_ss and L_3D push them to infinity
    # (docs/measurements.md, "The auto-mask's scope").
    automask_scope: str = "all"
    # L_ss over the two sources: "mean" (sdjax's default: minimum at the true geometry) or
    # "min" (the paper's Eq. 7; not minimised at the truth, see semantic_loss).
    ss_reduce: str = "mean"
    # L_ss surrogate: "smoothed" (sdjax's default, smoothed_label_distance: unbiased at
    # label boundaries) or "bilinear" (1 - bilinearly warped one-hot at the target class).
    ss_surrogate: str = "smoothed"
    # L_ss leaves out samples outside the source image (True, sdjax's default) or counts
    # the border labels they take (False, the paper's text, which does not discuss them).
    ss_valid_only: bool = True
    # L_3D's point error: "relative" (sdjax's default: pe divided by the mean depth of the
    # two points, invariant to the monocular scale) or "metric" (the paper's pe in metres,
    # which a smaller scene always lowers).
    point_error: str = "relative"
    # SSIM weight alpha in re (Eq. 2).
    alpha: float = 0.85
    # The paper's b, added to re where M = 1; must exceed any re (re <= 1).
    b: float = 2.0
    # The paper's h, added to pe where M = 1; must exceed any pe (metres).
    h: float = 1e3
    # Standard deviation of the auto-mask tie-break noise (Monodepth2: 1e-5).
    noise_scale: float = 1e-5
    # Sum the exact Iverson forms of L_ss / L_road instead of the surrogates. They pass
    # no gradient: for checking the surrogates, not for training.
    exact_ss: bool = False
    exact_road: bool = False
    # Labels that count as road for L_road (Cityscapes trainIds road, sidewalk).
    road_classes: tuple[int, ...] = (sem.ROAD, sem.SIDEWALK)
    # Number of semantic classes (one-hot width of the warped labels for the exact L_ss).
    num_classes: int = sem.NUM_CLASSES
    # How many of the given depth scales, finest first, the loss is computed at (the paper
    # does not say; Monodepth2 and sdjax's default: all four of the decoder's). On the
    # synthetic world at the main job's size the finest alone trains better depth in less
    # time per step; on real KITTI frames it is worse (docs/results.md, "One loss scale").
    scales: int = 4

    def __post_init__(self):
        unknown = [t for t in self.terms if t not in TERMS]
        if unknown or not self.terms:
            raise ValueError(f"ObjectiveConfig.terms: expected a non-empty subset of {TERMS}, got {self.terms!r}")
        for name in ("b", "h", "alpha", "w_img", "w_ss", "w_3d", "w_road", "w_smooth", "noise_scale"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"ObjectiveConfig.{name}: must be a finite number, got {getattr(self, name)}")
        bad = [c for c in self.road_classes if not 0 <= c < sem.NUM_CLASSES]
        if bad or not self.road_classes:
            raise ValueError(f"ObjectiveConfig.road_classes: expected trainIds in 0..{sem.NUM_CLASSES - 1} "
                             f"({', '.join(f'{i} {n}' for i, n in enumerate(sem.CLASSES[:2]))}, ...), got "
                             f"{tuple(self.road_classes)!r}")
        if self.b <= 1.0:
            raise ValueError(f"ObjectiveConfig.b: must exceed every re (which is <= 1), got {self.b}")
        if self.h <= 0:
            raise ValueError(f"ObjectiveConfig.h: must be positive (metres), got {self.h}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"ObjectiveConfig.alpha: must lie in [0, 1], got {self.alpha}")
        for name, allowed in (("automask_fill", AUTOMASK_FILLS), ("automask_scope", ("img", "all")),
                              ("ss_reduce", REDUCTIONS),
                              ("ss_surrogate", SS_SURROGATES),
                              ("point_error", POINT_ERRORS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"ObjectiveConfig.{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        if isinstance(self.scales, bool) or not isinstance(self.scales, int) or self.scales < 1:
            raise ValueError(f"ObjectiveConfig.scales: must be a whole number of scales >= 1, got {self.scales!r}")
        if self.automask_warmup < 0:
            raise ValueError(f"ObjectiveConfig.automask_warmup: must be >= 0 steps, got {self.automask_warmup}")
        for name in ("w_img", "w_ss", "w_3d", "w_road", "w_smooth", "noise_scale"):
            if getattr(self, name) < 0:
                raise ValueError(f"ObjectiveConfig.{name}: must be >= 0, got {getattr(self, name)}")

    def weight(self, term: str) -> float:
        return getattr(self, f"w_{term}")


def warp_source(depth_tgt: ArrayLike, T_src_tgt: ArrayLike, K: ArrayLike, image_src: ArrayLike, labels_src: ArrayLike,
                *, num_classes: int | None = None, labels_tgt: ArrayLike | None = None,
                label_distance: bool = False, ss_impl: str = "auto") -> dict[str, jax.Array]:
    r"""Synthesises the target view from one source: :math:`\hat I_{t'\to t}`, :math:`\hat S_{t'\to t}`.

    Args:
      depth_tgt: ``[h, w]`` target depth.
      T_src_tgt: ``[4, 4]`` target-to-source transform (the paper's :math:`\hat T_{t\to t'}`).
      K: ``[3, 3]`` intrinsics.
      image_src: ``[h, w, 3]`` source image.
      labels_src: ``[h, w]`` integer source labels.
      num_classes: also warp the one-hot labels bilinearly (for the ``L_ss`` surrogate).
      labels_tgt: ``[h, w]`` target labels: also return ``agreement``, the bilinearly
        warped one-hot read at the target's class (what ``L_ss`` needs of the one-hot
        warp, computed without it).
      label_distance: with ``labels_tgt`` (and ``num_classes``), return
        ``smoothed_label_distance`` as ``distance`` instead of ``agreement``.
      ss_impl: ``smoothed_label_distance``'s ``impl``.

    Returns:
      dict with ``uv`` ``[h, w, 2]``, ``points_src`` ``[h, w, 3]``, ``valid`` (in the source
      image and in front of its camera), ``image``, ``labels`` (nearest) and, if asked,
      ``onehot`` ``[h, w, num_classes]``.
    """
    uv, points_src, in_front = G.reproject(depth_tgt, T_src_tgt, K)
    image, in_bounds = sampling.bilinear(image_src, uv)
    labels, _ = sampling.nearest(labels_src, uv)
    out = {"uv": uv, "points_src": points_src, "valid": in_front & in_bounds, "image": image, "labels": labels}
    if num_classes is not None and not label_distance:
        onehot = (labels_src[..., None] == jnp.arange(num_classes)).astype(image_src.dtype)
        out["onehot"], _ = sampling.bilinear(onehot, uv)
    if labels_tgt is not None and label_distance:
        out["distance"] = smoothed_label_distance(labels_tgt, labels_src, uv, num_classes=num_classes or sem.NUM_CLASSES,
                                                  dtype=image_src.dtype, impl=ss_impl)
    elif labels_tgt is not None:
        out["agreement"] = sampling.bilinear_label_agreement(labels_src, uv, labels_tgt, dtype=image_src.dtype)
    return out


def _resize(x, shape):
    return x if x.shape == tuple(shape) else jax.image.resize(x, shape, method="linear")


def objective(images: ArrayLike, depths: ArrayLike | Sequence[ArrayLike], T_src_tgt: ArrayLike, semantics: ArrayLike,
              K: ArrayLike, *, key: jax.Array | None = None, step: ArrayLike | None = None,
              config: ObjectiveConfig = ObjectiveConfig(), ss_impl: str = "auto"
              ) -> tuple[jax.Array, dict[str, jax.Array], dict[str, jax.Array]]:
    r"""The total loss of one snippet, every term, and the per-pixel maps of the finest scale.

    Args:
      images: ``[3, H, W, 3]`` frames ``t-1, t, t+1`` in [0, 1].
      depths: ``[3, H, W]`` depth of the three frames, or a sequence of such arrays, one
        per decoder scale (finest first, ``[3, h_s, w_s]``); the first ``config.scales``
        are used.
      T_src_tgt: ``[2, 4, 4]`` target-to-source transforms for the sources ``t-1, t+1``.
      semantics: ``[3, H, W]`` integer labels (Cityscapes trainIds, 255 ignore).
      K: ``[3, 3]`` intrinsics at ``H x W``.
      key: PRNG key for the auto-mask tie-break (None: no noise).
      step: the training step (an integer, may be traced) for ``config.automask_warmup``;
        None: past the warm-up.
      config: weights, switches and constants.
      ss_impl: how the smoothed L_ss distance is computed (``smoothed_label_distance``'s
        ``impl``: "auto", "native" or "xla"); the same values to float rounding.

    Returns:
      ``(total, terms, maps)``: the scalar; a dict with each computed term (mean over
      scales; ``ss_exact`` and ``road_exact`` for the exact brackets, ``automask`` and
      ``mismatch`` the kept / masked fractions); the finest scale's per-pixel maps.
    """
    c = Contract("objective")
    images = c.floating("images", images, "3 H W 3")
    if not isinstance(depths, Sequence):
        depths = (depths,)
    depths = [c.floating(f"depths[{s}]", d, "3 _ _", like=images) for s, d in enumerate(depths)][:config.scales]
    T_src_tgt = c.floating("T_src_tgt", T_src_tgt, "2 4 4", like=images)
    semantics = c.integer("semantics", semantics, "3 H W")
    K = c.floating("K", K, "3 3", like=images)
    _, H, W, _ = images.shape
    terms = config.terms
    src = jnp.asarray(SOURCES)
    I_t, S_t = images[TARGET], semantics[TARGET]
    I_src, S_src = images[src], semantics[src]
    T_tgt_src = G.se3_inverse(T_src_tgt)
    want_agreement = "ss" in terms and not config.exact_ss
    smoothed = want_agreement and config.ss_surrogate == "smoothed"
    re_identity = None
    if "img" in terms and config.automask:
        # The un-warped error depends on no prediction: once for every scale.
        re_identity = jax.vmap(lambda p: reprojection_error(I_t, p, alpha=config.alpha))(I_src)

    gated = "img" in terms and config.automask and config.automask_scope == "all"
    ss_identity = None
    if "ss" in terms and gated:
        # L_ss of the un-warped sources: the fill of auto-masked pixels (no prediction in it).
        grid = G.pixel_grid(H, W, dtype=images.dtype)
        if smoothed:
            dist = jax.vmap(lambda lab: smoothed_label_distance(S_t, lab, grid, num_classes=config.num_classes,
                                                                dtype=images.dtype, impl=ss_impl))(S_src)
        else:
            dist = 1.0 - jax.vmap(lambda lab: sampling.bilinear_label_agreement(lab, grid, S_t, dtype=images.dtype))(S_src)
        ss_identity = {"identity": dist, "labels_identity": S_src}
    automask_weight = None
    if step is not None and config.automask_warmup > 0:
        automask_weight = (jnp.asarray(step) >= config.automask_warmup).astype(images.dtype)
    def one_scale(D, k):
        """Every warp-based term and L_road at one scale's depth ``D`` ``[3, H, W]``
        (upsampled to the input): vmapped over the scales, so the program holds each term
        once rather than once per scale."""
        warp = jax.vmap(
            lambda T, im, lab: warp_source(D[TARGET], T, K, im, lab, labels_tgt=S_t if want_agreement else None,
                                           num_classes=config.num_classes if smoothed else None,
                                           label_distance=smoothed, ss_impl=ss_impl)
        )(T_src_tgt, I_src, S_src)
        if config.semantic_mask:
            M = semantic_mismatch_mask(S_t, warp["labels"], warp["valid"])
        else:
            M = (~warp["valid"]).astype(jnp.float32)
        values, scale_maps = {"mismatch": jnp.mean(jnp.min(M, axis=0))}, {"mismatch": M, "depth": D[TARGET]}
        gate = None
        if "img" in terms:
            v, m = image_loss(I_t, warp["image"], I_src, M, alpha=config.alpha, b=config.b,
                              automask=config.automask, automask_fill=config.automask_fill,
                              automask_weight=automask_weight, key=k,
                              noise_scale=config.noise_scale, identity_error=re_identity)
            values.update(img=v, automask=jnp.mean(m["automask"]))
            if gated:
                gate = m["automask"]
            scale_maps.update({f"img_{n}": x for n, x in m.items()})
        if "ss" in terms:
            ss_valid = warp["valid"] if config.ss_valid_only else None
            fill = ss_identity or {}
            if smoothed:
                disagreement = {"distance": warp["distance"]}
            elif want_agreement:
                disagreement = {"agreement": warp["agreement"]}
            else:
                disagreement = {"onehot_warped": jax.nn.one_hot(warp["labels"], config.num_classes, dtype=images.dtype)}
            v, m = semantic_loss(S_t, warp["labels"], **disagreement, valid=ss_valid, weight=gate, **fill,
                                 reduce=config.ss_reduce)
            values.update(ss=m["exact_value"] if config.exact_ss else v, ss_exact=m["exact_value"])
            scale_maps.update(ss=m["loss"], ss_exact=m["exact"])
        if "3d" in terms:
            v, m = point_loss(G.backproject(D[TARGET], K), D[src], warp["uv"], T_tgt_src, M, K, h=config.h,
                              error=config.point_error, weight=gate)
            values["3d"] = v
            scale_maps.update({f"3d_{n}": x for n, x in m.items()})
        if "road" in terms:
            v, m = road_loss(D[TARGET], S_t, classes=config.road_classes)
            values.update(road=m["exact_value"] if config.exact_road else v, road_exact=m["exact_value"])
            scale_maps.update(road=m["loss"], road_exact=m["exact"])
        scale_maps.update({"warped": warp["image"], "warped_labels": warp["labels"], "uv": warp["uv"],
                           "valid": warp["valid"]})
        return values, scale_maps

    n = len(depths)
    Ds = jnp.stack([_resize(d, (3, H, W)) for d in depths])
    # Each scale's own tie-break noise (fold_in(key, s)); without a key, none.
    keys = jnp.stack([jax.random.fold_in(key, s) for s in range(n)]) if key is not None else None
    values, scale_maps = jax.vmap(one_scale, in_axes=(0, None if keys is None else 0))(Ds, keys)
    out = {name: jnp.mean(v) for name, v in values.items()}
    maps = jax.tree.map(lambda x: x[0], scale_maps)
    if "smooth" in terms:
        # At each scale's own resolution, so not vmapped; weighted by 1 / 2^s.
        smooth = []
        for s, depth_s in enumerate(depths):
            h_s, w_s = depth_s.shape[1:]
            v, m = smoothness_loss(1.0 / depth_s[TARGET], _resize(I_t, (h_s, w_s, 3)))
            smooth.append(v / 2**s)
            if s == 0:
                maps["smooth"] = m["loss"]
        out["smooth"] = jnp.mean(jnp.stack(smooth))
    total = sum(config.weight(t) * out[t] for t in terms)
    out["total"] = total
    return total, out, maps
