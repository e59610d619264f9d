"""The fast convolutions equal the plain ones: values and gradients, every code path."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx
from jax.test_util import check_grads

from sdjax.config import RuntimeConfig
from sdjax.models import DepthNet, DepthNetConfig
from sdjax.models import layers as L
from sdjax.models import onednn
from tests.models.nets import depth_graphs
from tests.pullbacks import values_and_pullbacks

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

DN = ("NHWC", "HWIO", "NHWC")
# (N, H, W, C, Co, k, stride): 3x3 / 5x5 / 7x7, strides 1 and 2, odd and even sizes, a 1x1,
# channel counts on both sides of the weight-gradient choice (max(C, Co) >= 64).
CONVS = [(2, 9, 11, 3, 4, 3, 1), (2, 9, 11, 3, 4, 3, 2), (2, 10, 12, 3, 4, 7, 2), (2, 10, 13, 5, 4, 5, 2),
         (1, 8, 8, 3, 2, 5, 1), (2, 7, 9, 4, 3, 1, 1), (1, 6, 7, 70, 5, 3, 1), (1, 6, 7, 5, 66, 3, 1),
         (2, 1, 4, 6, 5, 3, 1), (2, 2, 7, 6, 5, 3, 2)]


@pytest.fixture(params=["im2col", "conv"])
def small_pixels(request, monkeypatch):
    """Run each case through the tiny-map im2col path and through the convolution path."""
    monkeypatch.setattr(L, "_SMALL_PIXELS", 10**9 if request.param == "im2col" else 0)


@pytest.mark.parametrize("case", CONVS, ids=str)
def test_conv_matches_lax_values_and_gradients(case, small_pixels):
    N, H, W, C, Co, k, s = case
    rng = np.random.default_rng(1)
    x, w = jnp.asarray(rng.normal(size=(N, H, W, C))), jnp.asarray(rng.normal(size=(k, k, C, Co)))
    p = (k - 1) // 2
    pad = ((p, p), (p, p))
    (yf, yg), grads = values_and_pullbacks(lambda x, w: L.conv(x, w, (s, s), pad),
                            lambda x, w: jax.lax.conv_general_dilated(x, w, (s, s), pad, dimension_numbers=DN), x, w)
    np.testing.assert_allclose(yf, yg, rtol=1e-12, atol=1e-12)
    for got, want in grads:
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("case", [(2, 4, 5, 3, 4, 3), (2, 1, 4, 6, 5, 3), (1, 3, 3, 2, 2, 5), (2, 5, 6, 3, 2, 4)], ids=str)
def test_conv_transpose_matches_lax_same(case, small_pixels):
    N, H, W, C, Co, k = case
    rng = np.random.default_rng(2)
    x, w = jnp.asarray(rng.normal(size=(N, H, W, C))), jnp.asarray(rng.normal(size=(k, k, C, Co)))
    (yf, yg), grads = values_and_pullbacks(lambda x, w: L.conv_transpose(x, w, (2, 2)),
                            lambda x, w: jax.lax.conv_transpose(x, w, (2, 2), "SAME", dimension_numbers=DN), x, w)
    assert yf.shape == (N, 2 * H, 2 * W, Co)
    np.testing.assert_allclose(yf, yg, rtol=1e-12, atol=1e-12)
    for got, want in grads:
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


def test_conv_gradients_pass_numerical_check():
    rng = np.random.default_rng(3)
    x, w = jnp.asarray(rng.normal(size=(1, 7, 8, 3))), jnp.asarray(rng.normal(size=(3, 3, 3, 2)))
    check_grads(lambda x, w: L.conv(x, w, (2, 2), ((1, 1), (1, 1))), (x, w), order=1, modes=("rev",))
    check_grads(lambda x, w: L.conv_transpose(x, w), (x, w), order=1, modes=("rev",))


def test_layers_keep_flax_parameters_and_reject_bad_options():
    a = L.Conv(3, 4, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)), rngs=nnx.Rngs(0))
    b = nnx.Conv(3, 4, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)), rngs=nnx.Rngs(0))
    np.testing.assert_array_equal(a.kernel[...], b.kernel[...])
    x = jnp.asarray(np.random.default_rng(4).normal(size=(2, 9, 10, 3)), jnp.float32)
    np.testing.assert_allclose(a(x), b(x), atol=1e-5)
    with pytest.raises(ValueError, match="impl"):
        L.Conv(3, 4, (3, 3), impl="cuda", rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="SAME"):
        L.ConvTranspose(3, 4, (3, 3), strides=(2, 2), padding="VALID", rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="conv_impl expected one of"):
        DepthNet(DepthNetConfig(width=0.125), conv_impl="mkldnn", rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="runtime.conv_impl: expected one of"):
        RuntimeConfig(conv_impl="mkldnn")


def test_depth_network_fast_equals_xla_values_and_gradients():
    """The whole dual-encoder network, both implementations, the same parameters."""
    gf, pf, gp = depth_graphs("fast")
    rng = np.random.default_rng(5)
    x = jnp.asarray(rng.uniform(size=(1, 32, 64, 3)))
    s = jax.nn.one_hot(jnp.asarray(rng.integers(0, 19, (1, 32, 64))), 19, dtype=x.dtype)
    pf = jax.tree.map(lambda a: a.astype(jnp.float64), pf)

    def loss(graph):
        return lambda p: sum(jnp.sum(d * (i + 1)) for i, d in enumerate(nnx.merge(graph, p)(x, s)))

    # Jitted: op by op, the two networks' backward passes take a minute to dispatch.
    (vf, gradf), (vp, gradp) = (jax.jit(jax.value_and_grad(loss(g)))(pf) for g in (gf, gp))
    np.testing.assert_allclose(vf, vp, rtol=1e-12)
    flat_f, flat_p = jax.tree.leaves(gradf), jax.tree.leaves(gradp)
    assert len(flat_f) == len(flat_p) > 40
    for a, b in zip(flat_f, flat_p):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(b))))


def test_auto_picks_onednn_or_the_fast_layers_on_cpu_and_xla_elsewhere(monkeypatch):
    assert RuntimeConfig().conv_impl == "auto"
    on_cpu = "onednn" if jax.device_count() == 1 and onednn.available() else "fast"
    assert L.resolve_impl("auto") == (on_cpu if jax.default_backend() == "cpu" else "xla")
    assert L.describe_impl("auto").startswith(L.resolve_impl("auto"))
    assert L.Conv(3, 4, (3, 3), rngs=nnx.Rngs(0)).impl == L.resolve_impl("auto")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert L.resolve_impl("auto") == "xla" and L.resolve_impl("fast") == "fast"
    assert L.ConvTranspose(3, 4, (3, 3), strides=(2, 2), padding="SAME", rngs=nnx.Rngs(0)).impl == "xla"
    with pytest.raises(ValueError, match="expected one of"):
        L.resolve_impl("cudnn")
