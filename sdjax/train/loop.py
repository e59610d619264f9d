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

A non-finite loss or gradient norm stops the run with ``NonFiniteError`` naming the step
and the terms; the last good checkpoint stays. Ctrl-C (SIGINT) finishes the current step,
saves a checkpoint and exits.
"""

from __future__ import annotations

import contextlib
import json
import signal
import time
from pathlib import Path

import cv2
import jax
import numpy as np
from tqdm.auto import tqdm

from sdjax.config import TrainConfig, from_dict, to_dict
from sdjax.data.pipeline import Prefetcher, make_source
from sdjax.train.checkpoint import Checkpoints
from sdjax.train.state import Model, create
from sdjax.train.step import check_finite, make_train_step, mesh, process_rows, shard


class Interrupted(KeyboardInterrupt):
    """Training stopped by SIGINT after saving a checkpoint."""


def predict_depth(model: Model, params, images, semantics):
    """``[N, H, W, 3]`` images and ``[N, H, W]`` labels -> ``[N, H, W]`` predicted depth."""
    from sdjax.evaluation.inference import predict_depths

    return predict_depths(model, params, images, semantics, batch_size=max(1, len(images)))


def _check_resumable(saved: dict, config: TrainConfig, where: Path) -> None:
    old = from_dict(saved)
    for name in ("depth", "pose_width", "pose_translation_scale", "pose_rotation_scale", "pose_zero_init",
                 "pose_centred_inputs", "batch_size", "height", "width", "seed", "data", "loss"):
        if getattr(old, name) != getattr(config, name):
            raise ValueError(
                f"{where}: holds a run with a different `{name}` ({getattr(old, name)!r}); this config has "
                f"{getattr(config, name)!r}. Use another --workdir, or the same config."
            )


def _rewrite_metrics(path: Path, upto: int) -> None:
    """Drops log lines past the step we resume from (a killed run may have logged them)."""
    if not path.exists():
        return
    keep = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= upto]
    path.write_text("".join(line + "\n" for line in keep))


def _depth_picture(path: Path, image: np.ndarray, depth: np.ndarray) -> None:
    from sdjax.data.synthetic.preview import depth_colour

    top = (np.clip(image, 0, 1) * 255).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate([top, depth_colour(depth)], axis=0), cv2.COLOR_RGB2BGR))


def _report_skipped(source, workdir: Path, last: dict) -> None:
    skipped = getattr(source, "skipped", None)
    if not skipped:
        return
    (workdir / "skipped.json").write_text(json.dumps(skipped, indent=2))
    last["skipped_snippets"] = len(skipped)
    print(f"sdjax train: skipped {len(skipped)} unreadable snippet(s); see {workdir / 'skipped.json'}")


@contextlib.contextmanager
def _sigint_flag():
    flag = {"stop": False}

    def handler(signum, frame):
        flag["stop"] = True

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: no handler, Ctrl-C is not ours to catch
        yield flag
        return
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def train(config: TrainConfig, workdir: str | Path, *, show_progress: bool = True, source=None) -> dict:
    """Trains (or resumes) ``config`` in ``workdir``; returns the last logged metrics."""
    from tensorboardX import SummaryWriter

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "config.json").write_text(json.dumps(to_dict(config), indent=2))
    source = source or make_source(config, show_progress=show_progress)
    model, state = create(config)
    ckpt = Checkpoints(workdir / "checkpoints", config)
    restored = ckpt.restore_latest(state)
    if restored is not None:
        _check_resumable(restored[1]["config"], config, ckpt.directory)
        state = restored[0]
    start = int(jax.device_get(state.step))
    metrics_path = workdir / "metrics.jsonl"
    _rewrite_metrics(metrics_path, start)
    m = mesh()
    step_fn = make_train_step(model)
    picture = source.batch(2**40, 1)  # a fixed snippet, from a step no run reaches
    writer = SummaryWriter(str(workdir / "tensorboard"), purge_step=start + 1 if start else None)
    last: dict = {}
    t_last, n_last = time.perf_counter(), 0
    bar = tqdm(total=config.steps, initial=start, desc="train", unit="step", disable=not show_progress,
               dynamic_ncols=True)
    rows = process_rows(config.batch_size) if jax.process_count() > 1 else None
    batches = Prefetcher(source, range(start, config.steps), config.batch_size, depth=config.data.prefetch, rows=rows)
    try:
        with _sigint_flag() as sigint, metrics_path.open("a") as log:
            for k, host_batch in batches:
                state, batch = shard(state, host_batch, m)
                state, metrics = step_fn(state, batch)
                values = check_finite(metrics, k + 1)
                step = k + 1
                n_last += 1
                bar.update(1)
                if step % config.log_every == 0 or step == config.steps:
                    now = time.perf_counter()
                    values["steps_per_s"] = n_last / max(now - t_last, 1e-9)
                    t_last, n_last = now, 0
                    last = {"step": step, **values}
                    log.write(json.dumps(last) + "\n")
                    log.flush()
                    for name, v in values.items():
                        writer.add_scalar(f"train/{name}", v, step)
                    bar.set_postfix(loss=f"{values['loss']:.4f}", sps=f"{values['steps_per_s']:.2f}")
                if step % config.image_every == 0 or step == config.steps:
                    depth = np.asarray(predict_depth(model, state.params, picture["images"][:, 1],
                                                     picture["semantics"][:, 1]))[0]
                    _depth_picture(workdir / "images" / f"depth_{step:07d}.png", picture["images"][0, 1], depth)
                if step % config.checkpoint_every == 0:
                    ckpt.save(state)
                if sigint["stop"]:
                    ckpt.save(state, force=True)
                    ckpt.wait()
                    raise Interrupted(f"interrupted at step {step}; checkpoint saved in {ckpt.directory}")
        if int(jax.device_get(state.step)) not in ckpt.steps():
            ckpt.save(state, force=True)
    finally:
        batches.close()
        bar.close()
        writer.close()
        ckpt.close()
        _report_skipped(source, workdir, last)
    return last
