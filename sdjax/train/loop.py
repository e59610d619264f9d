"""The training loop: data, the jitted step, checkpoints, logs, pictures, guards.

``train(config, workdir)`` resumes from the latest complete checkpoint under
``<workdir>/checkpoints`` if there is one, and writes:

* ``<workdir>/metrics.jsonl``: one JSON object per logged step (``step``, ``loss``, every
  loss term, ``grad_norm``, depth statistics, ``steps_per_s``);
* ``<workdir>/tensorboard/``: the same scalars as TensorBoard event files (tensorboardX);
* ``<workdir>/images/depth_<step>.png``: the predicted depth of a fixed snippet;
* ``<workdir>/config.json``: the config of the run;
* ``<workdir>/skipped.json``: with ``data.on_error="skip"``, the snippets skipped as
  unreadable and why (their count is also in the returned metrics and printed).

The step runs ahead of the host: metrics stay on the device until the loop logs, saves a
checkpoint or writes a picture. A non-finite loss or gradient norm is caught on the device
(that update is not applied) and stops the run at the next such look with
``NonFiniteError`` naming the step and the terms; no checkpoint is written after it, so
the last good one stays. Ctrl-C (SIGINT) finishes the current step,
saves a checkpoint and exits.

In a multi-process run (after ``jax.distributed.initialize``) every process runs this loop
on its rows of each batch; process 0 alone writes ``metrics.jsonl``, TensorBoard, the
pictures and ``config.json`` and holds the workdir's lock, while all take part in each
checkpoint. A SIGINT is acted on at the next logged step, once every process has heard
of it (a stop must happen at the same step everywhere: a checkpoint is a collective).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import socket
import time
import warnings
from pathlib import Path

import jax
import numpy as np
from tqdm.auto import tqdm

from sdjax import _xla_cpu, hostmem
from sdjax.config import TrainConfig, from_dict, identity, to_dict
from sdjax.data.pipeline import Prefetcher, make_source
from sdjax.errors import ArgumentError
from sdjax.outputs import Outputs
from sdjax.train.checkpoint import Checkpoints, load_trained
from sdjax.models import predict_depths
from sdjax.losses import native
from sdjax.models.layers import describe_impl
from sdjax.models.warm_start import transfer
from sdjax.train.distributed import (anyone, is_primary, local_copy, mesh, own_name, process_rows, replicate,
                                     shard_batch, single_process)
from sdjax.train.state import create, make_optimizer
from sdjax.train.step import check_finite, make_train_step
from sdjax.train.watch import Watch
from sdjax.visual import depth_colour, to_uint8, write_rgb


class Interrupted(KeyboardInterrupt):
    """Training stopped by SIGINT (Ctrl-C) or SIGTERM (schedulers, ``docker stop``), with
    the workdir left to resume exactly: a checkpoint of the step reached, saved and
    waited for, or, before the first step, nothing changed. ``exit_code`` is the shell's
    ``128 + signal`` (130, 143)."""

    def __init__(self, message: str, signum: int = signal.SIGINT):
        super().__init__(message)
        self.signum = int(signum)
        self.exit_code = 128 + self.signum


def _first_difference(old, new, key: str):
    """The first dotted key under which two ``to_dict`` trees differ, with both values."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            found = _first_difference(old.get(k), new.get(k), f"{key}.{k}")
            if found:
                return found
        return None
    return None if old == new else (key, old, new)


def _check_resumable(saved: dict, config: TrainConfig, where: Path) -> None:
    """Refuses to resume a checkpoint of another run (``sdjax.config.identity``: another
    network, loss, data, optimizer or seed), naming the first field that differs; called
    before the checkpoint's arrays are read, so a run of another config is never mistaken
    for a damaged one. How it runs (``config.runtime``) may differ."""
    old, new = identity(from_dict(saved)), identity(config)
    for name in new:
        found = _first_difference(old.get(name), new[name], name)
        if found:
            key, was, now = found
            raise ArgumentError(
                f"{{workdir}}: holds a run with {key}={was!r}; this config has {key}={now!r}. Resume with the "
                "run's own config (its config.json), or use another workdir", workdir=where.parent)


def _rewrite_metrics(path: Path, upto: int) -> list[dict]:
    """Drops log lines past the step we resume from (a killed run may have logged them) and
    lines that do not parse (a write torn by a kill or a full disk), with a warning;
    returns the rows kept."""
    if not path.exists():
        return []
    keep, rows, torn = [], [], []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            step = int(row["step"])
        except (ValueError, KeyError, TypeError):
            torn.append(number)
            continue
        if step <= upto:
            keep.append(line)
            rows.append(row)
    if torn:
        warnings.warn(f"{path}: dropped {len(torn)} unreadable line(s) (line {', '.join(map(str, torn[:5]))}; a torn "
                      "write?)", stacklevel=3)
    path.write_text("".join(line + "\n" for line in keep))
    return rows


