"""Rendering speed of the synthetic world: frames per second after compilation.

    python experiments/bench_render.py --sizes 128x416 256x832 --frames 20 --json runs/bench_render.json

Reports, per image size, the median time of one frame (``render_frame``: primitive culling
on the host, the jitted ray caster, copy back) and frames/s, plus the compile time.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from sdjax.data.synthetic.renderer import kitti_intrinsics, render_frame
from sdjax.data.synthetic.world import WorldConfig, make_world


def bench(height: int, width: int, frames: int, supersample: int) -> dict:
    world = make_world(WorldConfig(length=frames + 1), seed=0)
    K = kitti_intrinsics(height, width)
    t0 = time.perf_counter()
    render_frame(world, 0, K, height, width, supersample=supersample)
    compile_s = time.perf_counter() - t0
    times = []
    for f in range(1, frames + 1):
        t0 = time.perf_counter()
        render_frame(world, f, K, height, width, supersample=supersample)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {"height": height, "width": width, "supersample": supersample, "frames": frames,
            "compile_s": compile_s, "frame_median_s": med, "frames_per_s": 1.0 / med}


def markdown(result: dict) -> str:
    """The table of a ``--json`` file (the docs' table is checked against it)."""
    lines = ["| size | supersample | compile (s) | frame (ms, median) | frames/s |", "|---|---|---|---|---|"]
    lines += [f"| {r['height']}x{r['width']} | {r['supersample']} | {r['compile_s']:.1f} | "
              f"{1000 * r['frame_median_s']:.1f} | {r['frames_per_s']:.1f} |" for r in result["results"]]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", nargs="+", default=["128x416", "256x832"], help="HxW sizes (default: 128x416 256x832)")
    p.add_argument("--frames", type=int, default=20, help="frames timed per size (default: 20)")
    p.add_argument("--supersample", type=int, default=1, help="colour samples per pixel per axis (default: 1)")
    p.add_argument("--json", type=Path, help="also write the results here")
    args = p.parse_args()
    rows = []
    for size in args.sizes:
        h, w = (int(x) for x in size.lower().split("x"))
        rows.append(bench(h, w, args.frames, args.supersample))
    machine = f"{platform.processor() or platform.machine()}, {jax.devices()[0].device_kind}, jax {jax.__version__}"
    print(f"machine: {machine}")
    result = {"machine": machine, "results": rows}
    print(markdown(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
