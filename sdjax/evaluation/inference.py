"""Inference with a trained model: depth of single images, poses of adjacent frames.

Jitted once per model and input shape; runs on whatever device JAX has (CPU or GPU).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.models import poses_to_T_src_tgt
from sdjax.train.state import Model
from sdjax.train.step import predict_disparities


_JITTED: dict = {}


def _jitted(kind: str, model: Model):
    """One jitted function per model and kind (keyed by identity: models hold graphs)."""
    key = (kind, id(model))
    if key not in _JITTED:
        if kind == "depth":
            def run(params, images, semantics):
                return 1.0 / predict_disparities(model, params, images, semantics)[0]
        else:
            def run(params, stacks):
                B, F, H, W, C = stacks.shape
                x = jnp.transpose(stacks, (0, 2, 3, 1, 4)).reshape(B, H, W, F * C)
                return poses_to_T_src_tgt(model.pose_net(params)(x))  # [B, 2, 4, 4]: T_0_1, T_2_1
        _JITTED[key] = (model, jax.jit(run))  # the model is kept alive, so its id stays unique
    return _JITTED[key][1]


def jitted_depth(model: Model):
    """The jitted depth function ``(params, images [N,H,W,3], semantics [N,H,W]) -> depth [N,H,W]``."""
    return _jitted("depth", model)


def jitted_pose(model: Model):
    """The jitted pose function ``(params, stacks [N,3,H,W,3]) -> T_src_tgt [N,2,4,4]``."""
    return _jitted("pose", model)


def predict_depths(model: Model, params, images, semantics=None, *, batch_size: int = 8, progress=None) -> np.ndarray:
    """``[N, H, W, 3]`` images (and ``[N, H, W]`` trainIds for the dual encoder) -> ``[N, H, W]`` depth.

    ``images`` and ``semantics`` may be arrays or anything that slices into arrays (a lazy
    loader): they are read ``batch_size`` at a time.
    """
    if semantics is None and model.config.depth.semantic_encoder:
        raise ValueError("this model has a semantic encoder and needs a semantic map per image "
                         "(Cityscapes trainIds, see README 'Semantic maps')")
    if len(images) == 0:
        raise ValueError("predict_depths: no images")
    out = []
    for i in range(0, len(images), batch_size):
        x = np.asarray(images[i : i + batch_size], np.float32)
        s = np.zeros(x.shape[:3], np.int32) if semantics is None else np.asarray(semantics[i : i + batch_size], np.int32)
        n = len(x)
        if n < batch_size and len(images) > batch_size:  # pad: one compiled shape
            x = np.concatenate([x, np.repeat(x[-1:], batch_size - n, 0)])
            s = np.concatenate([s, np.repeat(s[-1:], batch_size - n, 0)])
        out.append(np.asarray(_jitted("depth", model)(params, x, s))[:n])
        if progress is not None:
            progress.update(n)
    return np.concatenate(out)


def predict_pair_poses(model: Model, params, images, *, batch_size: int = 8, progress=None) -> np.ndarray:
    """``[N, H, W, 3]`` consecutive frames -> ``[N - 1, 4, 4]`` transforms ``T_i_{i+1}``.

    The pose network sees 3-frame stacks; pair ``(i, i+1)`` is taken from the stack
    ``(i, i+1, i+2)`` (its ``T_0_1``), the last pair from the last stack's ``T_1_2``.
    ``images`` may be anything that slices into arrays.
    """
    N = len(images)
    if N < 3:
        raise ValueError(f"predict_pair_poses: the pose network needs at least 3 frames, got {N}")
    out = []
    for i in range(0, N - 2, batch_size):
        window = np.asarray(images[i : min(i + batch_size + 2, N)], np.float32)
        n = len(window) - 2
        idx = np.arange(n)
        if n < batch_size and N - 2 > batch_size:  # pad: one compiled shape
            idx = np.concatenate([idx, np.repeat(idx[-1:], batch_size - n)])
        stacks = window[idx[:, None] + np.arange(3)]
        out.append(np.asarray(_jitted("pose", model)(params, stacks), np.float64)[:n])
        if progress is not None:
            progress.update(n)
    T = np.concatenate(out)  # [N - 2, 2, 4, 4]: T_0_1 and T_2_1 (target to source) of each stack
    return np.concatenate([T[:, 0], np.linalg.inv(T[-1:, 1])])
