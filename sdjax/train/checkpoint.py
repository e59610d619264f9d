"""Checkpoints with orbax-checkpoint: everything needed to continue a run exactly.

A checkpoint at step ``k`` holds the ``TrainState`` (parameters, optimizer state, step, PRNG
key) and, as JSON, the config and the step (which is also the data position: batches are
a pure function of it, see ``sdjax.data.pipeline``). Orbax writes each checkpoint into a
temporary folder and renames it when complete, so a run killed in the middle of a save
leaves no half-written checkpoint behind; one that is damaged after the fact (a missing
or garbled file) fails to restore, and ``restore_latest`` moves it aside and falls back to
the one before, with a warning (``load_trained``, read-only, falls back without moving).

When a checkpoint is durable: saves are asynchronous, so the checkpoint of step ``k`` is
on disk once Orbax has renamed its temporary folder, at the latest when the next save
starts or the run ends. SIGINT and SIGTERM wait for the save in flight before the process
exits; ``kill -9`` during a save loses that one checkpoint and the run resumes from the
one before. A checkpoint of another run's config (``restore_latest``'s ``check``) is
refused, never taken for damage.
"""

from __future__ import annotations

import dataclasses
import shutil
import warnings
from pathlib import Path

import jax
import orbax.checkpoint as ocp

from sdjax.config import TrainConfig, from_dict, to_dict
from sdjax.errors import ArgumentError
from sdjax.models import Model
from sdjax.train.state import TrainState, build_model
from sdjax.train.distributed import barrier, is_primary


class Checkpoints:
    """Saves asynchronously, keeps the last ``config.runtime.keep_checkpoints``."""

    def __init__(self, directory: str | Path, config: TrainConfig):
        self.directory = Path(directory).resolve()
        self.config = config
        options = ocp.CheckpointManagerOptions(max_to_keep=config.runtime.keep_checkpoints, enable_async_checkpointing=True,
                                               create=True)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, state: TrainState, *, force: bool = False) -> bool:
        step = int(jax.device_get(state.step))
        meta = {"step": step, "config": to_dict(self.config)}
        return self.manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                              meta=ocp.args.JsonSave(meta)), force=force)

    def wait(self) -> None:
        self.manager.wait_until_finished()

    def steps(self) -> list[int]:
        return sorted(self.manager.all_steps())

    def restore(self, step: int, like: TrainState) -> tuple[TrainState, dict]:
        return _restore(self.manager, step, like)

    def restore_latest(self, like: TrainState, *, check=None) -> tuple[TrainState, dict] | None:
        """The newest checkpoint that restores; older ones are tried if it is damaged.

        ``check(saved_config_dict)`` runs on each checkpoint's stored config before its
        arrays are read: a checkpoint of another config is not damaged, and whatever
        ``check`` raises (say, a refusal naming the field) goes to the caller with nothing
        moved. A damaged checkpoint (its config or its arrays unreadable) is moved aside,
        whole, to ``<directory>.damaged/<step>`` (kept for inspection, out of Orbax's way),
        so the step it held is saved again when the run redoes it.
        """
        for step in reversed(self.steps()):
            try:
                saved = _saved_config(self.manager, step)
            except Exception as e:  # noqa: BLE001 - any failure to read means "damaged"
                self._damaged(step, e)
                continue
            if check is not None:
                check(saved)
            try:
                return self.restore(step, like)
            except Exception as e:  # noqa: BLE001
                self._damaged(step, e)
        return None

    def check_latest(self, check) -> None:
        """``check(saved_config_dict)`` on the newest checkpoint whose stored config reads,
        before anything is built for the run (a refused resume costs no compilation);
        unreadable ones are left for ``restore_latest`` to move aside."""
        for step in reversed(self.steps()):
            try:
                saved = _saved_config(self.manager, step)
            except Exception:  # noqa: BLE001 - restore_latest warns and moves it aside
                continue
            check(saved)
            return

    def _damaged(self, step: int, error: Exception) -> None:
        moved = self._move_aside(step)
        warnings.warn(f"checkpoint {self.directory / str(step)} could not be restored ({type(error).__name__}: "
                      f"{str(error)[:200]}); moved to {moved}, falling back to an earlier one", stacklevel=3)

    def _move_aside(self, step: int) -> Path:
        aside = self.directory.with_name(self.directory.name + ".damaged")
        target = aside / str(step)
        n = 1
        while target.exists():
            target, n = aside / f"{step}.{n}", n + 1
        if is_primary():  # one mover; the others wait for it, then all look again
            aside.mkdir(exist_ok=True)
            shutil.move(str(self.directory / str(step)), target)
        barrier(f"damaged checkpoint {step} moved aside")
        self.manager.reload()
        return target

    def close(self) -> None:
        self.manager.wait_until_finished()
        self.manager.close()


