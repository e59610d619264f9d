"""The training state pytree and how it is built from a config."""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax
from flax import nnx

from sdjax.config import TrainConfig
from sdjax.models import DepthNet, PoseNet


@flax.struct.dataclass
class TrainState:
    """Everything that changes during training (a pytree; checkpointed whole).

    Attributes:
      params: ``{"depth": ..., "pose": ...}`` parameter states of the two networks.
      opt_state: the Optax state.
      step: number of steps taken (int32 scalar).
      key: raw ``uint32[2]`` PRNG key (per step: ``fold_in(key, step)``).
    """

    params: Any
    opt_state: Any
    step: jax.Array
    key: jax.Array


@dataclasses.dataclass(frozen=True)
class Model:
    """The static half of the networks (NNX graph definitions) and the optimizer."""

    depth_graph: Any
    pose_graph: Any
    optimizer: optax.GradientTransformation
    config: TrainConfig

    def depth_net(self, params) -> DepthNet:
        return nnx.merge(self.depth_graph, params["depth"])

    def pose_net(self, params) -> PoseNet:
        return nnx.merge(self.pose_graph, params["pose"])


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    lr = config.lr
    if config.lr_schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.lr, config.steps)
    return optax.adam(lr, b1=config.b1, b2=config.b2)


def create(config: TrainConfig) -> tuple[Model, TrainState]:
    """Initialises both networks (seeded by ``config.seed``) and the optimizer."""
    rngs = nnx.Rngs(config.seed)
    depth = DepthNet(config.depth, rngs=rngs)
    pose = PoseNet(config.pose_width, translation_scale=config.pose_translation_scale,
                   rotation_scale=config.pose_rotation_scale, zero_init=config.pose_zero_init,
                   centred_inputs=config.pose_centred_inputs, rngs=rngs)
    depth_graph, depth_params = nnx.split(depth, nnx.Param)
    pose_graph, pose_params = nnx.split(pose, nnx.Param)
    params = {"depth": depth_params, "pose": pose_params}
    optimizer = make_optimizer(config)
    state = TrainState(params=params, opt_state=optimizer.init(params), step=jnp.zeros((), jnp.int32),
                       key=jax.random.key_data(jax.random.key(config.seed + 1)))
    return Model(depth_graph, pose_graph, optimizer, config), state
