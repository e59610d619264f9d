"""Test-wide settings: the compilation cache, float64 where a module asks for it, Hypothesis profiles."""

import fcntl
import os
from pathlib import Path

# A persistent compilation cache shared by the tests and the processes they start (the
# CLI tests inherit the environment): the same tiny training step is compiled once per
# suite instead of once per test, and every small program too (an eager operation
# compiles for each new shape; written in milliseconds, they are found by the other worker,
# the CLI processes and the next run). Set before JAX initialises; an explicit setting wins.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
# XLA:CPU's code generation at optimisation level 1, not its default: the suite's programs
# compile for seconds to tens of seconds and run for milliseconds, and level 1 compiles
# them about a quarter faster for about a tenth more run time (docs/measurements.md, "The
# test suite's time"); results agree to float rounding. Inherited by the processes the
# tests start; a level in the caller's own XLA_FLAGS comes later and wins.
os.environ["XLA_FLAGS"] = " ".join(["--xla_backend_optimization_level=1", os.environ.get("XLA_FLAGS", "")]).strip()

import jax  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402


settings.register_profile(
    "default",
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile("thorough", max_examples=400, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(autouse=True)
def _x64_where_marked(request):
    """``jax_enable_x64`` for the tests marked ``float64`` (the property, golden and gradient
    tests: library code must keep its inputs' dtype, float64 in and float32 alike), off
    elsewhere. Off is what users run, and what the CLI's processes run: a training test and
    a CLI test then compile the same program and share its entry in the compilation cache
    (with x64 on, every jitted program is a different one)."""
    with jax.enable_x64(request.node.get_closest_marker("float64") is not None):
        yield


@pytest.fixture(scope="session")
def trained_tiny(tmp_path_factory, request):
    """A workdir of ``tests.train.tiny.LEARNED`` trained to its end: 300 steps, shared by the
    tests that need a model that learned (``tests/train/test_learning.py`` checks that it
    did; ``tests/jobs/test_commands.py`` runs predict and eval on it). Trained once per
    run: under pytest-xdist the workers share it through this run's temporary root (the
    first to ask trains it, under a lock)."""
    from sdjax.train import train
    from tests.train.tiny import LEARNED

    worker = getattr(request.config, "workerinput", None)
    root = tmp_path_factory.getbasetemp() if worker is None else tmp_path_factory.getbasetemp().parent
    workdir = root / "trained_tiny"
    with open(root / "trained_tiny.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (workdir / "trained").exists():
            train(LEARNED, workdir, show_progress=False)
            (workdir / "trained").touch()
    return workdir


@pytest.fixture
def sdjax_cli(capsys):
    """``run(*argv) -> (exit status, stdout, stderr)``: ``sdjax`` in this process, with the
    same parsing and error handling as ``python -m sdjax`` without a new interpreter's
    start-up (seconds each). The tests that need the real process (signals, exit on a
    crash, the entry point itself) start one."""
    from sdjax.cli import main

    def run(*argv):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:
            code = e.code
        captured = capsys.readouterr()
        if isinstance(code, str):  # sys.exit(message): the interpreter prints it, status 1
            return 1, captured.out, captured.err + code + "\n"
        return code or 0, captured.out, captured.err

    return run
