r"""The pose network: SfMLearner's, on the three frames stacked along the channels.

7 stride-2 convolutions (16, 32, 64, 128, 256, 256, 256 channels; kernels 7, 5, 3, ...,
ReLU after each), a 1x1 convolution to 6 numbers per adjacent pair, the spatial mean, and
a factor 0.01 (SfMLearner's, so initial poses are near the identity).

Direction convention. Frames ``0, 1, 2 = t-1, t, t+1``. The network predicts, for each
adjacent pair ``(k, k+1)``, the pose vector (``sdjax.geometry.pose_vec_to_mat``) of
``T_k_{k+1}``: the transform that maps points from frame ``k+1`` into frame ``k``. The
paper predicts "the relative poses between every two adjacent frames"; the training step
derives the target-to-source transforms from them:
``T_src_tgt[t-1] = T_0_1`` and ``T_src_tgt[t+1] = T_2_1 = inverse(T_1_2)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from sdjax import geometry as G

WIDTHS = (16, 32, 64, 128, 256, 256, 256)
KERNELS = (7, 5, 3, 3, 3, 3, 3)


class PoseNet(nnx.Module):
    """``PoseNet(width)(frames)``: ``[B, H, W, 9]`` -> ``[B, 2, 6]`` pose vectors of
    ``T_0_1`` and ``T_1_2``."""

    def __init__(self, width: float = 1.0, *, frames: int = 3, rngs: nnx.Rngs):
        if width <= 0:
            raise ValueError(f"PoseNet: argument `width` must be positive, got {width}")
        layers, prev = [], 3 * frames
        for c, k in zip(WIDTHS, KERNELS):
            c = max(1, int(round(c * width)))
            p = (k - 1) // 2
            layers.append(nnx.Conv(prev, c, (k, k), strides=(2, 2), padding=((p, p), (p, p)), rngs=rngs))
            prev = c
        self.layers = nnx.List(layers)
        self.pairs = frames - 1
        self.head = nnx.Conv(prev, 6 * self.pairs, (1, 1), rngs=rngs)

    def __call__(self, frames):
        x = frames
        for layer in self.layers:
            x = jax.nn.relu(layer(x))
        pose = jnp.mean(self.head(x), axis=(1, 2))
        return 0.01 * pose.reshape(-1, self.pairs, 6)


def poses_to_T_src_tgt(pose):
    """``[..., 2, 6]`` adjacent-pair pose vectors -> ``[..., 2, 4, 4]`` ``T_src_tgt`` for
    the sources ``t-1`` and ``t+1`` of the target ``t`` (see the module docstring)."""
    T_0_1 = G.pose_vec_to_mat(pose[..., 0, :])
    T_1_2 = G.pose_vec_to_mat(pose[..., 1, :])
    return jnp.stack([T_0_1, G.se3_inverse(T_1_2)], axis=-3)
