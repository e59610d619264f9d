"""Time the jitted training step of a config (compile separately), on synthetic batches.

    python experiments/bench_step.py --config kitti_eigen --set height=128 --set width=416 --steps 5

Prints the compile time and the median step time. (The full benchmark harness, with
inference latency, FLOP/s and the PyTorch comparison, is a later issue.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import numpy as np

from sdjax.config import load_config
from sdjax.data.pipeline import SyntheticSource
from sdjax.models import count_params
from sdjax.train import create, make_train_step, shard


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default="kitti_eigen")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=5, help="timed steps after the first (default: 5)")
    args = p.parse_args()
    cfg = load_config(args.config, args.set)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, source="synthetic", train_drives=1,
                                                            frames_per_drive=max(3, cfg.batch_size + 2)))
    model, state = create(cfg)
    source = SyntheticSource(seed=0, drives=1, frames=cfg.data.frames_per_drive, height=cfg.height, width=cfg.width,
                             semantic_noise=0.5)
    step = make_train_step(model)
    t0 = time.perf_counter()
    state, m = step(*shard(state, source.batch(0, cfg.batch_size)))
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    times = []
    for k in range(args.steps):
        batch = source.batch(k + 1, cfg.batch_size)
        t0 = time.perf_counter()
        state, m = step(*shard(state, batch))
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    params = {"depth": count_params(model.depth_net(state.params)), "pose": count_params(model.pose_net(state.params))}
    print(json.dumps({"config": args.config, "set": args.set, "height": cfg.height, "width": cfg.width,
                      "batch": cfg.batch_size, "params": params, "device": jax.devices()[0].device_kind,
                      "compile_s": round(compile_s, 1), "step_median_s": round(float(np.median(times)), 3)}))


if __name__ == "__main__":
    main()
