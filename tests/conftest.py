"""Test-wide settings: float64 available for property and gradient tests, Hypothesis profiles."""

import os

import jax
from hypothesis import HealthCheck, settings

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
