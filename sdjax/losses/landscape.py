"""The objective's landscape around the true geometry: every term at the truth and away.

A loss is right only if its minimum is the truth. ``probes`` perturbs a batch's true depth
and pose the ways a network errs: the depth scaled (the scale is free in monocular
training, so a term that changes with it prefers a size of the scene), every depth at one
far or one near plane, the depth range compressed or stretched about each frame's median
and the depth map blurred (a trained network's depth is both: its range narrower than the
truth's, its edges smeared), the pixels of one class pushed back (the thin poles and the cars
a trained network puts too far), the identity warp (no motion), and a velocity error along
each of the six pose axes, at two sizes. ``landscape`` evaluates every term of ``objective`` at
each probe; ``class_pull`` gives each term's gradient on one class's depth (which way a
term moves it). The landscape tests (``tests/losses/test_landscape.py``) and
``experiments/landscapes.py`` (many drives, each judged on its own) read them.
"""

from __future__ import annotations

import functools

import cv2
import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from sdjax import geometry as G
from sdjax import semantics as sem
from sdjax._checks import Contract
from sdjax.losses.objective import ObjectiveConfig, objective

#: Depth scale factors probed.
SCALES = (0.05, 0.2, 0.5, 0.8, 1.25, 2.0, 5.0, 20.0)
#: The pose axes: translation x (right), y (down), z (forward); rotation about each.
AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
#: Velocity errors a pose net really makes: metres per frame (20 % of KITTI's ~1 m/frame)
#: and radians per frame.
LARGE = {"t": 0.2, "r": 0.01}
SMALL = {"t": 0.05, "r": 0.003}
#: The uniform planes: the depth network's ceiling (everything far) and a plane nearer than
#: almost every street surface (the camera is 1.65 m above the road).
FAR_M, NEAR_M = 100.0, 2.0
#: Exponents of the depth range about each frame's median, ``m (D / m)^g``: 0.7 is about
#: what the main job's networks predict on KITTI's motion (their p95/p5 depth ratio 3.7-4.7
#: on the held-out drives, the truth's 6.4: exponents 0.70-0.83), 1.3 the other way.
RANGES = (0.7, 1.3)
#: Standard deviation (pixels) of the Gaussian blur of log depth in "depth blurred".
BLUR_PX = 2.0
#: ``(label, name, factor)``: every pixel labelled ``label`` at ``factor`` times its depth
#: (capped at ``FAR_M``) in the probe ``"<name> x<factor>"``. The main job's networks on
#: KITTI's motion put poles 2.0-2.4x too far and cars 1.3-1.5x (per-class abs_rel 1.0-1.4
#: and 0.32-0.48 on the held-out drives); poles are 2 % of those pixels and 15-18 % of the
#: error.
CLASS_PUSHES = ((sem.POLE, "poles", 2.3), (sem.CAR, "cars", 1.4))


def _depth_range(D: np.ndarray, g: float) -> np.ndarray:
    """``m (D / m)^g`` for each frame's median ``m``, in the network's range ``[0.1, FAR_M]``."""
    m = np.median(D, axis=(-2, -1), keepdims=True)
    return np.clip(m * (D / m) ** g, 0.1, FAR_M).astype(D.dtype)


def _blurred(D: np.ndarray, sigma: float) -> np.ndarray:
    """Each ``[H, W]`` depth map's log blurred by a Gaussian of ``sigma`` pixels (border reflected)."""
    flat = np.log(D.reshape(-1, *D.shape[-2:]).astype(np.float32))
    out = np.stack([cv2.GaussianBlur(d, (0, 0), sigma, borderType=cv2.BORDER_REFLECT) for d in flat])
    return np.exp(out).reshape(D.shape).astype(D.dtype)


def _pushed_back(D: np.ndarray, mask: np.ndarray, factor: float) -> np.ndarray:
    """``D`` with the pixels of ``mask`` at ``factor`` times their depth, capped at ``FAR_M``."""
    return np.where(mask, np.minimum(D * factor, FAR_M), D).astype(D.dtype)


def true_geometry(snippets) -> dict[str, np.ndarray]:
    """``landscape``'s inputs from snippets of the synthetic world (``SyntheticDrive[j]``
    dicts): ``images``, ``depths`` (the sky at ``FAR_M``, the depth network's ceiling; the
    rest clipped to 0.1..``FAR_M``), ``T_src_tgt``, ``semantics`` and ``K``, stacked along
    a first axis, float32 (labels int32)."""
    stack = lambda k: np.stack([s[k] for s in snippets])  # noqa: E731
    depths = np.where(stack("sky"), FAR_M, np.clip(stack("depth"), 0.1, FAR_M))
    return {"images": stack("images").astype(np.float32), "depths": depths.astype(np.float32),
            "T_src_tgt": stack("T_src_tgt").astype(np.float32), "semantics": stack("semantics").astype(np.int32),
            "K": stack("K").astype(np.float32)}


