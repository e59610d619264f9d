"""The XLA:CPU workaround (``sdjax._xla_cpu``): with it, jitted Jacobians of a warp are right."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import _xla_cpu
from sdjax import sampling


def _warp_terms(H, W):
    """Two outputs of a depth map ``[H, W]``: a warped image's L1 error, the mean square depth."""
    rng = np.random.default_rng(0)
    images = jnp.asarray(rng.uniform(size=(2, H, W, 3)), jnp.float32)
    target = jnp.asarray(rng.uniform(size=(H, W, 3)), jnp.float32)
    depth = jnp.asarray(rng.uniform(3, 30, size=(H, W)), jnp.float32)
    grid = jnp.stack(jnp.meshgrid(jnp.arange(W, dtype=jnp.float32), jnp.arange(H, dtype=jnp.float32)), -1)
    shift = jnp.asarray([[-20.0, 5.0], [20.0, -5.0]])

    def f(d):
        warped = jax.vmap(lambda im, s: sampling.bilinear(im, grid + s / d[..., None])[0])(images, shift)
        return {"a": jnp.mean(d * d), "b": jnp.mean(jnp.abs(target - warped))}

    return f, depth


def _jacobian_error() -> float:
    """The largest relative error of the jitted Jacobian's rows against each output's gradient."""
    f, depth = _warp_terms(64, 208)
    jac = jax.jit(jax.jacrev(f))(depth)
    errors = []
    for name in ("a", "b"):
        grad = jax.grad(lambda d: f(d)[name])(depth)  # noqa: B023
        errors.append(float(jnp.max(jnp.abs(jac[name] - grad)) / jnp.max(jnp.abs(grad))))
    return max(errors)


def test_with_the_flag_the_jitted_jacobian_of_a_warp_equals_each_outputs_gradient():
    # 64 x 208 (the main job's size): without the flag jaxlib 0.10.2 returns zeros for
    # output "b"'s row here. In a process of its own: the flag must precede JAX's backend.
    code = "import sdjax; from tests.test_xla_cpu import _jacobian_error; print(_jacobian_error())"
    got = _run(code, SDJAX_YNN_REDUCE="0")
    assert float(got.stdout.split()[-1]) < 1e-4, got.stdout


@pytest.mark.parametrize("flags, version, expected", [
    ("", "0.10.2", _xla_cpu.FLAG),
    ("--xla_backend_optimization_level=0", "0.9.0", f"--xla_backend_optimization_level=0 {_xla_cpu.FLAG}"),
    ("--xla_cpu_experimental_ynn_fusion_type=", "0.10.2", "--xla_cpu_experimental_ynn_fusion_type="),
    ("", "0.8.3", ""),
    ("", "unknown", ""),
])
def test_the_flag_is_added_only_where_wanted_and_known(flags, version, expected):
    assert _xla_cpu.flags_with_workaround(flags, version) == expected


def _run(code: str, **env) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "SDJAX_YNN_REDUCE")} | env
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, check=True,
                          cwd=Path(__file__).resolve().parent.parent)


def _import_sdjax(code_before: str, **env) -> subprocess.CompletedProcess:
    return _run(f"import os, warnings; warnings.simplefilter('always'); import jax\n{code_before}\nimport sdjax; "
                "print(repr(os.environ.get('XLA_FLAGS', '')))", **env)


def test_import_sets_the_flag_only_where_asked():
    assert _xla_cpu.FLAG in _import_sdjax("", SDJAX_YNN_REDUCE="0").stdout
    assert _xla_cpu.FLAG not in _import_sdjax("").stdout


def test_import_after_the_backend_started_warns():
    got = _import_sdjax("jax.numpy.ones(2).sum()", SDJAX_YNN_REDUCE="0")
    assert _xla_cpu.FLAG not in got.stdout
    assert "CPU backend started before sdjax was imported" in got.stderr


def test_status_says_whether_the_flag_is_set(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", _xla_cpu.FLAG)
    assert _xla_cpu.status() == "YNN reduce fusions: off (sdjax._xla_cpu)"
    monkeypatch.setenv("XLA_FLAGS", "")
    assert _xla_cpu.status().startswith("YNN reduce fusions: XLA's default (SDJAX_YNN_REDUCE=0 turns them off")
