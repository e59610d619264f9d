"""How a run spreads over devices and processes: the data-parallel mesh and placement,
and JAX's multi-controller model (joining a cluster, barriers, a local launch).

Every process runs the same program on its own devices, ``jax.distributed.initialize``
(``join_cluster``) joins them, the jitted step's gradient all-reduce crosses processes,
and each process loads only its rows of the global batch (``process_rows``). Process 0
(``is_primary``) writes the logs, TensorBoard, pictures and progress bar; every process
takes part in each checkpoint save (Orbax: the primary writes the replicated state). On
CPU the processes talk through gloo, so several processes on one machine
(``launch_local``) run exactly the code two hosts would (loopback only).

* ``join_cluster()`` finds the cluster itself (SLURM, TPU pods, or
  ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``);
  ``coordinator``/``num_processes``/``process_id`` say it outright.
* ``launch_local(argv, num_processes)``: starts ``num_processes`` copies of an
  ``sdjax train`` command on this machine with a free loopback port and waits for them;
  when one fails, the others are stopped and the error names the process and its log.
"""

from __future__ import annotations

import itertools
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
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import NamedSharding, PartitionSpec
from orbax.checkpoint import multihost

from sdjax.errors import ArgumentError


def is_primary() -> bool:
    """Whether this is process 0, the one that writes logs and pictures."""
    return jax.process_index() == 0


def single_process() -> bool:
    """Whether the run has one process (no cluster joined)."""
    return jax.process_count() == 1


def own_name(stem: str, suffix: str) -> str:
    """A file name for what each process writes of its own: ``stem + suffix`` on process 0,
    ``stem.process_<i> + suffix`` on the others."""
    return stem + suffix if is_primary() else f"{stem}.process_{jax.process_index()}{suffix}"


def local_copy(tree):
    """This process's copy of replicated arrays (a picture is drawn by process 0 alone)."""
    return jax.tree.map(lambda x: x.addressable_data(0), tree)


def anyone(flag: bool) -> bool:
    """True on every process when ``flag`` is true on any (one small all-gather)."""
    if jax.process_count() == 1:
        return flag
    return bool(np.any(multihost_utils.process_allgather(np.asarray(flag))))


def mesh():
    """A 1-D data-parallel mesh over every device (of every process).

    Auto axis type: XLA propagates the shardings (batch split, parameters replicated) and
    inserts the gradient all-reduce, so the step's code has no sharding in it.
    """
    return jax.make_mesh((jax.device_count(),), ("data",), axis_types=(jax.sharding.AxisType.Auto,))


def process_rows(batch_size: int) -> tuple[int, int]:
    """The rows ``(lo, hi)`` of a global batch that this process loads and feeds."""
    per = batch_size // jax.process_count()
    return jax.process_index() * per, (jax.process_index() + 1) * per


#: How long a process waits at a barrier for the others (building the model, compiling).
BARRIER_TIMEOUT_S = 900
_barriers = itertools.count()


def barrier(name: str, *, timeout: float = BARRIER_TIMEOUT_S) -> None:
    """Waits until every process reaches ``name`` (a no-op with one process).

    A barrier of the coordination service, not a collective: on CPU, gloo gives each
    process only 30 s to join the first collective, less than building or compiling the
    model may differ by between processes; after that first one, a collective waits.
    """
    if jax.process_count() > 1:  # a barrier's key may be used once: number them
        key = f"sdjax {next(_barriers)}: {name}"
        multihost.get_barrier_sync_fn()(key=key, timeout_ms=int(timeout * 1000))


def replicate(state, m=None):
    """Places the state replicated over ``m`` (once per run: the step keeps it there).

    With several processes, each holds the same host copy (same seed, or the same
    checkpoint) and JAX checks that they agree; the processes meet at a ``barrier`` first.
    """
    barrier("replicate the state")
    if jax.process_count() > 1:
        # From host copies: a jitted computation's result is committed to its device, and
        # putting a committed array onto other processes' devices is a cross-host transfer
        # that CPU backends refuse. Each process supplies its own devices' copies from host.
        state = jax.tree.map(np.asarray, state)
    return jax.device_put(state, NamedSharding(m or mesh(), PartitionSpec()))


def shard_batch(batch: dict, m=None) -> dict:
    """Places the batch split along its first axis over ``m``.

    With one process ``batch`` is the global batch. With several (multi-host, after
    ``jax.distributed.initialize()``), ``batch`` is this process's rows of it
    (``process_rows``), assembled into the global array without any process holding all
    of it.
    """
    m = m or mesh()
    data = NamedSharding(m, PartitionSpec("data"))
    n = m.devices.size
    B = batch["images"].shape[0] * jax.process_count()
    if B % n:
        raise ValueError(f"batch_size {B} must be divisible by the number of devices ({n})")
    if jax.process_count() > 1:
        return {k: jax.make_array_from_process_local_data(data, np.asarray(v)) for k, v in batch.items()}
    return jax.device_put(batch, data)


def shard(state, batch: dict, m=None) -> tuple:
    """``(replicate(state, m), shard_batch(batch, m))``: both placed for the step."""
    m = m or mesh()
    return replicate(state, m), shard_batch(batch, m)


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