def _depth_picture(path: Path, image: np.ndarray, depth: np.ndarray) -> None:
    write_rgb(path, np.concatenate([to_uint8(image), depth_colour(depth)], axis=0))


class _Pending:
    """The metrics of the steps since the loop last looked, left on the device.

    At most ``ahead`` steps are in flight: adding one waits (without fetching anything)
    for the step ``ahead`` back, so the host never queues more batches than that.
    """

    def __init__(self, ahead: int = 2):
        self.steps: list[tuple[int, dict]] = []
        self.ahead = ahead

    def add(self, step: int, metrics: dict) -> None:
        self.steps.append((step, metrics))
        if len(self.steps) > self.ahead:
            jax.block_until_ready(self.steps[-1 - self.ahead][1]["finite"])

    def check(self) -> dict:
        """The last step's metrics as floats, after one fetch of every pending step's
        ``finite`` flag; ``NonFiniteError`` names the first bad step and its terms."""
        flags = jax.device_get([metrics["finite"] for _, metrics in self.steps])
        steps, self.steps = self.steps, []
        for (step, metrics), ok in zip(steps, flags):
            if not ok:
                check_finite(metrics, step)  # raises, with that step's terms
        step, metrics = steps[-1]
        return check_finite(metrics, step)


def _report_skipped(source, workdir: Path, last: dict) -> None:
    skipped = getattr(source, "skipped", None)
    if not skipped:
        return
    # Each process reads its own rows, so each has its own list.
    name = own_name("skipped", ".json")
    (workdir / name).write_text(json.dumps(skipped, indent=2))
    last["skipped_snippets"] = len(skipped)
    print(f"sdjax train: skipped {len(skipped)} unreadable snippet(s); see {workdir / name}")


@contextlib.contextmanager
def _workdir_lock(workdir: Path):
    """Holds an exclusive lock on ``workdir`` for the run: a second ``train`` on the same
    folder stops at once, saying which process holds it (two runs would interleave their
    checkpoints and logs). The lock is the OS's (``flock``): it ends with the process,
    even after ``kill -9``."""
    path = workdir / ".lock"
    if path.is_dir():
        raise ArgumentError(f"{{workdir}}: {path} is a folder, where training keeps its lock file; move it",
                            workdir=workdir)
    handle = path.open("a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise ArgumentError(f"{{workdir}} is in use by another training run ({holder}); wait for it to finish "
                            "or use another workdir", workdir=workdir) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()} on {socket.gethostname()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}")
    handle.flush()
    try:
        yield
    finally:
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()


@contextlib.contextmanager
def _stop_signals():
    """While training: SIGINT and SIGTERM set ``flag["signum"]`` instead of raising, so the
    loop stops at its next safe point (a step's end) and the model's creation, the restore
    and XLA's compilation are never torn by a ``KeyboardInterrupt``. A second SIGINT
    raises at once (someone who presses Ctrl-C twice wants out)."""
    flag = {"signum": 0}

    def handler(signum, frame):
        if flag["signum"] and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag["signum"] = flag["signum"] or signum

    try:
        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: no handler, signals are not ours to catch
        yield flag
        return
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _signal_name(signum: int) -> str:
    return signal.Signals(signum).name


def _stop_before_start(stop: dict, ckpt: Checkpoints, start: int) -> None:
    """A signal before the first step: nothing to save, the workdir resumes as it was."""
    if stop["signum"]:
        ckpt.close()
        raise Interrupted(f"{_signal_name(stop['signum'])} before training started (at step {start}); the workdir "
                          "is unchanged", stop["signum"])


def _summary_writer(path: Path, *, purge_step: int | None):
    """tensorboardX's writer, imported only here: tensorboardX imports torch at import
    where torch is installed (the ``bench`` extra), seconds and hundreds of MB, and with it a
    second OpenMP runtime (torch's bundled ``libgomp``, then the one oneDNN's calls run
    on). At module level every ``import sdjax.train`` paid that, benchmarks included."""
    from tensorboardX import SummaryWriter
    return SummaryWriter(str(path), purge_step=purge_step)


