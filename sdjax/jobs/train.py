"""What ``sdjax train`` does: one training run, optionally one process of a multi-host run."""

from __future__ import annotations

from pathlib import Path

import jax

from sdjax.config import TrainConfig
from sdjax.train import train


def run_training(config: TrainConfig, workdir: str | Path, *, distributed: bool = False,
                 show_progress: bool = True) -> dict:
    """Trains (or resumes) ``config`` in ``workdir``; returns the last logged metrics.

    With ``distributed``, ``jax.distributed.initialize()`` runs first: coordinator, process
    count and index come from the cluster environment (SLURM, TPU pods, or
    ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``), and each
    process feeds its slice of the batch.
    """
    if distributed:
        jax.distributed.initialize()
    return train(config, workdir, show_progress=show_progress)
