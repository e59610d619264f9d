"""One device against two in one process, and multi-process training, really run: two
processes on this machine over jax.distributed (gloo on loopback), against one process with
two CPU devices."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from sdjax.cli import main
from sdjax.config import override
from sdjax.data.pipeline import SyntheticSource
from sdjax.train import create, make_optimizer, make_train_step, shard
from sdjax.train.distributed import ProcessFailed, free_port, launch_local
from tests.train.test_loop import ROOT, _cli, _final_params, _signal_after_step
from tests.train.tiny import CONFIG_FILE, SMOOTH, TINY

ENV = dict(os.environ, JAX_ENABLE_X64="0")
#: The survivor's wait for a killed peer (--heartbeat-timeout; the default is 60 s). At
#: 10 s, both processes were once taken for dead while three compilations shared two cores.
HEARTBEAT_S = 30
#: The smooth TINY (tests.train.tiny.SMOOTH) with the kernels "auto" picks for several
#: devices, named, so that one device and two run the same kernels and differ only by the
#: split of the batch. Its one-device step is test_checkpoint.py's resume with other kernels.
PARALLEL = [*SMOOTH, "runtime.conv_impl=fast", "runtime.ss_impl=xla"]




def first_step(devices) -> dict:
    """One data-parallel step of ``PARALLEL`` over ``devices`` from its initial state: the
    loss and the first 50 values of each parameter."""
    config = override(TINY, PARALLEL)
    model, state = create(config)
    step = make_train_step(model, config.loss, make_optimizer(config), ss_impl=config.runtime.ss_impl)
    d = config.data
    src = SyntheticSource(seed=config.seed, drives=d.train_drives, frames=d.frames_per_drive, height=config.height,
                          width=config.width, semantic_noise=d.semantic_noise)
    mesh = jax.make_mesh((len(devices),), ("data",), devices=devices, axis_types=(jax.sharding.AxisType.Auto,))
    state, metrics = step(*shard(state, src.batch(0, config.batch_size), mesh))
    return {"loss": float(metrics["loss"]), "params": [np.asarray(x).ravel()[:50].tolist() for x in jax.tree.leaves(state.params)]}


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory):
    """One process with two CPU devices: ``first_step`` over both, then
    its whole run by ``train`` into ``workdir`` (the reference of the multi-process test).
    One process for both: the run reuses the step the first traced and compiled."""
    workdir = tmp_path_factory.mktemp("two_devices") / "run"
    code = ("import json, sys, jax; from sdjax.config import override; from sdjax.train import train; "
            "from tests.train.test_distributed import PARALLEL, first_step; from tests.train.tiny import TINY; "
            "assert jax.device_count() == 2, jax.devices(); step = first_step(jax.devices()); "
            "train(override(TINY, PARALLEL), sys.argv[1], show_progress=False); print(json.dumps(step))")
    out = subprocess.run([sys.executable, "-c", code, str(workdir)], capture_output=True, text=True, timeout=600,
                         cwd=ROOT, env=dict(ENV, JAX_NUM_CPU_DEVICES="2"))
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1]), workdir


def test_two_devices_give_the_single_device_result(two_devices):
    two, _ = two_devices
    one = first_step(jax.devices()[:1])  # here: one device, the program of test_checkpoint's resume
    # The loss sums its pixels in another order over two shards: measured 4e-6 apart (one
    # example's loss instead of the batch's would be percents).
    np.testing.assert_allclose(two["loss"], one["loss"], rtol=3e-5)
    # Adam's first update, lr g / (|g| + eps), moves a weight whose gradient is near eps by
    # a part of lr that rounding changes: measured 8e-7 apart at most, lr is 2e-4.
    for a, b in zip(one["params"], two["params"]):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)


def _metrics(workdir):
    return [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines()]


def test_two_processes_train_as_one_with_two_devices_and_resume_after_sigkill(two_devices, tmp_path):
    _, reference = two_devices  # one process, two devices
    config_file = tmp_path / "tiny.py"
    config_file.write_text(CONFIG_FILE)
    t0 = time.monotonic()
    sets = [a for s in PARALLEL for a in ("--set", s)]

    # Two processes of one CPU device each, started by hand as on two hosts; process 1 is
    # killed after step 9 (checkpoint 4 complete, 8 perhaps mid-save).
    port, run = free_port(), tmp_path / "two"
    procs = [subprocess.Popen(_cli(run, config_file, *sets, "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
                                   "--process-id", str(i), "--join-timeout", "120",
                                   "--heartbeat-timeout", str(HEARTBEAT_S)),
                              cwd=ROOT, env=dict(ENV, JAX_NUM_CPU_DEVICES="1"), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    _signal_after_step(procs[1], run / "metrics.jsonl", 9, signal.SIGKILL)
    t_kill = time.monotonic()
    _, err0 = procs[0].communicate(timeout=120)  # no hang: JAX stops the survivor
    procs[1].communicate(timeout=60)
    waited = time.monotonic() - t_kill
    assert procs[1].returncode == -signal.SIGKILL and procs[0].returncode != 0, err0[-2000:]
    # Detected by JAX's heartbeat (or at once, by a collective that loses its peer).
    assert waited < HEARTBEAT_S + 30 and "another task died" in err0, err0[-2000:]
    print(f"two processes to step {9}: {t_kill - t0:.0f} s since the start; the survivor stopped {waited:.1f} s "
          "after the kill")
    steps = [r["step"] for r in _metrics(run)]
    assert 9 <= steps[-1] < 12 and (run / "checkpoints" / "4").is_dir()

    # Both restarted, by the local launcher this time: they resume from the last checkpoint.
    resumed = subprocess.run([sys.executable, "-m", "sdjax", "train", "--config", str(config_file), "--workdir",
                              str(run), "--no-progress", *sets, "--local-processes", "2", "--join-timeout", "120"],
                             cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "trained to step 12" in resumed.stdout
    print(f"resumed to step 12: {time.monotonic() - t0:.0f} s since the start")

    # The same losses at every step, and the same final parameters. Observed bit-identical
    # (the all-reduce of two shards adds the same two numbers either way); 1e-6 allowed.
    a, b = _metrics(reference), _metrics(run)
    assert [r["step"] for r in a] == [r["step"] for r in b] == list(range(1, 13))
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for key in ra.keys() - {"steps_per_s"}:  # every loss term and diagnostic
            np.testing.assert_allclose(rb[key], ra[key], rtol=1e-6, atol=1e-9, err_msg=f"step {ra['step']} {key}")
    step_a, _, params_a = _final_params(reference)
    step_b, meta, params_b = _final_params(run)
    assert step_a == step_b == meta["step"] == 12
    for pa, pb in zip(jax.tree.leaves(params_a), jax.tree.leaves(params_b)):
        np.testing.assert_allclose(pb, pa, rtol=1e-6, atol=1e-7)
    # Process 0 alone wrote the logs; process 1's output went to its log file.
    assert not list(run.glob("skipped*.json")) and (run / "logs" / "process_1.log").is_file()
    assert "trained to step 12" in (run / "logs" / "process_1.log").read_text()


def test_a_process_whose_peers_never_join_stops_with_a_clear_error(tmp_path):
    t = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "sdjax", "train", "--config", "synthetic_small", "--workdir",
                          str(tmp_path / "run"), "--coordinator", f"127.0.0.1:{free_port()}", "--num-processes", "2",
                          "--process-id", "0", "--join-timeout", "3"],
                         cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and time.monotonic() - t < 60
    assert "process 0 of 2" in out.stderr and "did not join within 3 s (--join-timeout)" in out.stderr
    assert "Check failure stack trace" not in out.stderr


def test_the_launcher_stops_the_others_and_names_the_failed_process(tmp_path):
    with pytest.raises(ProcessFailed, match=r"process [01] of 2 stopped with exit status 2; stopped the others"):
        launch_local(["train", "--config", "no_such_config", "--workdir", str(tmp_path / "run")], 2,
                     log_dir=tmp_path / "logs", timeout=120)


@pytest.mark.parametrize("args, message", [
    (["--coordinator", "127.0.0.1:1234"], "--coordinator, --num-processes and --process-id together; missing "
                                          "--num-processes, --process-id"),
    (["--coordinator", "127.0.0.1:1234", "--num-processes", "2", "--process-id", "2"],
     "--process-id 2: expected 0..1 (with 2 processes), got 2"),
    (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
     "--coordinator localhost: expected HOST:PORT, got 'localhost'"),
    (["--local-processes", "2", "--distributed"], "--local-processes: chooses the cluster itself; drop --distributed"),
])
def test_bad_cluster_arguments_are_named(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as e:
        main(["train", "--config", "synthetic_small", "--workdir", str(tmp_path), *args])
    assert e.value.code not in (0, None)
    assert message in capsys.readouterr().err + str(e.value.code)
