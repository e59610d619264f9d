"""Training: the state pytree, the pure jitted step, Orbax checkpoints, the loop, and how a run
spreads over devices and processes."""

from sdjax.train.checkpoint import Checkpoints, load_trained
from sdjax.train.distributed import ProcessFailed, launch_local, mesh, replicate, shard, shard_batch
from sdjax.train.loop import Interrupted, train
from sdjax.train.state import TrainState, build_model, create, make_optimizer
from sdjax.train.step import NonFiniteError, check_finite, forward, make_train_step, train_step
from sdjax.train.watch import TrainingHealthWarning, health

__all__ = [
    "Checkpoints", "Interrupted", "NonFiniteError", "ProcessFailed", "TrainState", "TrainingHealthWarning",
    "build_model", "check_finite", "create", "forward", "health", "launch_local", "load_trained", "make_optimizer",
    "make_train_step", "mesh", "replicate", "shard", "shard_batch", "train", "train_step",
]
