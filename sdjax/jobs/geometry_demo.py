"""The geometry demo: warp the analytic street with its exact depth and pose.

``sdjax geometry-demo`` shows that ``reproject`` and ``bilinear`` reconstruct the target frame from a source frame (the paper's
:math:`\\hat I_{t' \\to t}`) on static pixels, and that they do not on the moving car.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
from matplotlib.figure import Figure

from sdjax import geometry as G
from sdjax import sampling
from sdjax.data.analytic import make_analytic_scene
from sdjax.outputs import Outputs


@jax.jit
def _warp(source, source_labels, depth_tgt, T_src_tgt, K):
    uv, _, valid = G.reproject(depth_tgt, T_src_tgt, K)
    warped, in_bounds = sampling.bilinear(source, uv)
    labels, _ = sampling.nearest(source_labels, uv)
    return warped, labels, valid & in_bounds


#: What the demo writes in its workdir.
FILES = ("geometry_demo.png", "geometry_demo.json")


def run_geometry_demo(workdir: str | Path, *, height: int = 96, width: int = 320, force: bool = False) -> dict:
    """Warps frames t-1 and t+1 into t, writes a figure and a JSON summary to ``workdir``.

    Returns:
      The summary: per source frame, the mean L1 photometric error of the un-warped and
      the warped frame on static valid pixels, on the moving car, and the fraction of
      static pixels whose warped label matches.
    """
    workdir = Path(workdir)
    outputs = Outputs(workdir, arg="workdir", command="geometry-demo", force=force)
    outputs.claim(FILES)
    scene = make_analytic_scene(height=height, width=width)
    target, static = scene.images[1], ~scene.dynamic[1]
    summary, rows = {}, []
    for src, name in ((0, "t-1"), (2, "t+1")):
        warped, labels, valid = (np.asarray(x) for x in _warp(
            scene.images[src], scene.semantics[src], scene.depths[1], scene.T_src_tgt(src), scene.K))
        err_warped = np.abs(warped - target).mean(-1)
        err_plain = np.abs(scene.images[src] - target).mean(-1)
        keep = valid & static
        summary[name] = {
            "l1_unwarped_static": float(err_plain[keep].mean()),
            "l1_warped_static": float(err_warped[keep].mean()),
            "l1_warped_moving_car": float(err_warped[valid & scene.dynamic[1]].mean()),
            "label_agreement_static": float((labels == scene.semantics[1])[keep].mean()),
            "valid_fraction": float(valid.mean()),
        }
        rows.append((name, scene.images[src], warped, err_plain, err_warped))
    _figure(workdir / "geometry_demo.png", target, rows)
    (workdir / "geometry_demo.json").write_text(json.dumps(summary, indent=2))
    outputs.record(*FILES)
    return summary


def _figure(path: Path, target, rows) -> None:
    fig = Figure(figsize=(16, 1.3 * len(rows) + 0.6))
    axes = fig.subplots(len(rows), 4, squeeze=False)
    vmax = max(r[3].max() for r in rows)
    for ax_row, (name, source, warped, err_plain, err_warped) in zip(axes, rows):
        panels = [
            (source, f"source {name}", {}),
            (warped, f"source {name} warped into t", {}),
            (err_plain, f"|I_t - I_{name}| (no warp)", {"cmap": "magma", "vmin": 0, "vmax": vmax}),
            (err_warped, "|I_t - warped| (exact depth+pose)", {"cmap": "magma", "vmin": 0, "vmax": vmax}),
        ]
        for ax, (img, title, kw) in zip(ax_row, panels):
            ax.imshow(np.clip(img, 0, 1) if img.ndim == 3 else img, **kw)
            ax.set_title(title, fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
