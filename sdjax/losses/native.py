r"""``smoothed_label_distance`` as one C++ kernel on the CPU (XLA FFI), with its ``uv`` gradient.

XLA:CPU computes ``L_ss``'s smoothed surrogate
(:func:`sdjax.losses.semantic.smoothed_label_distance`) as four 19-channel gathers of the
box-filtered one-hot source per warp, with the filter fused into each gather: 32 slow
gathers per train step at 128x416, batch 4, and as many again in the backward pass
(docs/measurements.md, "L_ss's distance"). ``label_distance.cc`` (beside this file) computes the
same distance and its derivative in ``uv`` per pixel from the label maps themselves (the
smoothed one-hot of a pixel is its 3x3 neighbourhood's label counts / 9), on XLA's
intra-op threads; the ``custom_vjp`` keeps the derivative as the residual, so the
backward pass is one multiplication.

Differentiable in ``uv`` only: labels are integers, and the distance is float32. The same
values and gradients as the XLA form to float rounding (``tests/losses/test_native.py``).

The kernel is compiled on first use (``sdjax._native``: a C++ compiler and jaxlib's FFI
headers, both in a plain install with ``g++``); without a compiler ``impl="auto"`` runs
the XLA form.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import jax
import jax.numpy as jnp

from sdjax import _native

__all__ = ["IMPLS", "NativeUnavailable", "available", "label_distance", "resolve", "status", "unavailable_reason"]

SOURCE = Path(__file__).with_name("label_distance.cc")
TARGET = "SdjaxLabelDistance"
#: ``RuntimeConfig.ss_impl`` (``sdjax.config``): "auto" (the kernel on a one-device CPU backend where it
#: builds, else XLA), "native" (the kernel, an error where it cannot run), "xla".
IMPLS = ("auto", "native", "xla")


class NativeUnavailable(ValueError):
    """The label-distance kernel cannot be built or loaded here; the message says why (a
    ``ValueError``: the command line reports ``ss_impl="native"`` here as bad input)."""


@functools.cache
def _load() -> ctypes.CDLL | NativeUnavailable:
    """The loaded kernel, or why it could not be had (kept: every trace asks)."""
    build = functools.partial(_native.compile_shared, SOURCE, name="sdjax_label_distance", error=NativeUnavailable)
    return _native.load(build, [TARGET], error=NativeUnavailable)


def unavailable_reason() -> str | None:
    """Why the kernel cannot run here (``None``: it can; built and loaded on first call)."""
    got = _load()
    return str(got) if isinstance(got, NativeUnavailable) else None


def available() -> bool:
    """Whether the kernel runs here (builds and loads it once)."""
    return unavailable_reason() is None


def resolve(impl: str, *, platform: str | None = None) -> str:
    """``"auto"`` -> ``"native"`` on a CPU backend with one device where the kernel loads
    (with several the custom call, which has no partitioning rule, would gather a sharded
    batch onto each device), else ``"xla"``. ``"native"`` raises ``NativeUnavailable``
    saying why where it cannot run. ``platform`` is the one the program is lowered for
    (``"cpu"``, ``"cuda"``, ``"rocm"``, ``"tpu"``; default this process's backend): for
    another platform than this process's, ``"auto"`` is ``"xla"``, whose program runs on
    any backend."""
    if impl not in IMPLS:
        raise ValueError(f"ss_impl: expected one of {IMPLS}, got {impl!r}")
    here = jax.default_backend()
    target = here if platform is None else platform
    if impl == "native":
        if target != "cpu" or here != "cpu":
            raise NativeUnavailable(f'ss_impl="native" runs on the CPU backend only, this program\'s is {target!r}'
                                    + ("" if here == target else f" (this process's: {here!r})"))
        why = unavailable_reason()
        if why is not None:
            raise NativeUnavailable(f'ss_impl="native": {why}')
    if impl == "auto":
        return "native" if target == here == "cpu" and jax.device_count() == 1 and available() else "xla"
    return impl


def status(impl: str = "auto") -> str:
    """One line for run headers: what ``impl`` resolves to, and why where "auto" takes XLA."""
    got = resolve(impl)
    if got == "xla" and impl == "auto" and jax.default_backend() == "cpu":
        why = unavailable_reason() or f"{jax.device_count()} devices (the custom call is not partitioned)"
        return f"xla (the C++ kernel not used: {why})"
    return "native (C++ kernel)" if got == "native" else "xla"


def _call(labels_tgt, labels_src, uv, num_classes):
    out = (jax.ShapeDtypeStruct(labels_tgt.shape, jnp.float32), jax.ShapeDtypeStruct(uv.shape, jnp.float32))
    return jax.ffi.ffi_call(TARGET, out, vmap_method="broadcast_all")(
        labels_tgt.astype(jnp.int32), labels_src.astype(jnp.int32), uv, num_classes=num_classes)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _distance(labels_tgt, labels_src, uv, num_classes):
    return _call(labels_tgt, labels_src, uv, num_classes)[0]


def _distance_fwd(labels_tgt, labels_src, uv, num_classes):
    dist, d_uv = _call(labels_tgt, labels_src, uv, num_classes)
    return dist, (d_uv,)


def _distance_bwd(num_classes, res, g):
    (d_uv,) = res
    return None, None, g[..., None] * d_uv  # the labels are integers: no cotangent


_distance.defvjp(_distance_fwd, _distance_bwd)


def label_distance(labels_tgt: jax.Array, labels_src: jax.Array, uv: jax.Array, *, num_classes: int) -> jax.Array:
    """``0.5 |B(1_{S_t}) - bilinear(B(1_{S_{t'}}))(uv)|^2`` by the C++ kernel.

    Args:
      labels_tgt: ``[h, w]`` integer target labels.
      labels_src: ``[H, W]`` integer source labels.
      uv: ``[h, w, 2]`` float32 source pixel coordinates of each target pixel.
      num_classes: one-hot width (1..256); labels outside ``0..num_classes-1`` count as none.

    Returns:
      ``[h, w]`` float32 distance, differentiable in ``uv``.
    """
    got = _load()
    if isinstance(got, NativeUnavailable):
        raise got
    if uv.dtype != jnp.float32:
        raise ValueError(f"label_distance: uv must be float32, got {uv.dtype}")
    if not 1 <= num_classes <= 256:
        raise ValueError(f"label_distance: num_classes must be in 1..256, got {num_classes}")
    return _distance(labels_tgt, labels_src, uv, num_classes)