def _warm_start(config: TrainConfig, state, init_from, workdir: Path):
    """``state`` with the network weights of the checkpoint ``init_from`` (not its optimizer
    state or step: a new run starts at step 0 with fresh Adam moments); the source and what
    was taken go to ``<workdir>/init_from.json`` and the terminal."""
    try:
        _, params, source_config, source_step = load_trained(init_from)
    except ArgumentError as e:  # told in this argument's name
        raise ArgumentError(e.template.replace("{checkpoint", "{init_from"),
                            init_from=e.arguments.get("checkpoint", init_from)) from None
    try:
        params, notes = transfer(params, state.params, source_depth=source_config.depth, target_depth=config.depth)
    except ValueError as e:
        raise ArgumentError(f"{{init_from}}: cannot start this run from it: {e}", init_from=init_from) from None
    for name in ("translation_scale", "rotation_scale", "centred_inputs"):
        if getattr(source_config.pose, name) != getattr(config.pose, name):
            notes.append(f"the checkpoint's pose.{name} is {getattr(source_config.pose, name)!r}, this run's "
                         f"{getattr(config.pose, name)!r}")
    state = state.replace(params=params, opt_state=make_optimizer(config).init(params))
    if is_primary():
        record = {"init_from": str(Path(init_from).resolve()), "step": source_step, "notes": notes,
                  "source_config": to_dict(source_config)}
        (workdir / "init_from.json").write_text(json.dumps(record, indent=2))
        print(f"sdjax train: network weights from {init_from} (step {source_step}); optimizer and step start anew"
              + "".join(f"; {n}" for n in notes))
    return state


#: What ``train`` writes in its workdir (``sdjax.outputs``: it refuses to replace such a path
#: that sdjax did not write, or one of the wrong kind, before anything is built).
WORKDIR_FILES = ("config.json", "metrics.jsonl", "init_from.json", "skipped.json")
WORKDIR_FOLDERS = ("checkpoints", "images", "tensorboard", "logs")


def claim_workdir(workdir, *, force: bool = False) -> None:
    """Checks that ``train`` may write its files in ``workdir`` (``sdjax.outputs``: none of
    ``WORKDIR_FILES`` / ``WORKDIR_FOLDERS`` there unless sdjax wrote it, or ``force``; each
    of its kind) and records them as sdjax's. Before anything is built; also what a
    launcher calls before it writes ``logs/`` there."""
    outputs = Outputs(workdir, arg="workdir", command="train", force=force)
    outputs.claim(WORKDIR_FILES, folders=WORKDIR_FOLDERS)
    outputs.record(*WORKDIR_FILES, *WORKDIR_FOLDERS)


def train(config: TrainConfig, workdir: str | Path, *, show_progress: bool = True, source=None,
          init_from: str | Path | None = None, force: bool = False) -> dict:
    """Trains (or resumes) ``config`` in ``workdir``; returns the last logged metrics.

    A run already at ``config.steps`` (or past it) trains nothing and returns its last
    logged metrics with ``"already_done": True``. One run per workdir at a time (a lock).
    ``init_from`` (a training workdir or its ``checkpoints/`` folder) starts a new run from
    that checkpoint's network weights (``sdjax.models.warm_start``); a workdir that holds a
    checkpoint resumes from its own instead, and says so. The workdir follows
    ``sdjax.outputs``' rule: a ``metrics.jsonl`` (or any path in ``WORKDIR_FILES`` /
    ``WORKDIR_FOLDERS``) there that sdjax did not write is refused unless ``force``.
    """
    workdir = Path(workdir)
    if is_primary():  # the workdir's layout and ownership, before anything is built
        claim_workdir(workdir, force=force)
    workdir.mkdir(parents=True, exist_ok=True)
    lock = _workdir_lock(workdir) if is_primary() else contextlib.nullcontext()
    with _stop_signals() as stop:  # from here on a signal stops the run at a safe point
        if config.map_free_changes() and is_primary():
            print(f"sdjax train: {config.map_free_changes()}")
        if is_primary():
            print(f"sdjax train: convolutions: {describe_impl(config.runtime.conv_impl)}; "
                  f"L_ss distance: {native.status(config.runtime.ss_impl)}; {hostmem.status()}; "
                  f"{_xla_cpu.status()}", flush=True)
        with lock:
            return _train(config, workdir, show_progress=show_progress, source=source, init_from=init_from,
                          stop=stop)


