"""Checkpoints with orbax-checkpoint: everything needed to continue a run exactly.

A checkpoint at step ``k`` holds the ``TrainState`` (parameters, optimizer state, step, PRNG
key) and, as JSON, the config and the data position (the step: batches are a pure
function of it, see ``sdjax.data.pipeline``). Orbax writes each checkpoint into a
temporary folder and renames it when complete, so a run killed in the middle of a save
leaves no half-written checkpoint behind; one that is damaged after the fact (a missing
or garbled file) fails to restore, and ``restore_latest`` falls back to the one before,
with a warning.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import jax
import orbax.checkpoint as ocp

from sdjax.config import TrainConfig, to_dict
from sdjax.train.state import TrainState


class Checkpoints:
    """Saves every ``config.checkpoint_every`` steps (async), keeps the last ``keep``."""

    def __init__(self, directory: str | Path, config: TrainConfig):
        self.directory = Path(directory).resolve()
        self.config = config
        options = ocp.CheckpointManagerOptions(max_to_keep=config.keep_checkpoints, enable_async_checkpointing=True,
                                               create=True)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, state: TrainState, *, force: bool = False) -> bool:
        step = int(jax.device_get(state.step))
        meta = {"step": step, "data_position": step, "config": to_dict(self.config)}
        return self.manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                              meta=ocp.args.JsonSave(meta)), force=force)

    def wait(self) -> None:
        self.manager.wait_until_finished()

    def steps(self) -> list[int]:
        return sorted(self.manager.all_steps())

    def restore(self, step: int, like: TrainState) -> tuple[TrainState, dict]:
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        out = self.manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                                 meta=ocp.args.JsonRestore()))
        return out["state"], out["meta"]

    def restore_latest(self, like: TrainState) -> tuple[TrainState, dict] | None:
        """The newest checkpoint that restores; older ones are tried if it is damaged."""
        for step in reversed(self.steps()):
            try:
                return self.restore(step, like)
            except Exception as e:  # noqa: BLE001 - any failure to read means "damaged"
                warnings.warn(f"checkpoint {self.directory / str(step)} could not be restored ({type(e).__name__}: "
                              f"{str(e)[:200]}); falling back to an earlier one", stacklevel=2)
        return None

    def close(self) -> None:
        self.manager.wait_until_finished()
        self.manager.close()
