r"""The pose network: SfMLearner's, on the three frames stacked along the channels.

7 stride-2 convolutions (16, 32, 64, 128, 256, 256, 256 channels; kernels 7, 5, 3, ...,
ReLU after each), a 1x1 convolution to 6 numbers per adjacent pair, the spatial mean, and
output factors.

SfMLearner multiplies all six outputs by 0.01 and starts from a random head. sdjax's
defaults differ: the translation factor is 1 (rotation keeps 0.01), so the learned
translation reaches metres per frame quickly and the depth network's fixed range
(0.1-100 m) covers the scene (with 0.01 the translation creeps, and a scene scaled to
match it falls below the depth floor); the head starts at zero, so the first poses are
exactly the identity whatever the factor; and the frames enter in [-1, 1] (SfMLearner's
input range), not [0, 1]. The measurements: docs/measurements.md, "The pose network's
outputs".

The off-axis factor (``off_axis_scale``; 1 by default, the three axes alike) multiplies the
translation's x and y outputs apart from its z, the optical axis. A driving camera moves
along that axis: across it about a centimetre a frame against a metre forward (KITTI
odometry 00-10: median 0.4-1.1 cm, 99th percentile 2-11 cm, most on slow turns). From the
zero head, Adam first moves every head weight by about the learning rate whatever its
gradient, so the three translation outputs grow alike and the first poses are tens of
degrees off the axis; a sideways error that the flow of a near
scene allows then lingers. A factor of 0.03 gives each axis steps of its own size, as the
rotation factor does the rotation, and leaves the sideways motion reachable (a head output
of 1 is 3 cm). On KITTI's motion it more than halves the translation's direction error on
the held-out drives and lowers the real sequence 04 fit's, but the fits to the real city
clip score worse depth with it (docs/results.md, "The pose net's off-axis factor"). Not in
the paper.

Direction convention. Frames ``0, 1, 2 = t-1, t, t+1``. The network predicts, for each
adjacent pair ``(k, k+1)``, the pose vector (``sdjax.geometry.pose_vec_to_mat``) of
``T_k_{k+1}``: the transform that maps points from frame ``k+1`` into frame ``k``. The
paper predicts "the relative poses between every two adjacent frames"; the training step
derives the target-to-source transforms from them:
``T_src_tgt[t-1] = T_0_1`` and ``T_src_tgt[t+1] = T_2_1 = inverse(T_1_2)``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import nnx

from sdjax import geometry as G

WIDTHS = (16, 32, 64, 128, 256, 256, 256)
KERNELS = (7, 5, 3, 3, 3, 3, 3)


@dataclasses.dataclass(frozen=True)
class PoseNetConfig:
    """The pose network's options; the defaults are sdjax's (see the module docstring)."""

    # Channel multiplier of the seven convolutions.
    width: float = 1.0
    # Output factors on the translation and the rotation (SfMLearner, the paper's base:
    # 0.01 both).
    translation_scale: float = 1.0
    rotation_scale: float = 0.01
    # Factor on the translation's x and y (across the optical axis), relative to
    # translation_scale: 1.0 (the default) treats the three axes alike.
    off_axis_scale: float = 1.0
    # Start the head at zero, so the first poses are the identity (SfMLearner: random).
    zero_init: bool = True
    # Feed the frames as ``2 x - 1``, in [-1, 1] (SfMLearner), rather than in [0, 1].
    centred_inputs: bool = True

    def __post_init__(self):
        for name in ("width", "translation_scale", "rotation_scale", "off_axis_scale"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"PoseNetConfig.{name}: must be positive and finite, got {getattr(self, name)}")


class PoseNet(nnx.Module):
    """``PoseNet(config)(frames)``: ``[B, H, W, 3 F]`` frames in [0, 1] (``F`` of them stacked
    along the channels, 3 by default) -> ``[B, F - 1, 6]`` pose vectors of ``T_0_1``,
    ``T_1_2``, ...

    Args:
      config: the options (``PoseNetConfig``).
      frames: frames per stack.
    """

    def __init__(self, config: PoseNetConfig = PoseNetConfig(), *, frames: int = 3, rngs: nnx.Rngs):
        if not isinstance(config, PoseNetConfig):
            raise TypeError(f"PoseNet: argument `config` must be a PoseNetConfig, got {type(config).__name__}")
        layers, prev = [], 3 * frames
        for c, k in zip(WIDTHS, KERNELS):
            c = max(1, int(round(c * config.width)))
            p = (k - 1) // 2
            layers.append(nnx.Conv(prev, c, (k, k), strides=(2, 2), padding=((p, p), (p, p)), rngs=rngs))
            prev = c
        self.layers = nnx.List(layers)
        self.pairs = frames - 1
        self.head = nnx.Conv(prev, 6 * self.pairs, (1, 1), rngs=rngs,
                             **({"kernel_init": nnx.initializers.zeros_init()} if config.zero_init else {}))
        t, o = float(config.translation_scale), float(config.translation_scale * config.off_axis_scale)
        # The factors on (tx, ty, tz, rx, ry, rz).
        self.output_scale = (o, o, t) + (float(config.rotation_scale),) * 3
        self.centred_inputs = config.centred_inputs

    def __call__(self, frames):
        x = 2.0 * frames - 1.0 if self.centred_inputs else frames
        for layer in self.layers:
            x = jax.nn.relu(layer(x))
        pose = jnp.mean(self.head(x), axis=(1, 2))
        return pose.reshape(-1, self.pairs, 6) * jnp.asarray(self.output_scale, pose.dtype)


def poses_to_T_src_tgt(pose):
    """``[..., 2, 6]`` adjacent-pair pose vectors -> ``[..., 2, 4, 4]`` ``T_src_tgt`` for
    the sources ``t-1`` and ``t+1`` of the target ``t`` (see the module docstring)."""
    T_0_1 = G.pose_vec_to_mat(pose[..., 0, :])
    T_1_2 = G.pose_vec_to_mat(pose[..., 1, :])
    return jnp.stack([T_0_1, G.se3_inverse(T_1_2)], axis=-3)
