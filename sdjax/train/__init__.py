"""Training: the state pytree, the pure jitted step, Orbax checkpoints and the loop."""

from sdjax.train.checkpoint import Checkpoints
from sdjax.train.loop import Interrupted, predict_depth, train
from sdjax.train.state import Model, TrainState, create
from sdjax.train.step import NonFiniteError, check_finite, forward, make_train_step, mesh, shard, train_step

__all__ = [
    "Checkpoints", "Interrupted", "Model", "NonFiniteError", "TrainState", "check_finite", "create", "forward",
    "make_train_step", "mesh", "predict_depth", "shard", "train", "train_step",
]
