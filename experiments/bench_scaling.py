"""Scaling of the train step: time against batch size and resolution, compile time against
model size.

    python experiments/bench_scaling.py --json runs/bench_scaling.json
    python experiments/bench_scaling.py --sizes 128x416 256x832 --batches 1 2 4 --widths 0.5 1.0

Each point is one run of ``experiments/bench.py`` (the paper's step, ``kitti_eigen``: dual
encoder, depth on three frames, all losses at four scales) in its own process, so every
point starts from a fresh heap and its peak memory is its own. Three tables:

1. batch sizes at the first size: step time and the cost per snippet relative to the
   first batch size (1.00 = perfectly linear in batch);
2. sizes at the first batch size of ``--resolution-batch``: step time and the cost per
   pixel relative to the first size (1.00 = linear in pixels);
3. model sizes (``depth.width`` and ``pose.width`` scaled together; and the RGB-only
   depth network): parameters, compile time, step time, at the first size, batch 1.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 128x416, got {text!r}") from None
    return h, w


def point(h: int, w: int, batch: int, steps: int, overrides: list[str]) -> dict:
    """One ``bench.py`` run in a subprocess; its JSON row."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.json"
        cmd = [sys.executable, str(HERE / "bench.py"), "--height", str(h), "--width", str(w), "--batch", str(batch),
               "--steps", str(steps), "--infer-runs", "3", "--json", str(out)]
        for o in overrides:
            cmd += ["--set", o]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode:
            raise SystemExit(f"bench_scaling: {' '.join(cmd)} failed:\n{run.stderr[-3000:]}")
        doc = json.loads(out.read_text())
    return {**doc["results"][0], "set": overrides, "device": doc["device"]}


def markdown(result: dict) -> list[str]:
    """The three tables of a ``--json`` file: against batch size, resolution and model size
    (the docs' tables are checked against them)."""
    by_batch, by_size, by_model = result["batch"], result["resolution"], result["model"]
    ref = by_batch[0]["step_median_s"] / by_batch[0]["batch"]
    batch = [f"| batch at {by_batch[0]['height']}x{by_batch[0]['width']} | step (s) | snippets/s | "
             "cost per snippet | peak memory (MB) |", "|---|---|---|---|---|"]
    batch += [f"| {r['batch']} | {r['step_median_s']:.2f} | {r['snippets_per_s']:.2f} | "
              f"{r['step_median_s'] / r['batch'] / ref:.2f} | {r['peak_memory_mb']:.0f} |" for r in by_batch]
    ref = by_size[0]["step_median_s"] / (by_size[0]["height"] * by_size[0]["width"])
    size = [f"| size at batch {by_size[0]['batch']} | pixels | step (s) | cost per pixel | depth inference, 1 image (ms) | "
            "peak memory (MB) |", "|---|---|---|---|---|---|"]
    size += [f"| {r['height']}x{r['width']} | {r['height'] * r['width']} | {r['step_median_s']:.2f} | "
             f"{r['step_median_s'] / (r['height'] * r['width']) / ref:.2f} | {r['infer_median_ms']:.0f} | "
             f"{r['peak_memory_mb']:.0f} |" for r in by_size]
    model = [f"| model at {by_model[0]['height']}x{by_model[0]['width']}, batch 1 | parameters (M) | compile (s) | "
             "step (s) |", "|---|---|---|---|"]
    model += [f"| {', '.join(f'`{o}`' for o in r['set'])} | {r['params'] / 1e6:.2f} | {r['compile_s']:.1f} | "
              f"{r['step_median_s']:.2f} |" for r in by_model]
    return ["\n".join(batch), "\n".join(size), "\n".join(model)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=_size, nargs="+", default=[(64, 208), (128, 416), (256, 832)],
                   help="HEIGHTxWIDTH, smallest first (default: 64x208 128x416 256x832)")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8],
                   help="batch sizes at the second size (the first if only one; default: 1 2 4 8)")
    p.add_argument("--resolution-batch", type=int, default=2, help="batch of the resolution series (default: 2)")
    p.add_argument("--widths", type=float, nargs="+", default=[0.25, 0.5, 1.0],
                   help="network width multipliers for the model-size series (default: 0.25 0.5 1.0)")
    p.add_argument("--steps", type=int, default=2, help="timed steps per point (default: 2)")
    p.add_argument("--json", help="write every point here")
    args = p.parse_args()
    if any(b < 1 for b in args.batches + [args.resolution_batch]) or any(x <= 0 for x in args.widths):
        p.error("batch sizes and widths must be positive")
    base = args.sizes[1] if len(args.sizes) > 1 else args.sizes[0]

    by_batch = [point(*base, b, args.steps, []) for b in args.batches]
    by_size = [point(h, w, args.resolution_batch, args.steps, []) for h, w in args.sizes]
    by_model = [point(*base, 1, args.steps, [f"depth.width={x}", f"pose.width={x}"]) for x in args.widths]
    by_model.append(point(*base, 1, args.steps, ["depth.semantic_encoder=false"]))

    result = {"batch": by_batch, "resolution": by_size, "model": by_model}
    print(f"On {by_batch[0]['device']}.\n")
    for table in markdown(result):
        print(table + "\n")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