def _train(config: TrainConfig, workdir: Path, *, show_progress: bool, source, init_from, stop: dict) -> dict:
    if init_from is not None and not Path(init_from).exists():  # before anything compiles
        raise ArgumentError("{init_from}: no such directory", init_from=init_from)
    ckpt = Checkpoints(workdir / "checkpoints", config)
    check = lambda saved: _check_resumable(saved, config, ckpt.directory)  # noqa: E731
    try:
        ckpt.check_latest(check)  # a resume of another run is refused before anything is built
        model, fresh = create(config)
        m = mesh()
        # Placed once, before the restore: the checkpoint is read straight into the replicated
        # layout (with several processes, no process could place a host copy afterwards).
        state = replicate(fresh, m)
        restored = ckpt.restore_latest(state, check=check)
    except BaseException:
        ckpt.close()
        raise
    if restored is not None:
        state = restored[0]
        if init_from is not None and is_primary():
            print(f"sdjax train: resuming from {ckpt.directory} (step {int(jax.device_get(state.step))}); "
                  f"--init-from {init_from} applies only to a new run")
    elif init_from is not None:
        state = replicate(_warm_start(config, fresh, init_from, workdir), m)
    primary = is_primary()
    if primary:  # after the check: never a rejected config
        (workdir / "config.json").write_text(json.dumps(to_dict(config), indent=2))
    start = int(jax.device_get(state.step))
    metrics_path = workdir / "metrics.jsonl"
    logged = _rewrite_metrics(metrics_path, start) if primary else []
    if start >= config.steps:
        ckpt.close()
        return {**(logged[-1] if logged else {"step": start}), "already_done": True}
    _stop_before_start(stop, ckpt, start)
    source = source or make_source(config, show_progress=show_progress and primary)
    _stop_before_start(stop, ckpt, start)
    step_fn = make_train_step(model, config.loss, make_optimizer(config), ss_impl=config.runtime.ss_impl)
    picture = source.batch(2**40, 1) if primary else None  # a fixed snippet, from a step no run reaches
    writer = _summary_writer(workdir / "tensorboard", purge_step=start + 1 if start else None) if primary else None
    last: dict = {}
    t_last, n_last = time.perf_counter(), 0
    bar = tqdm(total=config.steps, initial=start, desc="train", unit="step", disable=not (show_progress and primary),
               dynamic_ncols=True)
    alone = single_process()
    rows = None if alone else process_rows(config.batch_size)
    batches = Prefetcher(source, range(start, config.steps), config.batch_size, depth=config.runtime.prefetch, rows=rows)
    pending = _Pending()
    watch = Watch(after=config.loss.automask_warmup)
    for row in logged:  # a resumed run is checked from its first step, so its warnings are given again
        watch.update(row, emit=primary)
    try:
        with metrics_path.open("a") if primary else contextlib.nullcontext() as log:
            for k, host_batch in batches:
                state, metrics = step_fn(state, shard_batch(host_batch, m))
                step = k + 1
                pending.add(step, metrics)
                n_last += 1
                bar.update(1)
                log_now = step % config.runtime.log_every == 0 or step == config.steps
                image_now = step % config.runtime.image_every == 0 or step == config.steps
                save_now = step % config.runtime.checkpoint_every == 0
                # Alone, a SIGINT is acted on at once; with others, at a step all of them look at.
                if not (log_now or image_now or save_now or (stop["signum"] and alone)):
                    continue
                values = pending.check()  # the one host sync: raises at the first non-finite step
                stopping = bool(stop["signum"]) if alone else anyone(bool(stop["signum"])) if log_now else False
                if log_now:
                    now = time.perf_counter()
                    values["steps_per_s"] = n_last / max(now - t_last, 1e-9)
                    t_last, n_last = now, 0
                    last = {"step": step, **values}
                    if primary:
                        log.write(json.dumps(last) + "\n")
                        log.flush()
                        for name, v in values.items():
                            writer.add_scalar(f"train/{name}", v, step)
                        watch.update(last, emit=True)
                        bar.set_postfix(loss=f"{values['loss']:.4f}", sps=f"{values['steps_per_s']:.2f}")
                if image_now and primary:
                    depth = predict_depths(model, local_copy(state.params), picture["images"][:, 1],
                                           picture["semantics"][:, 1], batch_size=1)[0]
                    _depth_picture(workdir / "images" / f"depth_{step:07d}.png", picture["images"][0, 1], depth)
                if save_now:
                    ckpt.save(state)
                if stopping:
                    if not save_now:  # this step's checkpoint may already be on its way
                        ckpt.save(state, force=True)
                    ckpt.wait()  # the save in flight finished: the checkpoint is durable
                    signum = stop["signum"] or signal.SIGINT  # another process's signal stops this one too
                    raise Interrupted(f"{_signal_name(signum)} at step {step}; checkpoint saved in {ckpt.directory}",
                                      signum)
        if int(jax.device_get(state.step)) not in ckpt.steps():
            ckpt.save(state, force=True)
    finally:
        batches.close()
        bar.close()
        if writer is not None:
            writer.close()
        ckpt.close()
        _report_skipped(source, workdir, last)
    return last
