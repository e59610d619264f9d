"""What ``sdjax train`` does: one training run, one process of a multi-process run, or a
local launch of several processes.

Multi-process (multi-host) training is JAX's multi-controller model: every process runs
the same program on its own devices, ``jax.distributed.initialize`` joins them, the
jitted step's gradient all-reduce crosses processes, and each process loads only its rows
of the global batch (``sdjax.train.step.process_rows``). Process 0 writes the logs,
TensorBoard, pictures and progress bar; every process takes part in each checkpoint save
(Orbax: the primary writes the replicated state). On CPU the processes talk through gloo,
so several processes on one machine run exactly the code two hosts would (loopback only).

* ``run_training(..., distributed=True)``: ``jax.distributed.initialize()`` finds the
  cluster itself (SLURM, TPU pods, or ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES``
  / ``JAX_PROCESS_ID``); ``coordinator``/``num_processes``/``process_id`` say it outright.
* ``launch_local(argv, num_processes)``: starts ``num_processes`` copies of an
  ``sdjax train`` command on this machine with a free loopback port and waits for them;
  when one fails, the others are stopped and the error names the process and its log.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

import jax

from sdjax.config import TrainConfig
from sdjax.errors import ArgumentError
from sdjax.train import train

#: How long a process waits for the others to join before it stops (seconds).
JOIN_TIMEOUT_S = 300
#: How long the others wait on a process that stopped answering before they stop (seconds).
HEARTBEAT_TIMEOUT_S = 60


class ProcessFailed(RuntimeError):
    """A process of a local multi-process run failed (the others were stopped)."""


def join_cluster(*, coordinator: str | None = None, num_processes: int | None = None,
                 process_id: int | None = None, join_timeout: float = JOIN_TIMEOUT_S,
                 heartbeat_timeout: float = HEARTBEAT_TIMEOUT_S) -> None:
    """``jax.distributed.initialize``, with CPU collectives through gloo and a clear stop
    when the others do not join within ``join_timeout`` seconds.

    JAX ends a process that times out while joining with a C++ abort and a stack trace; a
    watchdog thread says instead which process waited for whom, and exits with status 1.
    """
    given = {"coordinator": coordinator, "num_processes": num_processes, "process_id": process_id}
    if any(v is not None for v in given.values()) and any(v is None for v in given.values()):
        missing = ", ".join("{" + k + ":name}" for k, v in given.items() if v is None)
        raise ArgumentError(f"an explicit cluster needs {{coordinator:name}}, {{num_processes:name}} and "
                            f"{{process_id:name}} together; missing {missing}", **given)
    if num_processes is not None:
        if num_processes < 1:
            raise ArgumentError(f"{{num_processes}}: expected at least 1, got {num_processes}",
                                num_processes=num_processes)
        if not 0 <= process_id < num_processes:
            raise ArgumentError(f"{{process_id}}: expected 0..{num_processes - 1} (with {num_processes} processes), "
                                f"got {process_id}", process_id=process_id)
        host, _, port = coordinator.rpartition(":")
        if not host or not port.isdigit():
            raise ArgumentError(f"{{coordinator}}: expected HOST:PORT, got {coordinator!r}", coordinator=coordinator)
    # Only the CPU client reads this; GPUs and TPUs bring their own collectives.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    who = (f"process {process_id} of {num_processes} (coordinator {coordinator})" if num_processes is not None
           else "this process (cluster found from the environment)")

    def give_up():
        print(f"sdjax train: error: {who}: the other processes did not join within {join_timeout:g} s "
              "(--join-timeout); start every process with the same --coordinator and --num-processes, "
              "each with its own --process-id", file=sys.stderr, flush=True)
        os._exit(1)

    watchdog = threading.Timer(join_timeout, give_up)
    watchdog.daemon = True
    watchdog.start()
    try:
        # JAX's own deadline a little later than ours, so the clear message comes first.
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                                   process_id=process_id, initialization_timeout=int(join_timeout) + 10,
                                   heartbeat_timeout_seconds=max(int(heartbeat_timeout), 1))
    finally:
        watchdog.cancel()


def run_training(config: TrainConfig, workdir: str | Path, *, distributed: bool = False,
                 coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None,
                 join_timeout: float = JOIN_TIMEOUT_S, show_progress: bool = True, init_from=None,
                 force: bool = False) -> dict:
    """Trains (or resumes) ``config`` in ``workdir``; returns the last logged metrics.
    ``init_from``: start a new run from that checkpoint's network weights (``train``).

    With ``distributed`` (implied by ``coordinator``), ``join_cluster`` runs first and this
    process becomes one of the run's; only process 0 shows progress.
    """
    if distributed or coordinator is not None or num_processes is not None or process_id is not None:
        join_cluster(coordinator=coordinator, num_processes=num_processes, process_id=process_id,
                     join_timeout=join_timeout)
    return train(config, workdir, show_progress=show_progress and jax.process_index() == 0, init_from=init_from,
                 force=force)


def free_port() -> int:
    """A TCP port on loopback that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_local(argv: Sequence[str], num_processes: int, *, log_dir: str | Path, port: int | None = None,
                 timeout: float | None = None, poll_s: float = 0.2) -> int:
    """Runs ``num_processes`` copies of ``python -m sdjax <argv>`` on this machine, each with
    ``--coordinator 127.0.0.1:PORT --num-processes N --process-id I`` added, and waits.

    Process 0 writes to this terminal; the others to ``<log_dir>/process_<i>.log``. Each
    process sees one CPU device (``JAX_NUM_CPU_DEVICES=1``; set ``XLA_FLAGS`` or
    ``JAX_NUM_CPU_DEVICES`` yourself for more). Returns 0 when every process exits 0, and
    130 after a Ctrl-C that every process answered by saving a checkpoint; when one fails
    (or ``timeout`` seconds pass), the others are stopped and ``ProcessFailed`` names it,
    its exit status and its log.
    """
    if num_processes < 1:
        raise ArgumentError(f"{{num_processes}}: expected at least 1, got {num_processes}",
                            num_processes=num_processes)
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    port = port or free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES",
                                                             "JAX_PROCESS_ID")}
    env.setdefault("JAX_NUM_CPU_DEVICES", "1")
    procs, logs = [], []
    for i in range(num_processes):
        cmd = [sys.executable, "-m", "sdjax", *map(str, argv), "--coordinator", f"127.0.0.1:{port}",
               "--num-processes", str(num_processes), "--process-id", str(i)]
        log = None if i == 0 else (log_dir / f"process_{i}.log").open("w")
        logs.append(log)
        procs.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT if log else None))
    deadline = None if timeout is None else time.monotonic() + timeout
    interrupted = []
    try:
        # Ctrl-C reaches every process of the terminal's group: the children save a
        # checkpoint at their next logged step and exit 130; the launcher waits for that.
        previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(True))
    except ValueError:  # not the main thread
        previous = None
    try:
        while True:
            running = [p.poll() is None for p in procs]
            ok = (None, 0, 130) if interrupted else (None, 0)
            failed = next(((i, p.returncode) for i, p in enumerate(procs) if p.returncode not in ok), None)
            if failed or not any(running) or (deadline is not None and time.monotonic() > deadline):
                break
            time.sleep(poll_s)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            if log is not None:
                log.close()
    if failed is None and interrupted:
        return 130
    if failed is None and any(p.returncode != 0 for p in procs):  # the timeout
        raise ProcessFailed(f"the {num_processes} processes did not finish within {timeout:g} s; stopped them "
                            f"(logs of processes 1..{num_processes - 1} in {log_dir})")
    if failed is not None:
        i, rc = failed
        how = f"signal {-rc} ({signal.Signals(-rc).name})" if rc < 0 else f"exit status {rc}"
        where = "its output is above" if i == 0 else f"its log: {log_dir / f'process_{i}.log'}"
        raise ProcessFailed(f"process {i} of {num_processes} stopped with {how}; stopped the others ({where})")
    return 0
