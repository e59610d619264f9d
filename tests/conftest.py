"""Test-wide settings (the compilation cache, XLA flags, float64 where a module asks for it, Hypothesis profiles) and shared fixtures."""

import fcntl
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# A persistent compilation cache shared by the tests and the processes they start (the
# CLI tests inherit the environment): the same tiny training step is compiled once per
# suite instead of once per test, and every small program too (an eager operation
# compiles for each new shape; written in milliseconds, they are found by the other worker,
# the CLI processes and the next run). Set before JAX initialises; an explicit setting wins.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".pytest_cache" / "jax"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
# XLA:CPU at optimisation level 0 with its elemental IR emitters instead of the MLIR
# fusion emitters, not XLA's defaults: the suite's programs compile for seconds and run for
# milliseconds, and these settings compile the tiny training step about 4x faster for about
# 2.5x its run time (docs/measurements.md, "The test suite's time"); results agree to float
# rounding. Users' runs keep XLA's defaults. Inherited by the processes the tests start; a
# flag in the caller's own XLA_FLAGS comes later and wins. XLA aborts a process on a flag
# it does not know, so the first pytest process checks that this jaxlib knows them (level 1
# alone if not) and records what it chose in SDJAX_TEST_XLA_FLAGS for the workers; set that
# variable yourself (even empty) to run the tests with XLA_FLAGS as given.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"


def _flags_this_jaxlib_knows(flags: str) -> str:
    probe = subprocess.run([sys.executable, "-c", "import jax; jax.devices('cpu')"], capture_output=True, text=True,
                           env=dict(os.environ, XLA_FLAGS=flags))
    if probe.returncode == 0:
        return flags
    print(f"tests/conftest.py: this jaxlib refused XLA_FLAGS={flags!r} ({probe.stderr.strip()[-300:]}); the tests "
          "compile at optimisation level 1 alone", file=sys.stderr)
    return "--xla_backend_optimization_level=1"


if "SDJAX_TEST_XLA_FLAGS" not in os.environ:
    os.environ["SDJAX_TEST_XLA_FLAGS"] = _flags_this_jaxlib_knows(TEST_XLA_FLAGS)
    os.environ["XLA_FLAGS"] = " ".join([os.environ["SDJAX_TEST_XLA_FLAGS"], os.environ.get("XLA_FLAGS", "")]).strip()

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


#: XLA flags for the 300-step learned run, after the tests' own: level 1 (with the test
#: flags' emitters) compiles the tiny step in about 11 s against 4 s at level 0, but runs a
#: step in about 0.13 s against 0.3 s, so over 300 steps it is the faster of the two.
LONG_RUN_XLA_FLAGS = "--xla_backend_optimization_level=1"


def once_per_run(tmp_path_factory, request, name: str, build) -> tuple[Path, object]:
    """``build(path)`` run once per test run into ``<run's temporary root>/name``; returns
    the path and what ``build`` returned (JSON, kept beside it). Under pytest-xdist the
    workers share it: the first to ask builds it under a lock, the others wait and read it.
    A build that failed half-way is redone from scratch."""
    worker = getattr(request.config, "workerinput", None)
    root = tmp_path_factory.getbasetemp() if worker is None else tmp_path_factory.getbasetemp().parent
    path, done = root / name, root / f"{name}.json"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(path, ignore_errors=True)
            done.write_text(json.dumps(build(path)))
    return path, json.loads(done.read_text())


@pytest.fixture(scope="session")
def trained_tiny(tmp_path_factory, request):
    """A workdir of ``tests.train.tiny.LEARNED`` trained to its end, shared by the tests
    that need a model that learned (``tests/train/test_learning.py`` checks that it did;
    ``tests/jobs/test_commands.py`` runs predict and eval on it). Trained once per run
    (``once_per_run``), in a process of its own with ``LONG_RUN_XLA_FLAGS``."""
    def build(workdir):
        code = ("import sys; from sdjax.train import train; from tests.train.tiny import LEARNED; "
                "train(LEARNED, sys.argv[1], show_progress=False)")
        env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {LONG_RUN_XLA_FLAGS}".strip())
        done = subprocess.run([sys.executable, "-c", code, str(workdir)], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=1800)
        assert done.returncode == 0, f"the learned run failed:\n{done.stderr[-3000:]}"

    return once_per_run(tmp_path_factory, request, "trained_tiny", build)[0]


#: The synthetic export in KITTI's raw and odometry layouts read by the data and the KITTI
#: recipe tests (``kitti_export``): drives, frames per drive, native image size, first seed.
KITTI_EXPORT = {"drives": 3, "frames": 7, "height": 64, "width": 208, "seed": 5}


@pytest.fixture(scope="session")
def kitti_export(tmp_path_factory, request):
    """``(root, summary)`` of ``KITTI_EXPORT`` written by ``sdjax.data.synthetic.export``,
    once per run (``once_per_run``); read only (``tests/data/conftest.py``'s ``kitti_copy``
    is a copy a test may damage)."""
    from sdjax.data.synthetic.export import export

    return once_per_run(tmp_path_factory, request, "kitti_export",
                        lambda root: export(root, **KITTI_EXPORT, show_progress=False))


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