def velocity_error(T_src_tgt: ArrayLike, delta: ArrayLike) -> jax.Array:
    """The same pose error ``exp(delta)`` (``[6]``, translation then rotation) on both
    adjacent pairs of ``T_src_tgt [..., 2, 4, 4]`` (sources t-1 and t+1): ``T_0_1 E`` and
    ``T_1_2 E``, what a pose net that misjudges the motion predicts; ``[..., 2, 4, 4]``."""
    E = G.pose_vec_to_mat(jnp.asarray(delta, jnp.float32))
    T_0_1, T_1_2 = T_src_tgt[..., 0, :, :], G.se3_inverse(T_src_tgt[..., 1, :, :])
    return jnp.stack([T_0_1 @ E, G.se3_inverse(T_1_2 @ E)], axis=-3)


def probes(depths: ArrayLike, T_src_tgt: ArrayLike, *, semantics: ArrayLike | None = None
           ) -> dict[str, tuple[jax.Array, jax.Array]]:
    """``name -> (depths, T_src_tgt)``: the truth and its perturbations, each the inputs'
    shapes (``depths [..., 3, H, W]``, ``T_src_tgt [..., 2, 4, 4]``). Names: ``truth``,
    ``depth xK`` for K in ``SCALES``, ``everything far`` / ``everything near`` (every
    depth at ``FAR_M`` / ``NEAR_M``), ``depth range ^G`` for G in ``RANGES``, ``depth
    blurred`` (``BLUR_PX``), ``identity warp``, and ``<axis> <+|-><large|small>`` for every
    axis of ``AXES``; with ``semantics`` (the labels, ``depths``' shape), also ``<name>
    x<factor>`` for each class of ``CLASS_PUSHES`` that has a pixel there (the pixels as
    labelled: with noisy labels, what a network that reads them would push back)."""
    D, T = jnp.asarray(depths), jnp.asarray(T_src_tgt)
    out = {"truth": (D, T)}
    for k in SCALES:
        out[f"depth x{k}"] = (D * k, T)
    out["everything far"] = (jnp.full_like(D, FAR_M), T)
    out["everything near"] = (jnp.full_like(D, NEAR_M), T)
    host = np.asarray(D)
    for g in RANGES:
        out[f"depth range ^{g}"] = (jnp.asarray(_depth_range(host, g)), T)
    out["depth blurred"] = (jnp.asarray(_blurred(host, BLUR_PX)), T)
    if semantics is not None:
        labels = np.asarray(semantics)
        if labels.shape != host.shape:
            raise ValueError(f"probes: semantics must have the depths' shape {host.shape}, got {labels.shape}")
        for label, name, factor in CLASS_PUSHES:
            if np.any(labels == label):
                out[f"{name} x{factor}"] = (jnp.asarray(_pushed_back(host, labels == label, factor)), T)
    out["identity warp"] = (D, jnp.broadcast_to(jnp.eye(4, dtype=T.dtype), T.shape))
    for size_name, sizes in (("large", LARGE), ("small", SMALL)):
        for i, axis in enumerate(AXES):
            for sign in (-1, 1):
                delta = np.zeros(6, np.float32)
                delta[i] = sign * sizes[axis[0]]
                out[f"{axis} {'+' if sign > 0 else '-'}{size_name}"] = (D, velocity_error(T, delta))
    return out


def _snippets(fn: str, images, depths, T_src_tgt, semantics, K):
    """The snippets' arrays checked at ``fn``'s door (shapes as ``landscape`` documents)."""
    c = Contract(fn)
    images = c.floating("images", images, "n 3 h w 3")
    return (images, c.floating("depths", depths, "n 3 h w", like=images),
            c.floating("T_src_tgt", T_src_tgt, "n 2 4 4", like=images), c.integer("semantics", semantics, "n 3 h w"),
            c.floating("K", K, "n 3 3", like=images))


