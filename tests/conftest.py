"""Test-wide settings: float64 available for property and gradient tests, Hypothesis profiles."""

import os
from pathlib import Path

# A persistent compilation cache shared by the tests and the processes they start (the
# CLI tests inherit the environment): the same tiny training step is compiled once per
# suite instead of once per test. Set before JAX initialises; an explicit setting wins.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

# Library code must respect its inputs' dtype; enabling x64 lets the tests use float64
# where they need it and also checks that float32 inputs stay float32.
jax.config.update("jax_enable_x64", True)

settings.register_profile(
    "default",
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile("thorough", max_examples=400, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
