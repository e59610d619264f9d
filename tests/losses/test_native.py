"""The C++ label-distance kernel (``sdjax.losses.native``) against the XLA form of
``smoothed_label_distance``: values and ``uv``-gradients, batched, at the borders, with
ignore labels; and its fallback where it cannot be built."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdjax.config import RuntimeConfig
from sdjax import _native, cli
from sdjax import semantics as sem
from sdjax.losses import native, objective, smoothed_label_distance
from tests.losses import scenes

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

WHY = native.unavailable_reason()
needs_kernel = pytest.mark.skipif(WHY is not None, reason=f"label-distance kernel unavailable: {WHY}")


def _case(rng, h, w, H, W, classes=5):
    lt = rng.integers(0, classes, (h, w)).astype(np.int32)
    ls = rng.integers(0, classes, (H, W)).astype(np.int32)
    ls[0, 0] = lt[-1, -1] = sem.IGNORE
    # Samples inside, past every border, and exactly on the last row / column.
    uv = np.stack([rng.uniform(-1.5, W + 0.5, (h, w)), rng.uniform(-1.5, H + 0.5, (h, w))], -1)
    uv[0, 0] = (W - 1, H - 1)
    return jnp.asarray(lt), jnp.asarray(ls), jnp.asarray(uv, jnp.float32)


def _both(lt, ls, uv, num_classes):
    """(value, d sum(sin(value)) / d uv) for each impl; sin makes the cotangent non-uniform."""
    out = {}
    for impl in ("xla", "native"):
        f = lambda uv, impl=impl: smoothed_label_distance(lt, ls, uv, num_classes=num_classes, impl=impl)  # noqa: E731
        out[impl] = (f(uv), jax.grad(lambda uv, f=f: jnp.sum(jnp.sin(f(uv))))(uv))
    return out


@needs_kernel
@pytest.mark.parametrize("h, w, H, W", [(16, 20, 12, 24), (1, 5, 1, 5), (3, 3, 2, 2), (1, 1, 1, 1), (4, 1, 4, 1)])
def test_kernel_equals_the_xla_form(h, w, H, W):
    lt, ls, uv = _case(np.random.default_rng(h * 100 + W), h, w, H, W)
    got = _both(lt, ls, uv, 6)
    (v_x, g_x), (v_n, g_n) = got["xla"], got["native"]
    assert v_n.dtype == jnp.float32 and g_n.dtype == jnp.float32
    np.testing.assert_allclose(v_n, v_x, atol=2e-7)
    np.testing.assert_allclose(g_n, g_x, atol=2e-7)
    if H * W > 1:  # not a trivial case (a 1x1 source has no gradient)
        assert float(jnp.max(v_x)) > 0.1 and float(jnp.max(jnp.abs(g_x))) > 0.01


@needs_kernel
@settings(max_examples=10)
@given(seed=st.integers(0, 2**31 - 1), classes=st.integers(1, 19))
def test_kernel_equals_the_xla_form_on_random_scenes(seed, classes):
    lt, ls, uv = _case(np.random.default_rng(seed), 6, 8, 5, 9, classes=classes)
    got = _both(lt, ls, uv, 19)
    np.testing.assert_allclose(got["native"][0], got["xla"][0], atol=2e-7)
    np.testing.assert_allclose(got["native"][1], got["xla"][1], atol=2e-7)


@needs_kernel
def test_kernel_under_vmap_and_jit_matches_per_example():
    rng = np.random.default_rng(3)
    cases = [_case(rng, 5, 7, 5, 7) for _ in range(6)]
    lt, ls, uv = (jnp.stack([c[i] for c in cases]).reshape(2, 3, *cases[0][i].shape) for i in range(3))
    f = jax.jit(jax.vmap(jax.vmap(lambda a, b, u: smoothed_label_distance(a, b, u, num_classes=6, impl="native"))))
    got = f(lt, ls, uv)
    for k, (a, b, u) in enumerate(cases):
        want = smoothed_label_distance(a, b, u, num_classes=6, impl="xla")
        np.testing.assert_allclose(got[k // 3, k % 3], want, atol=2e-7)


@needs_kernel
def test_the_objective_is_the_same_with_either_impl():
    s = scenes.moving_car_scene()
    T0 = jnp.asarray(scenes.perturb(scenes.poses(s), [0.02, 0, 0.05, 0, 0.01, 0]), jnp.float32)
    depths = jnp.asarray(s.depths, jnp.float32) * 1.1
    out = {}
    for impl in ("xla", "native"):
        def ss(depths, T, impl=impl):
            return objective(s.images, depths, T, s.semantics, s.K, ss_impl=impl)[1]["ss"]

        out[impl] = jax.jit(jax.value_and_grad(ss, argnums=(0, 1)))(depths, T0)
    assert float(out["xla"][0]) > 0.01
    np.testing.assert_allclose(out["native"][0], out["xla"][0], rtol=1e-5)
    for g_n, g_x in zip(out["native"][1], out["xla"][1]):
        assert float(jnp.max(jnp.abs(g_x))) > 0
        np.testing.assert_allclose(g_n, g_x, rtol=1e-3, atol=1e-4 * float(jnp.max(jnp.abs(g_x))))


def test_auto_takes_xla_for_float64_and_native_refuses_it():
    lt, ls, uv = _case(np.random.default_rng(0), 4, 4, 4, 4)
    d = smoothed_label_distance(lt, ls, uv.astype(jnp.float64), dtype=jnp.float64, impl="auto")
    assert d.dtype == jnp.float64
    if WHY is None:
        with pytest.raises(ValueError, match='impl="native" computes float32'):
            smoothed_label_distance(lt, ls, uv, dtype=jnp.float64, impl="native")


def test_unknown_impl_is_refused():
    with pytest.raises(ValueError, match=r"runtime.ss_impl: expected one of \('auto', 'native', 'xla'\)"):
        RuntimeConfig(ss_impl="c++")
    lt, ls, uv = _case(np.random.default_rng(0), 4, 4, 4, 4)
    with pytest.raises(ValueError, match="ss_impl: expected one of"):
        smoothed_label_distance(lt, ls, uv, impl="fast")


def test_native_is_refused_off_the_cpu(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert native.resolve("auto") == "xla"
    with pytest.raises(native.NativeUnavailable, match="CPU backend only"):
        native.resolve("native")


@pytest.fixture
def failed_build(monkeypatch, tmp_path):
    """A fresh cache and a compiler that fails: the kernel cannot be had."""
    monkeypatch.setenv("SDJAX_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", "false")
    native._load.cache_clear()
    yield monkeypatch
    native._load.cache_clear()


def test_without_the_kernel_auto_falls_back_and_native_says_why(failed_build, tmp_path, capsys):
    runs = []
    real_run = _native.subprocess.run
    failed_build.setattr(_native.subprocess, "run", lambda *a, **k: runs.append(a) or real_run(*a, **k))
    why = native.unavailable_reason()
    assert why is not None and "building label_distance.cc failed" in why
    lt, ls, uv = _case(np.random.default_rng(0), 4, 4, 4, 4)
    want = smoothed_label_distance(lt, ls, uv, impl="xla")
    np.testing.assert_array_equal(smoothed_label_distance(lt, ls, uv, impl="auto"), want)
    assert native.status("auto").startswith("xla (the C++ kernel not used: building label_distance.cc failed")
    assert len(runs) == 1  # the failure is kept, not rebuilt by every call
    with pytest.raises(native.NativeUnavailable, match='ss_impl="native": building label_distance.cc failed'):
        smoothed_label_distance(lt, ls, uv, impl="native")
    # The command line: bad input (exit 2) naming the option and the reason, no traceback.
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "--config", "synthetic_small", "--workdir", str(tmp_path / "run"),
                  "--set", "runtime.ss_impl=native", "--no-progress"])
    assert exit_.value.code == 2
    assert 'ss_impl="native": building label_distance.cc failed' in capsys.readouterr().err
