"""The trained networks as portable programs: ``jax.export``'s serialized StableHLO.

An exported function carries its weights as constants and runs wherever a jaxlib of a
compatible version does, for each platform it was lowered for (a CPU, a GPU or a TPU this
process does not have), with no sdjax and no model code: ``jax.export.deserialize(blob)
.call(images, semantics)``. sdjax's own CPU kernels (the oneDNN convolutions, the native
``L_ss`` distance) are custom calls that exist only in a process that loaded them, so an
exported program must not contain one: the model is built with ``portable_impl``'s
convolutions, and ``export_depth`` / ``export_pose`` check the lowered module.
"""

from __future__ import annotations

import re
from typing import Sequence

import jax
import jax.numpy as jnp

from sdjax.errors import ArgumentError
from sdjax.models.model import Model, predict_disparities, predict_poses

__all__ = ["PLATFORMS", "custom_call_targets", "export_depth", "export_pose", "inference_program", "onnx_depth",
           "onnx_pose", "portable_impl", "sdjax_targets"]

#: The platforms ``jax.export`` lowers for.
PLATFORMS = ("cpu", "cuda", "rocm", "tpu")
#: sdjax's FFI targets (``sdjax.models.onednn.TARGETS``, ``sdjax.losses.native.TARGET``)
#: all start so: custom calls registered only in a CPU process that built them.
SDJAX_TARGET_PREFIX = "Sdjax"


def portable_impl(platforms: Sequence[str]) -> str:
    """The convolution implementation of a model to export for ``platforms``: ``"fast"``
    (sdjax's XLA:CPU-friendly layers, plain JAX) for the CPU alone, else ``"xla"`` (Flax's
    convolutions, what cuDNN and the TPU compiler run best); never ``"onednn"``."""
    platforms = _check_platforms(platforms)
    return "fast" if platforms == ("cpu",) else "xla"


def custom_call_targets(exported: jax.export.Exported) -> set[str]:
    """The custom-call targets in an exported module (XLA's own and any FFI kernel's)."""
    text = exported.mlir_module()
    return set(re.findall(r"custom_call @([\w.$-]+)", text)) | set(re.findall(r'call_target_name = "([^"]+)"', text))


def sdjax_targets(exported: jax.export.Exported) -> set[str]:
    """The CPU-only sdjax kernels among an exported module's custom calls (should be none)."""
    return {t for t in custom_call_targets(exported) if t.startswith(SDJAX_TARGET_PREFIX)}


def inference_program(model: Model, params, network: str, *, height: int, width: int, batch: int = 1):
    """``(fn, args, input_names, output_names)`` of one network's inference at one size:
    ``"depth"``: ``(images [batch, height, width, 3] float32 in [0, 1], semantics [batch,
    height, width] int32 trainIds) -> depth [batch, height, width]`` (the finest scale, the
    network's own scale; an RGB-only network takes the images alone); ``"pose"``:
    ``(snippets [batch, 3, height, width, 3] float32, frames t-1, t, t+1) -> T_src_tgt
    [batch, 2, 4, 4]`` (``T_0_1``, ``T_2_1``). ``args`` are shapes and dtypes; the
    parameters are closed over (constants of an exported program)."""
    _check_size(height=height, width=width, batch=batch)
    if network == "pose":
        snippets = jax.ShapeDtypeStruct((batch, 3, height, width, 3), jnp.float32)
        return (lambda snippets: predict_poses(model, params, snippets)), (snippets,), ["snippets"], ["T_src_tgt"]
    if network != "depth":
        raise ArgumentError("{network}: expected 'depth' or 'pose'", network=network)
    images = jax.ShapeDtypeStruct((batch, height, width, 3), jnp.float32)
    if model.depth_config.semantic_encoder:
        def depth(images, semantics):
            return 1.0 / predict_disparities(model, params, images, semantics)[0]
        return depth, (images, jax.ShapeDtypeStruct((batch, height, width), jnp.int32)), ["images", "semantics"], ["depth"]

    def depth(images):
        return 1.0 / predict_disparities(model, params, images, None)[0]
    return depth, (images,), ["images"], ["depth"]


