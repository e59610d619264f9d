"""``sdjax export``: a trained run's depth and pose networks as serialized StableHLO or ONNX.

Writes ``<out>/depth.stablehlo``, ``<out>/pose.stablehlo`` (``jax.export``'s serialized
artifacts, weights included, lowered for ``platforms``; loading one needs jax alone:
``jax.export.deserialize(open(path, "rb").read()).call(...)``), or ``<out>/depth.onnx``
and ``<out>/pose.onnx`` (``jax2onnx``, for ONNX runtimes), and ``<out>/export.json``
(what each takes and returns, the checkpoint and step).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import jax

from sdjax.errors import ArgumentError
from sdjax.models.export import (PLATFORMS, export_depth, export_pose, inference_program, onnx_depth, onnx_pose,
                                 portable_impl)
from sdjax.outputs import Outputs
from sdjax.train.checkpoint import load_trained

__all__ = ["FORMATS", "PLATFORMS", "export_model"]

#: What each format writes.
FORMATS = {"stablehlo": ("depth.stablehlo", "pose.stablehlo"), "onnx": ("depth.onnx", "pose.onnx")}


def export_model(checkpoint, out, *, format: str = "stablehlo", height: int | None = None, width: int | None = None,
                 batch: int = 1, platforms: Sequence[str] = ("cpu",), force: bool = False) -> dict:
    """Exports the newest checkpoint under ``checkpoint`` into the folder ``out``; returns
    what ``export.json`` holds. ``height`` and ``width`` default to the run's training
    size (the networks take any size; the exported program takes exactly one).
    ``format`` is ``"stablehlo"`` (``jax.export``, lowered for ``platforms``) or
    ``"onnx"`` (``jax2onnx``, the ``onnx`` extra; ``platforms`` does not apply)."""
    if format not in FORMATS:
        raise ArgumentError(f"{{format}}: expected one of {sorted(FORMATS)}", format=format)
    if not Path(checkpoint).exists():
        raise ArgumentError("{checkpoint}: no such directory", checkpoint=checkpoint)
    conv_impl = portable_impl(platforms) if format == "stablehlo" else "xla"  # checks the platforms first
    outputs = Outputs(out, arg="out", command="export", force=force, inputs=[checkpoint])
    depth_file, pose_file = FORMATS[format]
    outputs.claim([depth_file, pose_file, "export.json"])
    model, params, config, step = load_trained(checkpoint, conv_impl=conv_impl)
    height, width = height or config.height, width or config.width
    size = dict(height=height, width=width, batch=batch)
    if format == "stablehlo":
        depth = export_depth(model, params, **size, platforms=platforms)
        pose = export_pose(model, params, **size, platforms=platforms)
        blobs = (depth.serialize(), pose.serialize())
        signature = {"depth": (depth.in_avals, depth.out_avals), "pose": (pose.in_avals, pose.out_avals)}
        load = "jax.export.deserialize(open(path, 'rb').read()).call(*inputs)"
    else:
        blobs = (onnx_depth(model, params, **size), onnx_pose(model, params, **size))
        signature = {}
        for network in ("depth", "pose"):
            fn, args, _, _ = inference_program(model, params, network, **size)
            signature[network] = (args, (jax.eval_shape(fn, *args),))
        load = "onnxruntime.InferenceSession(path).run(None, {'images': ..., 'semantics': ...})"
    summary = {
        "checkpoint": str(Path(checkpoint).resolve()), "step": int(step), "format": format,
        "platforms": list(platforms) if format == "stablehlo" else None, "jax": jax.__version__,
        "convolutions": conv_impl,
        "depth": {"file": depth_file, "inputs": _avals(signature["depth"][0]), "outputs": _avals(signature["depth"][1]),
                  "what": "images float32 RGB in [0, 1]" + (", semantics int32 Cityscapes trainIds"
                                                              if model.depth_config.semantic_encoder else "")
                          + " -> depth in the network's own scale (median-scale it against ground truth)"},
        "pose": {"file": pose_file, "inputs": _avals(signature["pose"][0]), "outputs": _avals(signature["pose"][1]),
                 "what": "snippets float32 [batch, 3 frames t-1 t t+1, H, W, 3] in [0, 1] -> T_src_tgt (T_0_1, "
                         "T_2_1: target-to-source transforms), the network's own scale"},
        "load": load,
    }
    for name, blob in ((depth_file, blobs[0]), (pose_file, blobs[1])):
        (outputs.folder / name).write_bytes(blob)
        outputs.record(name)
    (outputs.folder / "export.json").write_text(json.dumps(summary, indent=2))
    outputs.record("export.json")
    return summary


def _avals(avals) -> list[dict]:
    return [{"shape": list(a.shape), "dtype": str(a.dtype)} for a in avals]
