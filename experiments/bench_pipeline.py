"""Input-pipeline throughput: snippets/s decoded from PNG files, resized and augmented.

    python experiments/bench_pipeline.py --height 256 --width 832 --workers 1 2 4 --json runs/bench_pipeline.json

Exports a few synthetic drives at KITTI's native size (375 x 1242) in KITTI's raw layout
(once, into ``--data``), then times ``KittiSource.batch`` (3 PNG images and 3 label maps
per snippet, area resize, nearest resize, flip and colour jitter) for each thread count,
and, through the ``Prefetcher``, the rate a training loop sees. Compares with what a
training step consumes (``--step-seconds``: the paper's 0.77 s per batch of 4 on a GTX
1080 Ti and the 0.1 s target on an H100 by default).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from sdjax.data.pipeline import KittiSource, Prefetcher
from sdjax.data.synthetic.export import export


def bench(root: Path, *, height: int, width: int, batch: int, workers: int, batches: int) -> dict:
    src = KittiSource(root, split=root / "splits" / "synthetic", height=height, width=width, workers=workers)
    src.batch(0, batch)  # warm the thread pool and the calibration cache
    t0 = time.perf_counter()
    for step in range(1, batches + 1):
        src.batch(step, batch)
    direct = batches * batch / (time.perf_counter() - t0)
    with Prefetcher(src, range(batches), batch, depth=2) as it:
        t0 = time.perf_counter()
        for _ in it:
            pass
        prefetched = batches * batch / (time.perf_counter() - t0)
    src.close()
    return {"workers": workers, "snippets_per_s": direct, "prefetched_snippets_per_s": prefetched}


def markdown(result: dict) -> str:
    """The table of a ``--json`` file (the docs' table is checked against it)."""
    lines = ["| decoding threads | snippets/s | through the prefetcher |", "|---|---|---|"]
    lines += [f"| {r['workers']} | {r['snippets_per_s']:.1f} | {r['prefetched_snippets_per_s']:.1f} |"
              for r in result["results"]]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default="runs/bench_pipeline_data", help="where the synthetic KITTI export goes (reused)")
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=832)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--batches", type=int, default=10, help="timed batches per setting")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--step-seconds", type=float, nargs="+", default=[0.77, 0.1],
                   help="train-step times to compare with (seconds per batch)")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    root = Path(args.data)
    if not (root / "splits" / "synthetic" / "train_files.txt").is_file():
        export(root, drives=3, frames=14, height=375, width=1242, seed=0, lidar=False, odometry=False)
    rows = [bench(root, height=args.height, width=args.width, batch=args.batch, workers=w, batches=args.batches)
            for w in args.workers]
    best = max(r["prefetched_snippets_per_s"] for r in rows)
    needs = {f"{s:g}": args.batch / s for s in args.step_seconds}
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "source_size": "375x1242 PNG",
           "size": f"{args.height}x{args.width}", "batch": args.batch, "results": rows,
           "step_consumes_snippets_per_s": needs}
    print(f"{out['machine']}; 375x1242 PNG -> {args.height}x{args.width}, batch {args.batch}")
    print(markdown(out))
    for s, need in needs.items():
        print(f"a {s} s step consumes {need:.1f} snippets/s: the pipeline delivers {best / need:.1f}x that")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
