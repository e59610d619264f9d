"""Benchmark: building the networks at start-up, eagerly against ``init_model``'s one program.

    python experiments/bench_startup.py
    python experiments/bench_startup.py --depth-width 0.25 --pose-width 0.5 --repeats 2

Every short run (a test, a resumed run, a notebook) builds both networks before its first
step. Built eagerly, each layer's initializer is its own small XLA compilation;
``sdjax.models.init_model`` builds them as one jitted program, compiled on CPU without
XLA's backend optimisations. Each variant runs in a fresh process against a fresh
persistent compilation cache (``cold``: a new machine), then again against that cache
(``warm``: every later run). Variants alternate, so both see the same machine load. Prints
a markdown table (median seconds of ``--repeats``) and whether the parameters agree.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
import jax, numpy as np
from flax import nnx
from sdjax.models import DepthNet, DepthNetConfig, PoseNet, PoseNetConfig, init_model
variant, dw, pw, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
depth, pose = DepthNetConfig(width=dw), PoseNetConfig(width=pw)
t = time.perf_counter()
if variant == "eager":
    rngs = nnx.Rngs(0)
    params = {"depth": nnx.split(DepthNet(depth, rngs=rngs), nnx.Param)[1],
              "pose": nnx.split(PoseNet(pose, rngs=rngs), nnx.Param)[1]}
else:
    _, params = init_model(depth, pose, seed=0)
jax.block_until_ready(params)
seconds = time.perf_counter() - t
np.save(out, np.concatenate([np.ravel(x) for x in jax.tree.leaves(params)]))
print(json.dumps({"seconds": seconds}))
"""


def _run(variant: str, cache: str, args, out: str) -> float:
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    done = subprocess.run([sys.executable, "-c", CHILD, variant, str(args.depth_width), str(args.pose_width), out],
                          env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])["seconds"]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--depth-width", type=float, default=0.125, help="DepthNetConfig.width (default: %(default)s)")
    p.add_argument("--pose-width", type=float, default=0.125, help="PoseNetConfig.width (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=1, help="fresh caches per variant (default: %(default)s)")
    args = p.parse_args(argv)
    import numpy as np

    times = {(v, k): [] for v in ("eager", "init_model") for k in ("cold", "warm")}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for variant in ("eager", "init_model"):
                cache = os.path.join(tmp, f"cache_{variant}_{r}")
                for kind in ("cold", "warm"):
                    times[variant, kind].append(_run(variant, cache, args, os.path.join(tmp, f"{variant}.npy")))
        a, b = (np.load(os.path.join(tmp, f"{v}.npy")) for v in ("eager", "init_model"))
    print(f"networks: depth width {args.depth_width}, pose width {args.pose_width}; {a.size} parameters\n")
    print("| variant | cold cache (s) | warm cache (s) |\n|---|---|---|")
    for variant in ("eager", "init_model"):
        print(f"| {variant} | {statistics.median(times[variant, 'cold']):.1f} | "
              f"{statistics.median(times[variant, 'warm']):.1f} |")
    print(f"\nlargest parameter difference: {np.abs(a - b).max():.2g} (largest magnitude {np.abs(a).max():.2g})")


if __name__ == "__main__":
    main()
