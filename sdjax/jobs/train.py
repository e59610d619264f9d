"""What ``sdjax train`` does: one training run, or one process of a multi-process run
(``sdjax.train.distributed`` holds the multi-process code: joining, the local launch).
"""

from __future__ import annotations

from pathlib import Path

from sdjax.config import TrainConfig
from sdjax.train import train
from sdjax.train.distributed import HEARTBEAT_TIMEOUT_S, JOIN_TIMEOUT_S, is_primary, join_cluster


def run_training(config: TrainConfig, workdir: str | Path, *, distributed: bool = False,
                 coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None,
                 join_timeout: float = JOIN_TIMEOUT_S, heartbeat_timeout: float = HEARTBEAT_TIMEOUT_S,
                 show_progress: bool = True, init_from=None, force: bool = False) -> dict:
    """Trains (or resumes) ``config`` in ``workdir``; returns the last logged metrics.
    ``init_from``: start a new run from that checkpoint's network weights (``train``).

    With ``distributed`` (implied by ``coordinator``), ``join_cluster`` runs first and this
    process becomes one of the run's; only process 0 shows progress. A process that stops
    answering for ``heartbeat_timeout`` seconds stops the others.
    """
    if distributed or coordinator is not None or num_processes is not None or process_id is not None:
        join_cluster(coordinator=coordinator, num_processes=num_processes, process_id=process_id,
                     join_timeout=join_timeout, heartbeat_timeout=heartbeat_timeout)
    return train(config, workdir, show_progress=show_progress and is_primary(), init_from=init_from,
                 force=force)
