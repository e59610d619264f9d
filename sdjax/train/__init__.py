"""Training: the state pytree, the pure jitted step, Orbax checkpoints and the loop."""

from sdjax.train.checkpoint import Checkpoints, load_trained
from sdjax.train.loop import Interrupted, train
from sdjax.train.state import TrainState, create, make_optimizer
from sdjax.train.step import (NonFiniteError, check_finite, forward, make_train_step, mesh, replicate, shard,
                              shard_batch, train_step)

__all__ = [
    "Checkpoints", "Interrupted", "NonFiniteError", "TrainState", "check_finite", "create", "forward", "load_trained",
    "make_optimizer", "make_train_step", "mesh", "replicate", "shard", "shard_batch", "train", "train_step",
]
