"""oneDNN's convolutions through the XLA FFI (sdjax.models.onednn): each kernel against
XLA's own convolution, values and gradients, over strides, paddings and odd sizes; the
layers and the network under ``impl="onednn"``; and what happens where it cannot run.

The kernel tests skip, saying why, where the extension cannot be built (no ``onednn``
extra, or no C++ compiler); the fallback tests run everywhere.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx
from hypothesis import given, settings
from hypothesis import strategies as st
from jax import lax
from jax.test_util import check_grads

from sdjax import _native, cli
from sdjax.models import DepthNet, DepthNetConfig
from sdjax.models import layers as L
from sdjax.models import onednn
from tests.models.nets import depth_graphs

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

DN = ("NHWC", "HWIO", "NHWC")
WHY = onednn.unavailable_reason()
needs_onednn = pytest.mark.skipif(WHY is not None, reason=f"oneDNN extension unavailable: {WHY}")


def _data(rng, x_shape, w_shape):
    x = jnp.asarray(rng.normal(size=x_shape), jnp.float32)
    w = jnp.asarray(rng.normal(size=w_shape) / np.sqrt(np.prod(w_shape[:3])), jnp.float32)
    return x, w


def _assert_same_function(ours, ref, x, w, rng):
    """Values and both gradients of ``ours`` equal ``ref``'s (float32 rounding)."""
    y_ref = ref(x, w)
    dy = jnp.asarray(rng.normal(size=y_ref.shape), jnp.float32)
    y, (dx, dw) = jax.jit(lambda a, b, g: (ours(a, b), jax.vjp(ours, a, b)[1](g)))(x, w, dy)
    dx_ref, dw_ref = jax.vjp(ref, x, w)[1](dy)
    for got, want in ((y, y_ref), (dx, dx_ref), (dw, dw_ref)):
        assert got.shape == want.shape and got.dtype == jnp.float32
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * float(jnp.max(jnp.abs(want))))


@needs_onednn
@settings(max_examples=12)
@given(n=st.integers(1, 3), h=st.integers(1, 13), w=st.integers(1, 13), c=st.integers(1, 9), co=st.integers(1, 9),
       k=st.sampled_from([1, 3, 5, 7]), s=st.sampled_from([1, 2]), pad=st.integers(-1, 3), seed=st.integers(0, 99))
def test_conv_equals_xla_values_and_gradients(n, h, w, c, co, k, s, pad, seed):
    lo, hi = pad, (k - 1) - pad  # "SAME"-like for pad = (k-1)/2, cropping for pad < 0
    if (h + lo + hi - k) < 0 or (w + lo + hi - k) < 0:
        return  # no output pixel
    rng = np.random.default_rng(seed)
    x, kernel = _data(rng, (n, h, w, c), (k, k, c, co))
    padding = ((lo, hi), (hi, lo))
    _assert_same_function(lambda a, b: onednn.conv(a, b, (s, s), padding),
                          lambda a, b: lax.conv_general_dilated(a, b, (s, s), padding, dimension_numbers=DN),
                          x, kernel, rng)


@needs_onednn
@pytest.mark.parametrize("x_shape, w_shape, strides, padding", [
    ((4, 32, 104, 64), (3, 3, 64, 128), (2, 2), ((0, 1), (0, 1))),   # the encoder's strided 3x3 ("SAME", even)
    ((2, 33, 51, 19), (7, 7, 19, 32), (2, 2), ((3, 3), (3, 3))),      # the first semantic layer, odd sizes
    ((2, 16, 20, 32), (5, 5, 32, 16), (1, 1), ((2, 2), (2, 2))),
    ((3, 10, 12, 3), (5, 3, 3, 5), (2, 1), ((-1, 2), (1, -1))),       # rectangular kernel, mixed strides, crops
    # The deepest level: oneDNN's gemm-based weight gradient, with its im2col scratchpad
    # (it crashed on the library's shared scratchpad; each call now has its own).
    ((12, 2, 7, 512), (3, 3, 512, 512), (1, 1), ((1, 1), (1, 1))),
])
def test_conv_on_network_like_shapes(x_shape, w_shape, strides, padding):
    rng = np.random.default_rng(1)
    x, w = _data(rng, x_shape, w_shape)
    _assert_same_function(lambda a, b: onednn.conv(a, b, strides, padding),
                          lambda a, b: lax.conv_general_dilated(a, b, strides, padding, dimension_numbers=DN),
                          x, w, rng)


@needs_onednn
@pytest.mark.parametrize("x_shape, w_shape, strides", [
    ((2, 4, 13, 64), (3, 3, 64, 32), (2, 2)),
    ((3, 5, 7, 6), (3, 3, 6, 4), (2, 2)),
    ((2, 4, 4, 3), (3, 3, 3, 2), (2, 1)),
    ((1, 3, 5, 2), (4, 4, 2, 3), (2, 2)),
])
def test_conv_transpose_equals_xla_values_and_gradients(x_shape, w_shape, strides):
    rng = np.random.default_rng(2)
    x, w = _data(rng, x_shape, w_shape)
    _assert_same_function(lambda a, b: onednn.conv_transpose(a, b, strides),
                          lambda a, b: lax.conv_transpose(a, b, strides, "SAME", dimension_numbers=DN),
                          x, w, rng)


