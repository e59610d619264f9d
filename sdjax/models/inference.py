"""Inference with trained parameters: depth of single images, poses of adjacent frames.

Host-side loops over ``Model.jitted_depth`` / ``Model.jitted_pose`` (compiled once per
model and input shape, on whatever device JAX has), reading their inputs a batch at a
time so a lazy loader of files works as well as an array.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sdjax.models.model import Model


def _check_progress(progress) -> None:
    if progress is not None and not callable(getattr(progress, "update", None)):
        raise TypeError(f"progress: expected an object with an update(n) method (e.g. tqdm), got {type(progress).__name__}")


def predict_depths(model: Model, params, images: Sequence[Any], semantics: Sequence[Any] | None = None, *,
                   batch_size: int = 8, progress=None) -> np.ndarray:
    """``[N, H, W, 3]`` images (and ``[N, H, W]`` trainIds for the dual encoder) -> ``[N, H, W]`` depth.

    ``images`` and ``semantics`` may be arrays or anything that slices into arrays (a lazy
    loader): they are read ``batch_size`` at a time. The last partial batch is padded, so
    one shape is compiled.
    """
    if semantics is None and model.depth_config.semantic_encoder:
        raise ValueError("predict_depths: this model has a semantic encoder and needs `semantics`, a map of "
                         "Cityscapes trainIds per image (docs/kitti.md, 'Semantic maps')")
    if len(images) == 0:
        raise ValueError("predict_depths: `images` is empty")
    if batch_size < 1:
        raise ValueError(f"predict_depths: batch_size must be >= 1, got {batch_size}")
    _check_progress(progress)
    out = []
    for i in range(0, len(images), batch_size):
        x = np.asarray(images[i : i + batch_size], np.float32)
        s = np.zeros(x.shape[:3], np.int32) if semantics is None else np.asarray(semantics[i : i + batch_size], np.int32)
        n = len(x)
        if n < batch_size and len(images) > batch_size:  # pad: one compiled shape
            x = np.concatenate([x, np.repeat(x[-1:], batch_size - n, 0)])
            s = np.concatenate([s, np.repeat(s[-1:], batch_size - n, 0)])
        out.append(np.asarray(model.jitted_depth(params, x, s))[:n])
        if progress is not None:
            progress.update(n)
    return np.concatenate(out)


#: How ``predict_pair_poses`` forms a pair from the stacks that hold it.
PAIRS = ("first", "second", "mean")


def mean_pose(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``[..., 4, 4]`` rigid transforms, two estimates of one motion -> their mean: the
    rotations' geodesic midpoint, the translations' mean (float64).

    For two rotations the nearest rotation to ``(R_a + R_b) / 2`` (its polar factor) is
    ``R_a exp(log(R_a^T R_b) / 2)``, the midpoint on the geodesic, wherever they are less
    than 180 degrees apart (it is undefined at 180 degrees).
    """
    T_a, T_b = np.asarray(T_a, np.float64), np.asarray(T_b, np.float64)
    U, _, Vt = np.linalg.svd(T_a[..., :3, :3] + T_b[..., :3, :3])
    U[..., :, 2] *= np.sign(np.linalg.det(U @ Vt))[..., None]  # a rotation, not a reflection, at any angle
    out = T_a.copy()
    out[..., :3, :3] = U @ Vt
    out[..., :3, 3] = 0.5 * (T_a[..., :3, 3] + T_b[..., :3, 3])
    return out


def predict_pair_poses(model: Model, params, images: Sequence[Any], *, batch_size: int = 8,
                       pairs: str = "first", progress=None) -> np.ndarray:
    """``[N, H, W, 3]`` consecutive frames -> ``[N - 1, 4, 4]`` transforms ``T_i_{i+1}`` (float64).

    The pose network sees 3-frame stacks, so each pair but the first and the last is in
    two of them: the first pair of ``(i, i+1, i+2)`` (its ``T_0_1``) and the second of
    ``(i-1, i, i+1)`` (the inverse of its ``T_2_1``). The paper does not say which a
    5-frame snippet uses. ``pairs="first"`` (the default) takes each pair where it is a
    stack's first, ``"second"`` where it is a stack's second (the sequence's first pair
    and last pair, in one stack only, are taken from it either way), and ``"mean"`` the
    mean of the two (``mean_pose``): the network's two readings of one motion
    (docs/evaluation.md says what each scores). ``images`` may be anything that slices
    into arrays.
    """
    N = len(images)
    if N < 3:
        raise ValueError(f"predict_pair_poses: the pose network needs at least 3 frames, got {N}")
    if batch_size < 1:
        raise ValueError(f"predict_pair_poses: batch_size must be >= 1, got {batch_size}")
    if pairs not in PAIRS:
        raise ValueError(f"predict_pair_poses: pairs must be one of {', '.join(map(repr, PAIRS))}, got {pairs!r}")
    _check_progress(progress)
    out = []
    for i in range(0, N - 2, batch_size):
        window = np.asarray(images[i : min(i + batch_size + 2, N)], np.float32)
        n = len(window) - 2
        idx = np.arange(n)
        if n < batch_size and N - 2 > batch_size:  # pad: one compiled shape
            idx = np.concatenate([idx, np.repeat(idx[-1:], batch_size - n)])
        stacks = window[idx[:, None] + np.arange(3)]
        out.append(np.asarray(model.jitted_pose(params, stacks), np.float64)[:n])
        if progress is not None:
            progress.update(n)
    T = np.concatenate(out)  # [N - 2, 2, 4, 4]: T_0_1 and T_2_1 (target to source) of each stack
    first = np.concatenate([T[:, 0], np.linalg.inv(T[-1:, 1])])
    if pairs == "first":
        return first
    second = np.concatenate([T[:1, 0], np.linalg.inv(T[:, 1])])  # pair i from the stack centred on i
    return second if pairs == "second" else mean_pose(first, second)
