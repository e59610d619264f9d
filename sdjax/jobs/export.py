"""``sdjax export``: a trained run's depth and pose networks as serialized StableHLO.

Writes ``<out>/depth.stablehlo``, ``<out>/pose.stablehlo`` (``jax.export``'s serialized
artifacts, weights included, lowered for ``platforms``) and ``<out>/export.json`` (what
each takes and returns, the platforms, the checkpoint and step). Loading one needs jax
alone: ``jax.export.deserialize(open(path, "rb").read()).call(...)``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import jax

from sdjax.errors import ArgumentError
from sdjax.models.export import PLATFORMS, export_depth, export_pose, portable_impl
from sdjax.outputs import Outputs
from sdjax.train.checkpoint import load_trained

__all__ = ["FILES", "PLATFORMS", "export_model"]

FILES = ("depth.stablehlo", "pose.stablehlo", "export.json")


def export_model(checkpoint, out, *, height: int | None = None, width: int | None = None, batch: int = 1,
                 platforms: Sequence[str] = ("cpu",), force: bool = False) -> dict:
    """Exports the newest checkpoint under ``checkpoint`` into the folder ``out``; returns
    what ``export.json`` holds. ``height`` and ``width`` default to the run's training
    size (the networks take any size; the exported program takes exactly one)."""
    if not Path(checkpoint).exists():
        raise ArgumentError("{checkpoint}: no such directory", checkpoint=checkpoint)
    conv_impl = portable_impl(platforms)  # checks the platforms before anything loads
    outputs = Outputs(out, arg="out", command="export", force=force, inputs=[checkpoint])
    outputs.claim(FILES)
    model, params, config, step = load_trained(checkpoint, conv_impl=conv_impl)
    height, width = height or config.height, width or config.width
    depth = export_depth(model, params, height=height, width=width, batch=batch, platforms=platforms)
    pose = export_pose(model, params, height=height, width=width, batch=batch, platforms=platforms)
    summary = {
        "checkpoint": str(Path(checkpoint).resolve()), "step": int(step), "platforms": list(depth.platforms),
        "jax": jax.__version__, "convolutions": conv_impl,
        "depth": {"file": "depth.stablehlo", "inputs": _avals(depth.in_avals), "outputs": _avals(depth.out_avals),
                  "what": "images float32 RGB in [0, 1]" + (", semantics int32 Cityscapes trainIds"
                                                              if model.depth_config.semantic_encoder else "")
                          + " -> depth in the network's own scale (median-scale it against ground truth)"},
        "pose": {"file": "pose.stablehlo", "inputs": _avals(pose.in_avals), "outputs": _avals(pose.out_avals),
                 "what": "snippets float32 [batch, 3 frames t-1 t t+1, H, W, 3] in [0, 1] -> T_src_tgt (T_0_1, "
                         "T_2_1: target-to-source transforms), the network's own scale"},
        "load": "jax.export.deserialize(open(path, 'rb').read()).call(*inputs)",
    }
    for name, exported in (("depth.stablehlo", depth), ("pose.stablehlo", pose)):
        (outputs.folder / name).write_bytes(exported.serialize())
        outputs.record(name)
    (outputs.folder / "export.json").write_text(json.dumps(summary, indent=2))
    outputs.record("export.json")
    return summary


def _avals(avals) -> list[dict]:
    return [{"shape": list(a.shape), "dtype": str(a.dtype)} for a in avals]