@needs_onednn
def test_conv_under_vmap_and_check_grads():
    rng = np.random.default_rng(3)
    x, w = _data(rng, (3, 2, 6, 7, 4), (3, 3, 4, 5))
    pad = ((1, 1), (1, 1))
    ours = jax.jit(jax.vmap(lambda a: onednn.conv(a, w, (2, 2), pad)))(x)
    ref = jax.vmap(lambda a: lax.conv_general_dilated(a, w, (2, 2), pad, dimension_numbers=DN))(x)
    np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-5)
    # Finite differences in float32: loose, but they see a gradient of the wrong function.
    check_grads(lambda a, b: onednn.conv(a, b, (1, 1), pad), (x[0], w), order=1, modes=["rev"],
                              eps=1e-2, atol=5e-2, rtol=5e-2)


@needs_onednn
def test_the_kernel_clock_counts_each_call_and_its_time():
    """A forward is one oneDNN call, its VJP two more (input and weight gradient); the
    clock's times grow with a convolution ~10^4 times the work and never go negative."""
    rng = np.random.default_rng(5)
    pad = ((1, 1), (1, 1))
    f = jax.jit(lambda a, b: onednn.conv(a, b, (1, 1), pad))
    g = jax.jit(jax.grad(lambda a, b: jnp.sum(onednn.conv(a, b, (1, 1), pad) ** 2), argnums=(0, 1)))
    small, big = _data(rng, (1, 4, 4, 3), (3, 3, 3, 4)), _data(rng, (4, 64, 64, 32), (3, 3, 32, 32))
    for args in (small, big):  # compiled, and the primitives built, before the clock runs
        jax.block_until_ready((f(*args), g(*args)))

    def clocked(fn, args):
        k0 = onednn.kernel_clock()
        jax.block_until_ready(fn(*args))
        return onednn.kernel_clock() - k0

    assert clocked(f, small).calls == 1
    assert clocked(g, small).calls == 3
    for k in (clocked(f, small), clocked(g, big)):
        assert k.run_s > 0 and k.wait_s >= 0
    # Medians of five, so that one preempted call on a busy machine does not decide it.
    assert np.median([clocked(g, big).run_s for _ in range(5)]) > 3 * np.median([clocked(g, small).run_s
                                                                                 for _ in range(5)])


def test_the_kernel_clock_is_none_without_the_extension(fresh_extension, tmp_path):
    fresh_extension.setenv("SDJAX_ONEDNN_ROOT", str(tmp_path / "nowhere"))
    assert onednn.kernel_clock() is None


@needs_onednn
def test_layers_and_network_under_onednn_equal_xla():
    """Conv / ConvTranspose / the whole dual-encoder network: the same parameters, the same
    function and gradients under "onednn" as under "xla" (tiny levels take "fast")."""
    go, po, gp = depth_graphs("onednn")
    pp = po
    ours = nnx.merge(go, po)
    assert {m.impl for _, m in nnx.iter_modules(ours) if isinstance(m, (L.Conv, L.ConvTranspose))} == {"onednn"}
    rng = np.random.default_rng(5)
    x = jnp.asarray(rng.uniform(size=(2, 64, 96, 3)), jnp.float32)
    s = jax.nn.one_hot(jnp.asarray(rng.integers(0, 19, (2, 64, 96))), 19, dtype=x.dtype)

    def loss(graph):
        return lambda p: sum(jnp.sum(d * (i + 1)) for i, d in enumerate(nnx.merge(graph, p)(x, s)))

    (vo, grado), (vp, gradp) = (jax.jit(jax.value_and_grad(loss(g)))(p) for g, p in ((go, po), (gp, pp)))
    np.testing.assert_allclose(vo, vp, rtol=1e-5)
    flat_o, flat_p = jax.tree.leaves(grado), jax.tree.leaves(gradp)
    assert len(flat_o) == len(flat_p) > 40
    for a, b in zip(flat_o, flat_p):
        np.testing.assert_allclose(a, b, rtol=2e-3, atol=2e-4 * float(jnp.max(jnp.abs(b))))
    # The compiled step really calls oneDNN (and float64 does not: it takes "fast").
    hlo = jax.jit(jax.grad(loss(go))).lower(po).as_text()
    assert "SdjaxConvWeightGrad" in hlo and "SdjaxConvForward" in hlo and "SdjaxConvInputGrad" in hlo
    p64 = jax.tree.map(lambda a: a.astype(jnp.float64), po)
    assert "SdjaxConv" not in jax.jit(lambda p: nnx.merge(go, p)(x.astype(jnp.float64),
                                                                  s.astype(jnp.float64))).lower(p64).as_text()


