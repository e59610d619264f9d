"""The loop and CLI: outputs, exact resume after SIGKILL, damaged checkpoints, NaN stop, bad configs."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from sdjax.config import load_config, override
from sdjax.data.pipeline import SyntheticSource
from sdjax.train import Checkpoints, NonFiniteError, create, load_trained, train
from tests.train.tiny import CONFIG_FILE, TINY

ROOT = Path(__file__).resolve().parents[2]


def _cli(workdir, config_file, *extra):
    return [sys.executable, "-m", "sdjax", "train", "--config", str(config_file), "--workdir", str(workdir),
            "--no-progress", *extra]


def _signal_after_step(proc, log, step, sig):
    """Sends ``sig`` to ``proc`` once its metrics log reaches ``step``."""
    deadline = time.time() + 600
    while time.time() < deadline:
        lines = log.read_text().splitlines() if log.exists() else []
        if lines and json.loads(lines[-1])["step"] >= step:
            proc.send_signal(sig)
            return
        if proc.poll() is not None:
            err = proc.stderr.read()[-2000:] if proc.stderr else ""
            raise AssertionError(f"the process ended (status {proc.returncode}) before step {step}: {err}")
        time.sleep(0.02)
    raise TimeoutError(f"{log} never reached step {step}")


def _final_params(workdir):
    model, like = create(TINY)
    ckpt = Checkpoints(Path(workdir) / "checkpoints", TINY)
    state, meta = ckpt.restore(max(ckpt.steps()), like)
    ckpt.close()
    return int(state.step), meta, jax.tree.map(np.asarray, state.params)


def test_resume_after_sigkill_is_exact(tmp_path):
    config_file = tmp_path / "tiny.py"
    config_file.write_text(CONFIG_FILE)
    env = dict(os.environ, JAX_ENABLE_X64="0")
    # The uninterrupted reference and the resume run in this process (the same program as
    # the CLI's: tests/conftest.py keeps x64 off here), the killed run through the CLI.
    assert load_config(str(config_file)) == TINY
    train(TINY, tmp_path / "full", show_progress=False)
    # Kill the CLI run with SIGKILL soon after step 9: checkpoint 4 is complete, 8 may
    # still be in the middle of its (asynchronous) save.
    killed = subprocess.Popen(_cli(tmp_path / "killed", config_file), cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _signal_after_step(killed, tmp_path / "killed" / "metrics.jsonl", 9, signal.SIGKILL)
    killed.wait(timeout=60)
    assert killed.returncode == -signal.SIGKILL
    ckpt = Checkpoints(tmp_path / "killed" / "checkpoints", TINY)
    steps_at_kill = ckpt.steps()
    ckpt.close()
    assert 4 in steps_at_kill and max(steps_at_kill) < 12
    assert train(TINY, tmp_path / "killed", show_progress=False)["step"] == 12
    step_a, meta, params_a = _final_params(tmp_path / "full")
    step_b, _, params_b = _final_params(tmp_path / "killed")
    assert step_a == step_b == meta["step"] == 12
    for a, b in zip(jax.tree.leaves(params_a), jax.tree.leaves(params_b)):
        np.testing.assert_array_equal(a, b)  # bit-identical on CPU
    steps = [json.loads(x)["step"] for x in (tmp_path / "killed" / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 13))  # lines past the resumed checkpoint were dropped, none repeated
    # The run's other outputs.
    assert list((tmp_path / "full" / "tensorboard").glob("events.out.tfevents.*"))
    assert (tmp_path / "full" / "images" / "depth_0000012.png").exists()
    assert json.loads((tmp_path / "full" / "config.json").read_text())["steps"] == 12


def test_damaged_latest_checkpoint_falls_back_with_a_warning(tmp_path):
    _, state = create(TINY)
    ckpt = Checkpoints(tmp_path, TINY)
    for step in (1, 2):
        ckpt.save(state.replace(step=np.int32(step)), force=True)
    ckpt.wait()
    ckpt.close()
    for f in (tmp_path / "2" / "state").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    (tmp_path / "3.orbax-checkpoint-tmp-12345").mkdir()  # a save that never finished
    ckpt = Checkpoints(tmp_path, TINY)
    with pytest.warns(UserWarning, match="could not be restored"):
        restored, meta = ckpt.restore_latest(state)
    assert int(restored.step) == 1 and meta["step"] == 1
    # The damaged one is kept, out of the way, and the redone step 2 is really saved.
    assert (tmp_path.with_name(tmp_path.name + ".damaged") / "2" / "state").is_dir() and ckpt.steps() == [1]
    assert ckpt.save(restored.replace(step=np.int32(2)))
    ckpt.wait()
    again, _ = ckpt.restore_latest(state)
    ckpt.close()
    assert int(again.step) == 2


def test_training_after_a_damaged_checkpoint_saves_the_redone_step_and_inference_falls_back(tmp_path):
    run = tmp_path / "run"
    train(override(TINY, ["steps=4", "runtime.checkpoint_every=1"]), run, show_progress=False)
    for f in (run / "checkpoints" / "4" / "state").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="step 4 does not hold .*using step 3"):
        _, _, _, step = load_trained(run)
    assert step == 3
    with pytest.warns(UserWarning, match="could not be restored"):
        last = train(override(TINY, ["steps=4", "runtime.checkpoint_every=1"]), run, show_progress=False)
    assert last["step"] == 4
    _, _, _, step = load_trained(run)  # no warning: step 4 was saved again
    assert step == 4


class _PoisonedSource:
    def __init__(self, inner, at):
        self.inner, self.at = inner, at

    def batch(self, step, batch_size, **kw):
        b = self.inner.batch(step, batch_size, **kw)
        if step == self.at:
            b["images"] = b["inputs"] = np.full_like(b["images"], np.nan)
        return b


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path):
    d = TINY.data
    source = SyntheticSource(seed=0, drives=d.train_drives, frames=d.frames_per_drive, height=TINY.height,
                             width=TINY.width, semantic_noise=d.semantic_noise)
    with pytest.raises(NonFiniteError, match=r"at step 6: .*loss=nan"):
        train(dataclasses.replace(TINY, steps=8), tmp_path, show_progress=False, source=_PoisonedSource(source, 5))
    ckpt = Checkpoints(tmp_path / "checkpoints", TINY)
    assert ckpt.steps() == [4]
    ckpt.close()


@pytest.mark.parametrize("assignment,match", [
    ("stepz=3", "unknown key 'stepz'"),
    ("lr=-1e-3", "config lr: must be positive"),
    ("height=16", "need at least 32 x 32"),
    ("depth.width=abc", "depth.width=abc: expected a value of type float"),
    ("loss.terms=img,flow", "ObjectiveConfig.terms"),
    ("depth=3", "is a group"),
    # Values that used to pass (issue 17): each now names its key.
    ("loss.road_classes=0,99", r"road_classes: expected trainIds in 0..18"),
    ("lr=inf", "config lr: must be positive and finite"),
    ("eps=0", "config eps: must be positive and finite"),
    ("loss.w_ss=nan", "w_ss: must be a finite number"),
    ("seed=-1", "config seed: must be an integer >= 0"),
    ("pose.width=nan", "PoseNetConfig.width: must be positive and finite"),
    ("pose_width=0.5", "this field is now pose.width"),
    ("width=100000", "at most 4096 a side"),
    ("depth.width=nan", "DepthNetConfig.width: must be positive and finite"),
    ("data.semantic_noise=nan", "data.semantic_noise: must be a finite number"),
    ("data.motion=lidar", "config data.motion: expected 'procedural' or 'kitti', got 'lidar'"),
])
def test_bad_config_values_are_named_before_anything_compiles(assignment, match):
    with pytest.raises(ValueError, match=match):
        load_config("synthetic_small", [assignment])


def test_set_parses_nested_and_tuple_fields():
    cfg = override(TINY, ["loss.terms=img,smooth", "depth.semantic_encoder=false", "steps=7", "data.semantic_noise=0"])
    assert cfg.loss.terms == ("img", "smooth") and not cfg.depth.semantic_encoder and cfg.steps == 7
    for name in ("synthetic_small", "kitti_eigen", "kitti_odom"):
        c = load_config(name)
        assert c.steps > 0 and c.batch_size > 0 and c.runtime.checkpoint_every > 0 and c.runtime.log_every > 0
    paper = load_config("kitti_eigen")
    assert (paper.height, paper.width, paper.batch_size, paper.lr, paper.b1, paper.b2) == (256, 832, 4, 2e-4, 0.9, 0.99)
    assert (paper.loss.w_img, paper.loss.w_ss, paper.loss.w_3d, paper.loss.w_road, paper.loss.w_smooth) == (1, 0.1, 0.1, 0.1, 0.001)
    assert load_config("kitti_odom").data.split == "odom"


def test_cli_reports_bad_config_and_unknown_names(tmp_path, sdjax_cli):
    for args, messages in ((["--config", "nope"], ["no such config file", "synthetic_small"]),
                           (["--config", "synthetic_small", "--set", "lr=-1"], ["config lr: must be positive"])):
        code, _, err = sdjax_cli("train", *args, "--workdir", tmp_path)
        assert code == 2 and all(m in err for m in messages), (code, err)


def _signal_at_line(proc, text, sig, delay=0.0):
    """Sends ``sig`` to ``proc`` ``delay`` seconds after it prints a line holding ``text``."""
    for line in proc.stdout:
        if text in line:
            time.sleep(delay)
            proc.send_signal(sig)
            return
    raise AssertionError(f"the run ended without printing {text!r}")


@pytest.mark.parametrize("moment, sig", [
    ("before the model is built", signal.SIGTERM),
    ("while the first step compiles", signal.SIGINT),
    ("during a checkpoint's save", signal.SIGTERM),
])
def test_a_signal_at_any_moment_exits_cleanly_and_the_run_resumes(tmp_path, moment, sig):
    config_file = tmp_path / "tiny.py"
    config_file.write_text(CONFIG_FILE)
    env = dict(os.environ, JAX_ENABLE_X64="0")
    # A checkpoint every step: a signal after a step lands while its checkpoint is being saved.
    # Five steps: the signal comes by step 2, and what follows it is only the resume's claim.
    argv = _cli(tmp_path / "run", config_file, "--set", "runtime.checkpoint_every=1", "--set", "steps=5")
    run = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "run" / "metrics.jsonl"
    if moment == "during a checkpoint's save":
        _signal_after_step(run, log, 2, sig)
    else:
        _signal_at_line(run, "sdjax train: convolutions", sig, delay=0.0 if moment.startswith("before") else 1.5)
    _, err = run.communicate(timeout=300)
    name = signal.Signals(sig).name
    assert run.returncode == 128 + sig, err[-2000:]
    assert "Traceback" not in err and f"sdjax train: {name} " in err, err[-2000:]
    ckpt = Checkpoints(tmp_path / "run" / "checkpoints", TINY)
    steps = ckpt.steps()
    ckpt.close()
    logged = [json.loads(x)["step"] for x in log.read_text().splitlines()] if log.exists() else []
    if "before training started" in err:
        assert not steps and not logged
    else:
        assert "checkpoint saved" in err and steps and max(steps) == logged[-1] < 5
    # The resume, in this process: the CLI's part ended with the signal.
    assert train(override(TINY, ["runtime.checkpoint_every=1", "steps=5"]), tmp_path / "run",
                 show_progress=False)["step"] == 5
    assert [json.loads(x)["step"] for x in log.read_text().splitlines()] == list(range(1, 6))
