r"""oneDNN's convolutions inside XLA:CPU, through the XLA FFI (optional: the ``onednn`` extra).

XLA:CPU's own convolution kernels run the depth network's weight gradients at 40-70
GFLOP/s on an AVX-512 core, where oneDNN (the library PyTorch runs on CPUs) reaches
~300 (``experiments/bench_layers.py``). This module calls oneDNN's forward, input-gradient
and weight-gradient convolution primitives from inside jitted code: three XLA FFI
handlers (``onednn_conv.cc``, beside this file) registered with
``jax.ffi.register_ffi_target`` and joined by a ``custom_vjp``. ``conv`` and
``conv_transpose`` compute what ``sdjax.models.layers.conv`` / ``conv_transpose`` (and
``lax``) compute, to float rounding, values and gradients (``tests/models/test_onednn.py``).

**Where oneDNN comes from.** ``pip install 'sdjax[onednn]'`` brings Intel's PyPI wheels
``onednn-cpu-gomp`` (``libdnnl.so``, the native-CPU build threaded by GNU OpenMP;
the newer ``onednn`` wheel is a SYCL build that finds no CPU device without Intel's
OpenCL runtime) and ``onednn-devel-cpu-gomp`` (its headers) into the environment's
``lib/`` and ``include/``. ``SDJAX_ONEDNN_ROOT`` points at another installation (a folder
with ``include/oneapi/dnnl/dnnl.hpp`` and ``lib/libdnnl.so``; oneDNN 3.x).

**Building.** The handlers are compiled on first use (``sdjax._native``: the C++ compiler
``$CXX``, else ``g++`` or ``c++``) against those headers and jaxlib's FFI headers, into
``$SDJAX_CACHE_DIR`` (default ``~/.cache/sdjax``) under a name that hashes the source, the
flags and the versions, so a jaxlib or oneDNN upgrade rebuilds; about 5 s, once. Compiling at install time instead would put jaxlib and the
oneDNN headers into every install's build environment, the plain one included; this way
installing without the extra, or without a compiler, is unchanged (pure XLA).

**When it runs.** ``conv_impl="onednn"`` asks for it (an error that says why when it cannot
load); ``"auto"`` takes it on a CPU backend with one device when it loads, else
``"fast"`` — with several devices XLA would have to gather a sharded batch onto every
device around each call (the custom call has no partitioning rule), so the partitioned
XLA layers are kept there. Only float32 runs through oneDNN; other dtypes take ``"fast"``.

``status()`` says which, and why: the training and benchmark headers print it.
``kernel_clock()`` times the calls (``experiments/bench.py`` reports the step's share).
"""

from __future__ import annotations

import ctypes
import functools
import os
import sysconfig
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sdjax import _native

__all__ = ["TARGETS", "KernelClock", "OneDNNUnavailable", "available", "build", "conv", "conv_transpose",
           "kernel_clock", "require", "same_transpose_pad", "status", "unavailable_reason"]

SOURCE = Path(__file__).with_name("onednn_conv.cc")
#: The FFI targets of the three kernels (forward, input gradient, weight gradient), as the
#: compiled HLO names them.
TARGETS = {"fwd": "SdjaxConvForward", "dx": "SdjaxConvInputGrad", "dw": "SdjaxConvWeightGrad"}
#: What to install for the extension (the README and the error messages say it).
INSTALL_HINT = "pip install 'sdjax[onednn]' (Intel's onednn-cpu-gomp wheels) and a C++ compiler"


class OneDNNUnavailable(ValueError):
    """The oneDNN extension cannot be built or loaded here; the message says why. A
    ``ValueError``: asking for ``conv_impl="onednn"`` here is a value this machine cannot
    honour (the command line reports it as bad input, exit status 2)."""


def _root() -> Path:
    env = os.environ.get("SDJAX_ONEDNN_ROOT")
    return Path(env) if env else Path(sysconfig.get_paths()["data"])


def _locate() -> tuple[Path, Path]:
    """(include dir, lib dir), or ``OneDNNUnavailable`` naming what is missing."""
    root = _root()
    inc, lib = root / "include", root / "lib"
    where = f"SDJAX_ONEDNN_ROOT={root}" if os.environ.get("SDJAX_ONEDNN_ROOT") else f"this environment ({root})"
    if not (inc / "oneapi" / "dnnl" / "dnnl.hpp").is_file():
        raise OneDNNUnavailable(f"no oneDNN headers (include/oneapi/dnnl/dnnl.hpp) in {where}; {INSTALL_HINT}")
    if not (lib / "libdnnl.so").exists():
        raise OneDNNUnavailable(f"no oneDNN library (lib/libdnnl.so) in {where}; {INSTALL_HINT}")
    return inc, lib