def landscape(images: ArrayLike, depths: ArrayLike, T_src_tgt: ArrayLike, semantics: ArrayLike, K: ArrayLike, *,
              config: ObjectiveConfig = ObjectiveConfig()) -> dict[str, dict[str, np.ndarray]]:
    """Every term of ``objective`` at every probe of a batch of snippets with their true
    geometry: ``name -> {term: [N] per snippet}``.

    Args:
      images: ``[N, 3, H, W, 3]`` snippets (t-1, t, t+1).
      depths: ``[N, 3, H, W]`` true depths (the sky at the network's ceiling, say).
      T_src_tgt: ``[N, 2, 4, 4]`` true target-to-source transforms.
      semantics: ``[N, 3, H, W]`` integer labels.
      K: ``[N, 3, 3]`` intrinsics.
      config: the objective's settings (``key=None``: the auto-mask's tie-break off, so the
        values are deterministic).
    """
    images, depths, T_src_tgt, semantics, K = _snippets("landscape", images, depths, T_src_tgt, semantics, K)
    named = probes(depths, T_src_tgt, semantics=semantics)
    names = list(named)
    D = jnp.stack([named[n][0] for n in names])
    T = jnp.stack([named[n][1] for n in names])

    values = jax.device_get(_evaluator(config)(images, D, T, semantics, K))
    return {n: {k: np.asarray(v[i]) for k, v in values.items()} for i, n in enumerate(names)}


#: Terms ``class_pull`` differentiates (L_road sees no class but the road's).
PULL_TERMS = ("img", "ss", "3d", "smooth")


def class_pull(images: ArrayLike, depths: ArrayLike, T_src_tgt: ArrayLike, semantics: ArrayLike, K: ArrayLike, *,
               label: int, factors: tuple[float, ...], config: ObjectiveConfig = ObjectiveConfig()
               ) -> dict[float, dict[str, np.ndarray]]:
    """Which way each term moves one class's depth: ``factor -> {term: [N] per snippet}``.

    With every pixel labelled ``label`` at ``factor`` times its true depth (capped at
    ``FAR_M``; the rest of the scene at the truth, as in the class probes), the derivative
    of each weighted term (``config``'s weights, ``PULL_TERMS``) with respect to the log
    depth of those pixels, summed over them in all three frames. Positive: gradient descent
    brings the class nearer; at ``factor`` 1, a term with a negative value pushes the truth
    away. Where the landscape asks whether the truth is lowest, this asks what a network
    that has the class too far is told locally.

    Args: as ``landscape``; ``label`` a trainId (e.g. ``semantics.POLE``).
    """
    images, depths, T_src_tgt, semantics, K = _snippets("class_pull", images, depths, T_src_tgt, semantics, K)
    host, mask = np.asarray(depths), np.asarray(semantics) == label
    out = {}
    for factor in factors:
        D = _pushed_back(host, mask, factor)
        grads = jax.device_get(_pull(config)(images, D, T_src_tgt, semantics, K))
        # d/d log D = D d/dD, summed over the class's pixels.
        out[factor] = {t: np.sum(np.where(mask, g * D, 0.0), axis=(1, 2, 3)) for t, g in grads.items()}
    return out


@functools.lru_cache(maxsize=8)
def _pull(config: ObjectiveConfig):
    """``{term: d(weight * term)/dD}`` per snippet, jitted once per config (and shape)."""
    terms = [t for t in PULL_TERMS if t in config.terms]

    def run(images, D, T, semantics, K):
        # One jax.grad per term: the training form of the gradient. A jax.jacrev of all
        # terms at once (one forward pass) is what XLA:CPU's YNN reduce fusions got wrong
        # (zero rows; SDJAX_YNN_REDUCE=0 turns them off: sdjax._xla_cpu).
        def grads(im, d, tt, lab, k):
            return {t: jax.grad(lambda dd: config.weight(t) * objective(im, dd, tt, lab, k, key=None,  # noqa: B023
                                                                        config=config)[1][t])(d) for t in terms}
        return jax.vmap(grads)(images, D, T, semantics, K)

    return jax.jit(run)


@functools.lru_cache(maxsize=8)
def _evaluator(config: ObjectiveConfig):
    """Every term at every probe, jitted once per config (and shape): one program for all
    probes (``lax.map``), reused by every batch of the same shape."""

    def run(images, D, T, semantics, K):
        def one(probe):
            d, t = probe
            f = lambda im, dd, tt, lab, k: objective(im, dd, tt, lab, k, key=None, config=config)[1]  # noqa: E731
            return jax.vmap(f)(images, d, t, semantics, K)

        return jax.lax.map(one, (D, T))

    return jax.jit(run)
