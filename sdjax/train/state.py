"""The training state pytree and how it is built from a config."""

from __future__ import annotations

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
    """Adam with the config's betas, at a constant or cosine-decayed learning rate."""
    lr = config.lr
    if config.lr_schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.lr, config.steps)
    return optax.adam(lr, b1=config.b1, b2=config.b2)


def create(config: TrainConfig) -> tuple[Model, TrainState]:
    """Initialises both networks (seeded by ``config.seed``) and the optimizer state."""
    model, params = init_model(config)
    state = TrainState(params=params, opt_state=make_optimizer(config).init(params), step=jnp.zeros((), jnp.int32),
                       key=jax.random.key_data(jax.random.key(config.seed + 1)))
    return model, state