def build(*, force: bool = False) -> Path:
    """Compiles the FFI handlers (once per source, flags and versions) and returns the
    shared library's path; ``OneDNNUnavailable`` with the compiler's output if it fails."""
    inc, lib = _locate()
    # RPATH (not RUNPATH) so that libdnnl's own dependencies resolve from the same folder.
    return _native.compile_shared(SOURCE, name="sdjax_onednn", args=[f"-I{inc}"], force=force,
                                  link=[f"-L{lib}", "-ldnnl", f"-Wl,--disable-new-dtags,-rpath,{lib}"],
                                  tag=[(inc / "oneapi" / "dnnl" / "dnnl_version.h").read_bytes()],
                                  error=OneDNNUnavailable, hint=INSTALL_HINT)


@functools.cache
def _load() -> ctypes.CDLL | OneDNNUnavailable:
    """The loaded extension, or why it could not be had. The failure is kept too: every
    layer asks (``resolve_impl("auto")``), and a failing build must not rerun the compiler
    for each of them."""
    so = _native.load(build, TARGETS.values(), error=OneDNNUnavailable)
    if not isinstance(so, OneDNNUnavailable):
        so.sdjax_onednn_version.restype = ctypes.c_char_p
    return so


def unavailable_reason() -> str | None:
    """Why the extension cannot run here (``None``: it can; built and loaded on first call)."""
    got = _load()
    return str(got) if isinstance(got, OneDNNUnavailable) else None


def available() -> bool:
    """Whether ``conv_impl="onednn"`` can run (builds and loads the extension once)."""
    return unavailable_reason() is None


def status() -> str:
    """One line for run headers: the oneDNN version that runs, or why it does not."""
    why = unavailable_reason()
    return f"oneDNN {_load().sdjax_onednn_version().decode()}" if why is None else f"oneDNN unavailable: {why}"


class KernelClock(NamedTuple):
    """What this process's oneDNN calls have cost so far (or between two readings: ``b - a``).

    ``run_s`` is the time inside the calls (kernels and kernel reorders), ``wait_s`` the
    time calls waited for the one-call-at-a-time lock (an XLA thread idle while another's
    call has the cores). The calls run one at a time, so a train step cannot be shorter
    than its ``run_s``: where that is most of the step, the step is bound by oneDNN's
    kernels, the ones PyTorch runs, and not by XLA's part of it.
    """

    calls: int  #: oneDNN calls made
    wait_s: float  #: seconds waiting for the lock, summed over calls
    run_s: float  #: seconds inside the lock, summed over calls

    def __sub__(self, other: KernelClock) -> KernelClock:
        return KernelClock(self.calls - other.calls, self.wait_s - other.wait_s, self.run_s - other.run_s)


def kernel_clock() -> KernelClock | None:
    """The oneDNN calls' :class:`KernelClock` since the extension loaded; ``None`` where
    it cannot run here. Difference two readings to time a stretch of work."""
    so = _load()
    if isinstance(so, OneDNNUnavailable):
        return None
    out = (ctypes.c_int64 * 3)()
    so.sdjax_onednn_clock(out)
    return KernelClock(int(out[0]), out[1] / 1e9, out[2] / 1e9)


def require() -> None:
    """Raises ``OneDNNUnavailable`` (saying why) unless the extension runs here."""
    why = unavailable_reason()
    if why is not None:
        raise OneDNNUnavailable(f'conv_impl="onednn": {why}')


# --- the operations ---------------------------------------------------------------------

def _call(which: str, out_shape, a, b, strides, pads, hwoi: bool):
    return jax.ffi.ffi_call(TARGETS[which], jax.ShapeDtypeStruct(tuple(out_shape), jnp.float32),
                            vmap_method="sequential")(
        a, b, sh=strides[0], sw=strides[1], pt=pads[0], pl=pads[1], hwoi=int(hwoi))


def _linear_op(primal: str, adjoint: str, *, transposed: bool):
    """A convolution (``transposed=False``: ``y = fwd(x, w)``) or its transpose
    (``y = dx(x, w)``) as a ``custom_vjp`` over the three kernels: the input's cotangent is
    the other of ``fwd`` / ``dx``, the kernel's is ``dw`` of the underlying convolution's
    input and output gradient (for the transpose: the cotangent and the input). The transpose
    takes its kernel as HWOI (``hwoi``: the underlying convolution's output and input
    channels swapped, which oneDNN's kernel reorder reads for free; the weight gradient comes
    back in the same layout)."""
    hwoi = transposed

    @functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
    def op(a, w, strides, pads, out_shape):
        return _call(primal, out_shape, a, w, strides, pads, hwoi)

    def fwd(a, w, strides, pads, out_shape):
        return op(a, w, strides, pads, out_shape), (a, w)

    def bwd(strides, pads, out_shape, res, g):
        a, w = res
        x, dy = (g, a) if transposed else (a, g)
        return (_call(adjoint, a.shape, g, w, strides, pads, hwoi),
                _call("dw", w.shape, x, dy, strides, pads, hwoi))

    op.defvjp(fwd, bwd)
    return op


