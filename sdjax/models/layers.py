r"""Convolutions that XLA:CPU runs well, numerically the plain ones.

The networks are SfMLearner's; what changes here is only how a convolution is *computed*.
Measured layer by layer (``experiments/bench_layers.py``; the numbers in
docs/measurements.md, "Convolutions"), XLA's own lowering has three slow spots, each
replaced by an equivalent formulation:

1. **Transposed convolution** (``lax.conv_transpose``, stride 2): XLA dilates the input
   with zeros and runs a stride-1 convolution over it; its weight gradient is a
   convolution with a window the size of the output and runs at a few GFLOP/s, hundreds
   of times slower than PyTorch's for the same layer. ``conv_transpose``
   computes each of the ``s x s`` output-pixel phases as a stride-1 convolution of the
   undilated input with the kernel taps that land on that phase (for the 3x3, stride-2
   layers: kernels of 2x2, 2x1, 1x2 and 1x1) and interleaves them: the same sums, no
   multiplications by zero.
2. **The input gradient of a strided convolution** is a transposed convolution: the same
   phase decomposition (``_conv_input_grad``).
3. **Weight gradients.** XLA expresses them as a convolution whose window is the whole
   feature map. For 3x3 stride-1 layers with 64 or more channels on a side, ``conv``
   computes them instead as ``k^2`` matrix products of the input with shifted copies of
   the output gradient (or vice versa, whichever has fewer channels); elsewhere XLA's
   own was measured as fast or faster and is kept.

Tiny feature maps (the network's 1x4 and 2x7 levels) are computed by an explicit
im2col and one matrix product: XLA's convolution runs them an order of magnitude
slower than their FLOPs warrant.

``conv`` and ``conv_transpose`` match ``lax.conv_general_dilated`` and
``lax.conv_transpose(padding="SAME")`` to float rounding, values and gradients
(``tests/models/test_layers.py``). ``Conv`` and ``ConvTranspose`` are ``nnx.Conv`` and
``nnx.ConvTranspose`` with the same parameters, initialisation and checkpoints; their
``impl`` attribute selects ``"fast"`` (this module), ``"onednn"`` (oneDNN's own kernels
through the XLA FFI, ``sdjax.models.onednn``: the optional ``onednn`` extra) or ``"xla"``
(the plain lowering, the reference).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import nnx
from jax import lax

from sdjax.models import onednn

__all__ = ["Conv", "ConvTranspose", "IMPLS", "conv", "conv_transpose", "describe_impl", "resolve_impl"]

#: The convolution implementations; "auto" picks one for the default backend.
IMPLS = ("auto", "fast", "onednn", "xla")
_DN = ("NHWC", "HWIO", "NHWC")
#: Feature maps with at most this many output pixels go through im2col + one GEMM.
_SMALL_PIXELS = 32


def _xla_conv(x, w, strides, padding):
    return lax.conv_general_dilated(x, w, strides, padding, dimension_numbers=_DN)


def _out_size(n, k, s, lo, hi):
    return (n + lo + hi - k) // s + 1


def _patches(x, k, strides, padding):
    """im2col: ``[N, H, W, C]`` -> ``[N, Ho, Wo, kh * kw * C]`` (tap-major, then channel)."""
    (kh, kw), (sh, sw), ((pt, pb), (pl, pr)) = k, strides, padding
    N, H, W, C = x.shape
    Ho, Wo = _out_size(H, kh, sh, pt, pb), _out_size(W, kw, sw, pl, pr)
    xp = lax.pad(x, jnp.zeros((), x.dtype), ((0, 0, 0), (pt, pb, 0), (pl, pr, 0), (0, 0, 0)))
    cols = [xp[:, i : i + sh * (Ho - 1) + 1 : sh, j : j + sw * (Wo - 1) + 1 : sw] for i in range(kh) for j in range(kw)]
    return jnp.concatenate(cols, axis=-1)


def _small_conv(x, w, strides, padding):
    kh, kw, C, Co = w.shape
    p = _patches(x, (kh, kw), strides, padding)
    return (p.reshape(-1, kh * kw * C) @ w.reshape(-1, Co)).reshape(*p.shape[:3], Co)


def _stride1_weight_grad(x, dy, k, padding):
    """``dW[a, b] = sum_{n,i,j} xpad[n, i + a, j + b] dy[n, i, j]`` for a stride-1 conv,
    as ``k^2`` GEMMs over the shifted copies of whichever of ``x``, ``dy`` is narrower."""
    (kh, kw), ((pt, pb), (pl, pr)) = k, padding
    N, H, W, C = x.shape
    _, Ho, Wo, Co = dy.shape
    if Co <= C:
        # Shift dy instead of x: xpad[i + a] dy[i] = x[i'] dy[i' + pt - a], i' = i + a - pt.
        dp = lax.pad(dy, jnp.zeros((), dy.dtype),
                     ((0, 0, 0), (kh - 1 - pt, H + pt - Ho, 0), (kw - 1 - pl, W + pl - Wo, 0), (0, 0, 0)))
        x2 = x.reshape(-1, C)
        taps = [x2.T @ dp[:, kh - 1 - a : kh - 1 - a + H, kw - 1 - b : kw - 1 - b + W].reshape(-1, Co)
                for a in range(kh) for b in range(kw)]
    else:
        xp = lax.pad(x, jnp.zeros((), x.dtype), ((0, 0, 0), (pt, pb, 0), (pl, pr, 0), (0, 0, 0)))
        d2 = dy.reshape(-1, Co)
        taps = [xp[:, a : a + Ho, b : b + Wo].reshape(-1, C).T @ d2 for a in range(kh) for b in range(kw)]
    return jnp.stack(taps).reshape(kh, kw, C, Co)


def _taps(n_out, k, s, offset):
    """Output phases of a strided correlation, per spatial axis.

    For each phase ``a`` (outputs ``o = s m + a``, ``0 <= o < n_out``) the pairs ``(t, d)``
    of kernel tap ``t`` and input offset ``d`` with ``y[s m + a] = sum_t w[t] x[m + d]``,
    where ``offset(a, t)`` gives ``s d`` (a tap whose offset is not a multiple of ``s``
    misses the phase); and the phase's length."""
    out = []
    for a in range(s):
        taps = [(t, offset(a, t) // s) for t in range(k) if offset(a, t) % s == 0]
        out.append((sorted(taps, key=lambda p: p[1]), len(range(a, n_out, s))))
    return out


def _phase_correlate(x, w, rows, cols, out_shape, *, swap_channels: bool):
    """``y[s m + a, s l + b] = sum_{t, u} w[t, u] x[m + d_t, l + d_u]``, phase by phase.

    ``rows`` / ``cols`` come from ``_taps``; ``swap_channels`` uses ``w``'s channel axes
    transposed (an input gradient). Each phase is one stride-1 ``conv`` of ``x`` with the
    taps that reach it; the phases are interleaved."""
    N, H, W, _ = x.shape
    Ho, Wo = out_shape
    sh, sw = len(rows), len(cols)
    Co = w.shape[2] if swap_channels else w.shape[3]
    Mh, Mw = -(-Ho // sh), -(-Wo // sw)
    grid = []
    for taps_h, n_h in rows:
        line = []
        for taps_w, n_w in cols:
            if not taps_h or not taps_w:
                line.append(jnp.zeros((N, Mh, Mw, Co), x.dtype))
                continue
            (th, dh), (tw, dw) = zip(*taps_h), zip(*taps_w)
            sub = _dense_kernel(w, th, dh, tw, dw)
            sub = jnp.swapaxes(sub, 2, 3) if swap_channels else sub
            pad = ((-dh[0], n_h - 1 + dh[-1] - (H - 1)), (-dw[0], n_w - 1 + dw[-1] - (W - 1)))
            y = conv(x, sub, (1, 1), pad)
            line.append(jnp.pad(y, ((0, 0), (0, Mh - n_h), (0, Mw - n_w), (0, 0))))
        grid.append(jnp.stack(line, axis=3))  # N Mh Mw sw C
    y = jnp.stack(grid, axis=2)  # N Mh sh Mw sw C
    return y.reshape(N, Mh * sh, Mw * sw, Co)[:, :Ho, :Wo]


def _dense_kernel(w, th, dh, tw, dw):
    """The taps ``th x tw`` of ``w`` placed at offsets ``dh x dw`` (sorted) in a dense
    kernel over ``dh[0]..dh[-1]`` x ``dw[0]..dw[-1]`` (zeros at offsets no tap has)."""
    sub = w[jnp.asarray(th)][:, jnp.asarray(tw)]
    if tuple(dh) == tuple(range(dh[0], dh[-1] + 1)) and tuple(dw) == tuple(range(dw[0], dw[-1] + 1)):
        return sub
    dense = jnp.zeros((dh[-1] - dh[0] + 1, dw[-1] - dw[0] + 1) + w.shape[2:], w.dtype)
    ih = jnp.asarray([d - dh[0] for d in dh])
    iw = jnp.asarray([d - dw[0] for d in dw])
    return dense.at[ih[:, None], iw[None, :]].set(sub)


def _conv_input_grad(dy, w, x_shape, strides, padding):
    """``dx`` of ``conv``: for stride 1 a correlation with the flipped kernel; strided, a
    transposed convolution computed phase by phase."""
    kh, kw = w.shape[:2]
    (sh, sw), ((pt, _), (pl, _)) = strides, padding
    H, W = x_shape[1:3]
    if (sh, sw) == (1, 1):
        pad = ((kh - 1 - pt, H + pt - dy.shape[1]), (kw - 1 - pl, W + pl - dy.shape[2]))
        return conv(dy, jnp.swapaxes(w[::-1, ::-1], 2, 3), (1, 1), pad)
    # dx[q] = sum over s i + t - p = q of w[t] dy[i]; for q = s m + a: i = m + (a + p - t) / s.
    rows = _taps(H, kh, sh, lambda a, t: a + pt - t)
    cols = _taps(W, kw, sw, lambda a, t: a + pl - t)
    return _phase_correlate(dy, w, rows, cols, (H, W), swap_channels=True)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _conv(x, w, strides, padding):
    if _small(x, w, strides, padding):
        return _small_conv(x, w, strides, padding)
    return _xla_conv(x, w, strides, padding)


def _small(x, w, strides, padding):
    Ho = _out_size(x.shape[1], w.shape[0], strides[0], *padding[0])
    Wo = _out_size(x.shape[2], w.shape[1], strides[1], *padding[1])
    return Ho * Wo <= _SMALL_PIXELS


def _conv_fwd(x, w, strides, padding):
    return _conv(x, w, strides, padding), (x, w)


def _conv_bwd(strides, padding, res, dy):
    x, w = res
    kh, kw, C, Co = w.shape
    if _small(x, w, strides, padding):
        p = _patches(x, (kh, kw), strides, padding)
        d2 = dy.reshape(-1, Co)
        dw = (p.reshape(-1, kh * kw * C).T @ d2).reshape(w.shape)
        _, pullback = jax.vjp(lambda x_: _patches(x_, (kh, kw), strides, padding), x)
        (dx,) = pullback((d2 @ w.reshape(-1, Co).T).reshape(p.shape))
        return dx, dw
    dx = _conv_input_grad(dy, w, x.shape, strides, padding)
    if strides == (1, 1) and kh * kw <= 9 and max(C, Co) >= 64:
        dw = _stride1_weight_grad(x, dy, (kh, kw), padding)
    else:
        # Measured: for large kernels, few channels or strides XLA's own weight gradient
        # is as fast or faster (experiments/bench_layers.py). A scan over row blocks
        # with an im2col GEMM each was 30 % faster per 5x5 / 7x7 layer but slowed the
        # whole step by 15 % (the loop serialises what XLA otherwise overlaps).
        _, pullback = jax.vjp(lambda w_: _xla_conv(x, w_, strides, padding), w)
        (dw,) = pullback(dy)
    return dx, dw


_conv.defvjp(_conv_fwd, _conv_bwd)


def conv(x, w, strides=(1, 1), padding=((0, 0), (0, 0))):
    """``lax.conv_general_dilated(x, w, strides, padding)`` in NHWC / HWIO, with the
    gradients above.

    Args:
      x: ``[N, H, W, C]``.
      w: ``[kh, kw, C, Co]``.
      strides: ``(sh, sw)``.
      padding: ``((top, bottom), (left, right))`` (negative values crop).

    Returns:
      ``[N, Ho, Wo, Co]``.
    """
    return _conv(x, w, tuple(strides), tuple(tuple(p) for p in padding))


def conv_transpose(x, w, strides=(2, 2)):
    """``lax.conv_transpose(x, w, strides, "SAME")`` (NHWC / HWIO, the kernel not
    flipped: Flax's ``ConvTranspose``), each output phase a stride-1 ``conv``.

    Args:
      x: ``[N, H, W, C]``.
      w: ``[kh, kw, C, Co]``.
      strides: ``(sh, sw)``.

    Returns:
      ``[N, sh H, sw W, Co]``.
    """
    (kh, kw, _, _), (sh, sw) = w.shape, tuple(strides)
    _, H, W, _ = x.shape
    # lax's "SAME" transposed padding: the dilated input is padded by pad_a in front.
    pad_h, pad_w = (onednn.same_transpose_pad(k, s) for k, s in ((kh, sh), (kw, sw)))
    rows = _taps(sh * H, kh, sh, lambda a, t: a + t - pad_h)
    cols = _taps(sw * W, kw, sw, lambda a, t: a + t - pad_w)
    return _phase_correlate(x, w, rows, cols, (sh * H, sw * W), swap_channels=False)


def resolve_impl(impl: str, *, platform: str | None = None) -> str:
    """``"auto"`` -> on CPU ``"onednn"`` where its extension loads and the process sees one
    device, else ``"fast"`` (XLA:CPU's own transposed convolutions and weight gradients are
    slow, see ``experiments/bench_layers.py``); ``"xla"`` on other backends (cuDNN and the
    TPU compiler run the plain convolutions best). ``"onednn"`` raises
    ``OneDNNUnavailable`` saying why where it cannot run; others unchanged. ``platform``
    is the one the program is lowered for (``"cpu"``, ``"cuda"``, ``"rocm"``, ``"tpu"``;
    default this process's backend): a CPU program lowered in a process of another
    backend takes ``"fast"``, since oneDNN's custom calls exist only in a CPU process."""
    if impl not in IMPLS:
        raise ValueError(f"convolution implementation: expected one of {IMPLS}, got {impl!r}")
    here = jax.default_backend()
    target = here if platform is None else platform
    if impl == "onednn":
        if target != "cpu" or here != "cpu":
            raise onednn.OneDNNUnavailable(f'conv_impl="onednn" runs on the CPU backend only, this program\'s is '
                                           f"{target!r}" + ("" if here == target else f" (this process's: {here!r})"))
        onednn.require()
    if impl == "auto":
        if target != "cpu":
            return "xla"
        # With several devices the custom call would gather a sharded batch (no partitioning rule).
        return "onednn" if here == "cpu" and jax.device_count() == 1 and onednn.available() else "fast"
    return impl


def describe_impl(impl: str) -> str:
    """One line for run headers: what ``impl`` resolves to here, and why where ``"auto"``
    could not take oneDNN (e.g. ``fast (XLA; oneDNN not used: no oneDNN headers ...)``)."""
    got = resolve_impl(impl)
    if got == "onednn":
        return f"onednn ({onednn.status()})"
    if got == "fast" and impl == "auto":
        why = onednn.unavailable_reason() or f"{jax.device_count()} devices (the custom call is not partitioned)"
        return f"fast (XLA; oneDNN not used: {why})"
    return f"{got} (XLA)"


class _Switchable:
    """The ``impl`` switch shared by ``Conv`` and ``ConvTranspose``: Flax's own call for
    ``"xla"``, else ``_fast(x, kernel)`` on the dtype-promoted operands, plus the bias."""

    def _set_impl(self, impl: str):
        if impl not in IMPLS:
            raise ValueError(f"{type(self).__name__}: argument `impl` must be one of {IMPLS}, got {impl!r}")
        self.impl = resolve_impl(impl)

    def __call__(self, x):
        if self.impl == "xla":
            return super().__call__(x)
        b = None if self.bias is None else self.bias[...]
        x, w, b = self.promote_dtype((x, self.kernel[...], b), dtype=self.dtype)
        # oneDNN's kernels here are float32 ones; other dtypes take XLA's. Layers whose
        # smaller feature map has at most _SMALL_PIXELS pixels run faster as "fast"'s
        # im2col GEMMs or phases than as oneDNN calls (experiments/bench_layers.py).
        use_onednn = (self.impl == "onednn" and x.dtype == w.dtype == jnp.float32
                      and self._min_pixels(x, w) > _SMALL_PIXELS)
        y = self._onednn(x, w) if use_onednn else self._fast(x, w)
        return y if b is None else y + b


class Conv(_Switchable, nnx.Conv):
    """``nnx.Conv`` (2-D, NHWC, explicit or "SAME" padding, no dilation or groups) computed
    by ``conv`` (``impl="fast"``) or by Flax itself (``impl="xla"``)."""

    def __init__(self, *args, impl: str = "auto", **kwargs):
        super().__init__(*args, **kwargs)
        self._set_impl(impl)

    def _pads(self, x, w):
        pad = self.padding
        if isinstance(pad, str):
            pad = lax.padtype_to_pads(x.shape[1:3], w.shape[:2], self.strides, pad)
        return pad

    def _fast(self, x, w):
        return conv(x, w, self.strides, self._pads(x, w))

    def _min_pixels(self, x, w):
        (pt, pb), (pl, pr) = self._pads(x, w)
        ho = _out_size(x.shape[1], w.shape[0], self.strides[0], pt, pb)
        wo = _out_size(x.shape[2], w.shape[1], self.strides[1], pl, pr)
        return min(ho * wo, x.shape[1] * x.shape[2])

    def _onednn(self, x, w):
        return onednn.conv(x, w, self.strides, self._pads(x, w))


class ConvTranspose(_Switchable, nnx.ConvTranspose):
    """``nnx.ConvTranspose`` with ``padding="SAME"`` computed by ``conv_transpose``
    (``impl="fast"``) or by Flax itself (``impl="xla"``)."""

    def __init__(self, *args, impl: str = "auto", **kwargs):
        super().__init__(*args, **kwargs)
        if self.padding != "SAME":
            raise ValueError(f"ConvTranspose: only padding='SAME' is implemented, got {self.padding!r}")
        self._set_impl(impl)

    def _fast(self, x, w):
        return conv_transpose(x, w, self.strides)

    def _min_pixels(self, x, w):
        return x.shape[1] * x.shape[2]

    def _onednn(self, x, w):
        return onednn.conv_transpose(x, w, self.strides)