def export_depth(model: Model, params, *, height: int, width: int, batch: int = 1,
                 platforms: Sequence[str] = ("cpu",)) -> jax.export.Exported:
    """The depth network (``inference_program``'s ``"depth"``) through ``jax.export``.

    Raises ``ArgumentError`` for a size or platform that cannot be exported and when the
    lowered program calls one of sdjax's CPU-only kernels (build the model with
    ``portable_impl(platforms)``'s convolutions, e.g. ``load_trained(..., conv_impl=...)``).
    """
    return _export(model, params, "depth", platforms, height=height, width=width, batch=batch)


def export_pose(model: Model, params, *, height: int, width: int, batch: int = 1,
                platforms: Sequence[str] = ("cpu",)) -> jax.export.Exported:
    """The pose network (``inference_program``'s ``"pose"``) through ``jax.export``;
    errors as ``export_depth``'s."""
    return _export(model, params, "pose", platforms, height=height, width=width, batch=batch)


def onnx_depth(model: Model, params, *, height: int, width: int, batch: int = 1) -> bytes:
    """``export_depth``'s function as an ONNX model (``jax2onnx``, the ``onnx`` extra), its
    inputs named ``images`` (and ``semantics``), its output ``depth``; the serialized bytes.
    Build the model with ``portable_impl``'s convolutions (``"xla"`` gives ONNX ``Conv``s).
    A layer ONNX cannot express is an ``ArgumentError`` naming it."""
    fn, args, inputs, outputs = inference_program(model, params, "depth", height=height, width=width, batch=batch)
    return to_onnx_bytes(fn, args, name="depth", input_names=inputs, output_names=outputs)


def onnx_pose(model: Model, params, *, height: int, width: int, batch: int = 1) -> bytes:
    """``export_pose``'s function as an ONNX model: input ``snippets``, output ``T_src_tgt``."""
    fn, args, inputs, outputs = inference_program(model, params, "pose", height=height, width=width, batch=batch)
    return to_onnx_bytes(fn, args, name="pose", input_names=inputs, output_names=outputs)


def to_onnx_bytes(fn, args, *, name: str, input_names: Sequence[str], output_names: Sequence[str]) -> bytes:
    """``fn`` at ``args`` (shapes and dtypes) through ``jax2onnx.to_onnx``, serialized; what
    it cannot translate is an ``ArgumentError`` naming the network and the operation."""
    try:
        from jax2onnx import to_onnx
    except ImportError:
        raise ArgumentError("{format}: writing ONNX needs the onnx extra (pip install 'sdjax[onnx]': jax2onnx and "
                            "onnxruntime)", format="onnx") from None
    try:
        proto = to_onnx(fn, list(args), model_name=name, input_names=list(input_names), output_names=list(output_names))
    except NotImplementedError as e:
        raise ArgumentError(f"{{format}}: jax2onnx cannot translate the {name} network: {e}", format="onnx") from None
    return proto.SerializeToString()


def _check_platforms(platforms: Sequence[str]) -> tuple[str, ...]:
    platforms = tuple(platforms)
    bad = [p for p in platforms if p not in PLATFORMS]
    if not platforms or bad or len(set(platforms)) != len(platforms):
        raise ArgumentError(f"{{platforms}}: expected distinct names of {PLATFORMS}, got {list(platforms)}",
                            platforms=list(platforms))
    return platforms


def _check_size(**sizes: int) -> None:
    for name, value in sizes.items():
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ArgumentError(f"{{{name}}}: expected a positive integer, got {value!r}", **{name: value})


def _export(model: Model, params, what: str, platforms: Sequence[str], **size: int) -> jax.export.Exported:
    """``jax.export`` of ``inference_program(what)``; a program calling sdjax's kernels is named."""
    platforms = _check_platforms(platforms)
    fn, args, _, _ = inference_program(model, params, what, **size)
    try:
        exported = jax.export.export(jax.jit(fn), platforms=platforms)(*args)
    except ValueError as e:  # jax.export refuses custom calls without a compatibility guarantee
        found = set(re.findall(rf"custom_call @({SDJAX_TARGET_PREFIX}\w+)", str(e)))
        if not found:
            raise
        exported = None
    else:
        found = sdjax_targets(exported)
    if found:
        raise ArgumentError(f"{{model:name}}: the {what} network calls sdjax's CPU-only kernels {sorted(found)}, which "
                            "an exported program cannot carry; build it with portable_impl(platforms)'s convolutions "
                            "(load_trained(..., conv_impl=portable_impl(platforms)))", model="model")
    return exported