_conv = _linear_op("fwd", "dx", transposed=False)
# A transposed convolution is the input gradient of the strided convolution that maps its
# output back to its input.
_conv_t = _linear_op("dx", "fwd", transposed=True)


def same_transpose_pad(k: int, s: int) -> int:
    """The leading padding of the dilated input in ``lax.conv_transpose(..., "SAME")``
    (kernel ``k``, stride ``s``), as JAX computes it; shared with ``sdjax.models.layers``."""
    return k - 1 if s > k - 1 else -(-(k + s - 2) // 2)


def _check(name: str, x, w):
    if x.ndim != 4 or w.ndim != 4 or x.shape[3] != w.shape[2]:
        raise ValueError(f"onednn.{name}: expected x [N, H, W, C] and w [kh, kw, C, Co], got {x.shape} and {w.shape}")
    if x.dtype != jnp.float32 or w.dtype != jnp.float32:
        raise TypeError(f"onednn.{name}: float32 only, got {x.dtype} and {w.dtype}")


def _fit(x, axis: int, k: int, s: int, lo: int, hi: int):
    """Crops ``x`` along ``axis`` so that the leading pad is >= 0 and the input ends where
    the last window does (what oneDNN's shape check wants); returns (x, lo, out size)."""
    if lo < 0:
        x = jax.lax.slice_in_dim(x, -lo, None, axis=axis)
        lo = 0
    n = x.shape[axis]
    out = (n + lo + hi - k) // s + 1
    if out < 1:
        raise ValueError(f"convolution: kernel {k} with padding ({lo}, {hi}) is larger than the input ({n})")
    end = (out - 1) * s + k - lo  # the input rows the windows reach, padding excluded
    if end < n:
        x = jax.lax.slice_in_dim(x, 0, end, axis=axis)
    return x, lo, out


def conv(x, w, strides=(1, 1), padding=((0, 0), (0, 0))):
    """``lax.conv_general_dilated(x, w, strides, padding)`` in NHWC / HWIO, float32, run by
    oneDNN (forward, input and weight gradients).

    Args:
      x: ``[N, H, W, C]`` float32.
      w: ``[kh, kw, C, Co]`` float32.
      strides: ``(sh, sw)``.
      padding: ``((top, bottom), (left, right))`` (negative values crop).

    Returns:
      ``[N, Ho, Wo, Co]``.
    """
    _check("conv", x, w)
    (sh, sw), ((pt, pb), (pl, pr)) = tuple(strides), tuple(tuple(p) for p in padding)
    x, pt, Ho = _fit(x, 1, w.shape[0], sh, pt, pb)
    x, pl, Wo = _fit(x, 2, w.shape[1], sw, pl, pr)
    return _conv(x, w, (sh, sw), (pt, pl), (x.shape[0], Ho, Wo, w.shape[3]))


def conv_transpose(x, w, strides=(2, 2)):
    """``lax.conv_transpose(x, w, strides, "SAME")`` (NHWC / HWIO, the kernel not flipped:
    Flax's ``ConvTranspose``), float32, run by oneDNN.

    ``y[o] = sum_{s i + t' = o + pad} x[i] w[t]`` with ``t' = k - 1 - t``: oneDNN's input
    gradient of a stride-``s`` convolution with the flipped, channel-swapped kernel and
    leading padding ``k - 1 - pad``, ``pad`` being lax's "SAME" padding of the dilated input.

    Args:
      x: ``[N, H, W, C]`` float32.
      w: ``[kh, kw, C, Co]`` float32.
      strides: ``(sh, sw)``.

    Returns:
      ``[N, sh H, sw W, Co]``.
    """
    _check("conv_transpose", x, w)
    (kh, kw, _, _), (sh, sw) = w.shape, tuple(strides)
    pads = tuple(k - 1 - same_transpose_pad(k, s) for k, s in ((kh, sh), (kw, sw)))
    # The convolution it transposes must reach the output's last row: k - s - pad >= 0
    # (pad = k - 1 - same_transpose_pad >= 0 always).
    if any(k - s - p < 0 for p, k, s in zip(pads, (kh, kw), (sh, sw))):
        raise ValueError(f"onednn.conv_transpose: kernel {w.shape[:2]} with strides {strides} is not supported")
    # Flipped here (a copy of whole [C, Co] taps); the channel swap is left to the kernel's
    # reorder in oneDNN (HWOI), which XLA ran as a slow transpose.
    return _conv_t(x, w[::-1, ::-1], (sh, sw), pads, (x.shape[0], sh * x.shape[1], sw * x.shape[2], w.shape[3]))