@needs_onednn
def test_auto_takes_onednn_on_one_cpu_device():
    if jax.default_backend() != "cpu" or jax.device_count() != 1:
        pytest.skip("auto keeps the XLA layers off the CPU and with several devices")
    assert L.resolve_impl("auto") == "onednn"
    assert onednn.status().startswith("oneDNN 3.")


def test_conv_rejects_what_it_cannot_run():
    x, w = jnp.zeros((1, 4, 4, 3), jnp.float32), jnp.zeros((3, 3, 3, 2), jnp.float32)
    with pytest.raises(TypeError, match="float32 only"):
        onednn.conv(x.astype(jnp.float64), w.astype(jnp.float64))
    with pytest.raises(ValueError, match=r"expected x \[N, H, W, C\]"):
        onednn.conv(x, jnp.zeros((3, 3, 4, 2), jnp.float32))
    with pytest.raises(ValueError, match="larger than the input"):
        onednn.conv(x, jnp.zeros((7, 7, 3, 2), jnp.float32))


@needs_onednn
@pytest.mark.parametrize("hwoi, w_shape", [(False, (3, 3, 2, 3)), (True, (3, 3, 3, 2))])
def test_the_kernels_check_channels_in_either_kernel_layout(hwoi, w_shape):
    # HWIO wants [.., C=3, Co=2], HWOI [.., Co=2, C=3]: each shape here is the other layout's.
    x = jnp.ones((1, 4, 4, 3), jnp.float32)
    call = lambda w: onednn._call("fwd", (1, 2, 2, 2), x, w, (1, 1), (0, 0), hwoi)
    with pytest.raises(jax.errors.JaxRuntimeError, match="kernel's channels do not match"):
        jax.block_until_ready(call(jnp.zeros(w_shape, jnp.float32)))
    right = jnp.ones(w_shape[:2] + w_shape[2:][::-1], jnp.float32)
    np.testing.assert_allclose(call(right), np.full((1, 2, 2, 2), 27.0))  # 3 x 3 taps x 3 channels


@pytest.fixture
def fresh_extension(monkeypatch, tmp_path):
    """The extension looked up again (no cached load), built into an empty cache."""
    monkeypatch.setenv("SDJAX_CACHE_DIR", str(tmp_path / "cache"))
    onednn._load.cache_clear()
    yield monkeypatch
    onednn._load.cache_clear()


def test_without_onednn_auto_falls_back_and_onednn_says_why(fresh_extension, tmp_path, capsys):
    fresh_extension.setenv("SDJAX_ONEDNN_ROOT", str(tmp_path / "nowhere"))
    why = onednn.unavailable_reason()
    assert why is not None and "no oneDNN headers" in why and "nowhere" in why and "sdjax[onednn]" in why
    assert not onednn.available() and onednn.status().startswith("oneDNN unavailable: no oneDNN headers")
    if jax.default_backend() == "cpu":
        assert L.resolve_impl("auto") == "fast"
    with pytest.raises(onednn.OneDNNUnavailable, match='conv_impl="onednn": no oneDNN headers'):
        L.resolve_impl("onednn")
    with pytest.raises(onednn.OneDNNUnavailable, match="no oneDNN headers"):
        DepthNet(DepthNetConfig(width=0.125), conv_impl="onednn", rngs=nnx.Rngs(0))
    # The command line: bad input (exit 2) naming the option and the reason, no traceback.
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "--config", "synthetic_small", "--workdir", str(tmp_path / "run"),
                  "--set", "runtime.conv_impl=onednn", "--no-progress"])
    assert exit_.value.code == 2
    assert 'conv_impl="onednn": no oneDNN headers' in capsys.readouterr().err


@needs_onednn
def test_a_failed_build_reports_the_compiler_output(fresh_extension, tmp_path):
    fresh_extension.setenv("CXX", "false")
    with pytest.raises(onednn.OneDNNUnavailable, match="building onednn_conv.cc failed"):
        onednn.build()
    fresh_extension.setenv("CXX", "/nonexistent/g++")
    runs = []
    real_run = _native.subprocess.run
    fresh_extension.setattr(_native.subprocess, "run", lambda *a, **k: runs.append(a) or real_run(*a, **k))
    assert "building onednn_conv.cc failed" in onednn.unavailable_reason()
    # Kept: the layers that ask next (resolve_impl("auto") for each) do not rebuild.
    assert L.resolve_impl("auto") == "fast" and not onednn.available() and len(runs) == 1
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    fresh_extension.setenv("SDJAX_CACHE_DIR", str(blocker / "sub"))
    with pytest.raises(onednn.OneDNNUnavailable, match="cannot write the build folder .*SDJAX_CACHE_DIR"):
        onednn.build()


def test_onednn_is_refused_off_the_cpu(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    with pytest.raises(onednn.OneDNNUnavailable, match="CPU backend only"):
        L.resolve_impl("onednn")
