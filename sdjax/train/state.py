"""The training state pytree and how it, the networks and the optimizer are built from a
config."""

from __future__ import annotations

import functools
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from sdjax.config import TrainConfig
from sdjax.models import Model, init_model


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


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Adam with the config's betas and epsilon, at a constant or cosine-decayed learning
    rate; the pose network's at ``pose_lr_factor`` times the depth network's.

    At a factor of 1 this is one ``optax.adam`` over both networks (the paper's), otherwise
    an ``optax.multi_transform`` of two, labelled by network. Equal settings give the same
    object, so that ``make_train_step`` finds the step it already traced for them."""
    cosine_steps = config.steps if config.lr_schedule == "cosine" else None
    return _adam(config.lr, cosine_steps, config.b1, config.b2, config.eps, config.pose_lr_factor)


def _by_network(params):
    return {name: jax.tree.map(lambda _: name, sub) for name, sub in params.items()}


@functools.lru_cache(maxsize=32)
def _adam(lr: float, cosine_steps: int | None, b1: float, b2: float, eps: float,
          pose_factor: float = 1.0) -> optax.GradientTransformation:
    def adam(rate):
        schedule = rate if cosine_steps is None else optax.cosine_decay_schedule(rate, cosine_steps)
        return optax.adam(schedule, b1=b1, b2=b2, eps=eps)

    if pose_factor == 1.0:
        return adam(lr)
    return optax.multi_transform({"depth": adam(lr), "pose": adam(lr * pose_factor)}, _by_network)


def build_model(config: TrainConfig) -> tuple[Model, dict]:
    """The run's networks and their initial parameters (``sdjax.models.init_model`` with the
    config's networks, seed and ``runtime.conv_impl``)."""
    return init_model(config.depth, config.pose, seed=config.seed, conv_impl=config.runtime.conv_impl)


def create(config: TrainConfig) -> tuple[Model, TrainState]:
    """Initialises both networks (seeded by ``config.seed``) and the optimizer state."""
    model, params = build_model(config)
    state = TrainState(params=params, opt_state=jax.jit(make_optimizer(config).init)(params), step=jnp.zeros((), jnp.int32),
                       key=jax.random.key_data(jax.random.key(config.seed + 1)))
    return model, state