def _restore(manager, step: int, like: TrainState) -> tuple[TrainState, dict]:
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    out = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                        meta=ocp.args.JsonRestore()))
    return out["state"], out["meta"]


def load_trained(checkpoint: str | Path, *, step: int | None = None,
                 conv_impl: str = "auto") -> tuple[Model, dict, TrainConfig, int]:
    """The model, parameters, config and step of the newest checkpoint under ``checkpoint``
    (a training workdir or its ``checkpoints`` folder), for inference; with ``step``, of
    that step's checkpoint (an error when it is not there).

    Only the parameters are read (not the optimizer's moments). The config comes from the
    checkpoint itself, so any architecture restores; the model is built with
    ``conv_impl`` (this machine's, not the training run's). A path that does not exist,
    holds no checkpoint, or holds something other than an sdjax run is a ``ValueError``
    saying which.
    """
    path = Path(checkpoint)
    if not path.exists():
        raise ArgumentError("{checkpoint}: no such directory", checkpoint=path)
    directory = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    manager = ocp.CheckpointManager(directory.resolve(), options=ocp.CheckpointManagerOptions(create=False))
    try:
        steps = sorted(manager.all_steps())
        if step is not None:
            if step not in steps:
                raise ArgumentError(f"{{checkpoint}}: holds no checkpoint of step {step} (it has "
                                    f"{', '.join(map(str, steps)) or 'none'})", checkpoint=path)
            steps = [step]
        if not steps:
            raise ArgumentError("{checkpoint}: holds no checkpoint (expected a training workdir or its "
                                "checkpoints/ folder, as written by `sdjax train`)", checkpoint=path)
        first_error = None
        for k in reversed(steps):
            try:
                model, params, config = _load_step(manager, k, path, conv_impl)
            except ArgumentError as e:
                first_error = first_error or e
                continue
            if first_error is not None:
                warnings.warn(f"{first_error}; using step {k}, the newest checkpoint that restores", stacklevel=2)
            return model, params, config, int(k)
        raise first_error
    finally:
        manager.close()


def _saved_config(manager, step: int) -> dict:
    """The config stored with the checkpoint of ``step`` (its arrays are not read)."""
    return manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]["config"]


def _load_step(manager, step: int, path: Path, conv_impl: str) -> tuple[Model, dict, TrainConfig]:
    try:
        config = from_dict(_saved_config(manager, step))
    except Exception as e:  # noqa: BLE001 - anything unreadable here is "not ours"
        raise ArgumentError(f"{{checkpoint}}: step {step} is not an sdjax checkpoint (no readable config: "
                            f"{type(e).__name__}: {str(e)[:200]})", checkpoint=path) from None
    model, like = build_model(dataclasses.replace(config, runtime=dataclasses.replace(config.runtime,
                                                                                      conv_impl=conv_impl)))
    abstract = {"params": jax.tree.map(ocp.utils.to_shape_dtype_struct, like)}
    try:
        state = manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.PyTreeRestore(abstract, restore_args=ocp.checkpoint_utils.construct_restore_args(abstract),
                                         partial_restore=True)))["state"]
    except Exception as e:  # noqa: BLE001
        raise ArgumentError(f"{{checkpoint}}: step {step} does not hold the model its config describes "
                            f"({type(e).__name__}: {str(e)[:300]})", checkpoint=path) from None
    return model, state["params"], config
