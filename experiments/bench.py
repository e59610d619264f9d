"""Benchmark: the jitted train step, depth and pose inference, FLOP/s, memory.

    python experiments/bench.py --height 128 --width 416 --batch 4 --json runs/bench.json
    python experiments/bench.py --height 256 --width 832 --batch 1 2 4 8 --steps 3

For each batch size: the train step of a config (default ``kitti_eigen``: the paper's
model, dual encoder, depth on three frames, all losses at four scales) after compilation
(compile time reported separately), its median, snippets/s, GFLOP/s from XLA's cost
analysis (of the step with XLA's convolutions where oneDNN runs them: XLA cannot see
inside those calls) and the fraction of the device's fp32 peak; depth inference (one image, the
dual-encoder depth network) and pose inference (one 3-frame stack) latency; peak memory
(GPU: the allocator's peak; CPU: the process's maximum resident set). Prints a markdown
table and writes JSON (``step_median_s``, ``infer_median_ms`` and the rest per row).
Runs unchanged on a GPU. The header names the convolutions that ran (``conv_impl``
resolved, and for oneDNN how many of its forward / input-gradient / weight-gradient
kernels the compiled step calls; JSON ``onednn_calls``) and, per step, the time inside
those calls and waiting for their one-call-at-a-time lock (``sdjax.models.onednn.
kernel_clock``), with the share of the step inside them (JSON ``onednn_run_s_per_step``,
``onednn_wait_s_per_step``, ``onednn_share_of_step``): the calls run one at a time, so
the step cannot be shorter than that time.

Host memory: like ``sdjax``'s command line, the benchmark restarts itself once with glibc's
huge-page tunable (``sdjax.hostmem.reexec``: XLA's per-step temporary buffer is then
mapped in 2 MB pages, not 4 kB ones); ``--no-huge-pages`` measures without it. The table
gives the minor page faults per step (``ru_minflt``).

The CPU peak is cores x clock x FP32 FLOPs per cycle (two FMA units: 64 with AVX-512, 32
with AVX2, from ``/proc/cpuinfo``; override with ``--peak-gflops``); it is an upper bound
no convolution code reaches.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import time
from pathlib import Path

import jax
import numpy as np

from sdjax.config import load_config
from sdjax.data.pipeline import SyntheticSource
from sdjax import _xla_cpu, hostmem
from sdjax.losses import native
from sdjax.models import onednn
from sdjax.models.layers import describe_impl, resolve_impl
from sdjax.train import create, make_optimizer, make_train_step, shard


def _cpu_peak_gflops() -> float:
    try:
        info = open("/proc/cpuinfo").read().splitlines()
        mhz = max(float(line.split(":")[1]) for line in info if line.startswith("cpu MHz"))
    except (OSError, ValueError):
        return float("nan")
    flags = next((line.split(":")[1].split() for line in info if line.startswith("flags")), [])
    # Two FMA units of 16 (AVX-512) or 8 (AVX2) float32 lanes, 2 FLOPs each.
    per_cycle = 64 if "avx512f" in flags else 32 if "avx2" in flags else 16
    return (os.cpu_count() or 1) * mhz / 1e3 * per_cycle


def _peak_memory_mb() -> float:
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def _median_time(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def onednn_kernels(hlo: str) -> dict:
    """How many oneDNN calls of each kind a compiled module makes (sdjax.models.onednn's
    FFI targets, by name in its HLO): which kernels really ran."""
    kinds = {"fwd": "forward", "dx": "input gradient", "dw": "weight gradient"}
    found = {kinds[k]: hlo.count(f'custom_call_target="{t}"') for k, t in onednn.TARGETS.items()}
    return {k: n for k, n in found.items() if n}


def bench_config(cfg, batch: int):
    """``cfg`` at ``batch`` on one synthetic drive (no flips or jitter), and that world."""
    cfg = dataclasses.replace(cfg, batch_size=batch, data=dataclasses.replace(
        cfg.data, source="synthetic", train_drives=1, frames_per_drive=batch + 2, flip=False, color_jitter=False))
    source = SyntheticSource(seed=0, drives=1, frames=batch + 2, height=cfg.height, width=cfg.width,
                             semantic_noise=0.5, flip=False, jitter=False)
    return cfg, source


class StepTimer:
    """The train step of ``cfg`` at ``batch`` on the synthetic world, compiled and run once
    (the first run allocates), ready to time: calling it runs one step and returns its
    seconds; ``faults`` holds each timed step's minor page faults and ``kernels`` its
    oneDNN calls' ``KernelClock`` (empty where oneDNN cannot run). Also used by
    ``bench_vs_torch.py``, which alternates it step by step with PyTorch's."""

    def __init__(self, cfg, batch: int):
        self.cfg, self.source = bench_config(cfg, batch)
        self.model, state = create(self.cfg)
        self.state, host = shard(state, self.source.batch(0, batch))
        t0 = time.perf_counter()
        step = make_train_step(self.model, self.cfg.loss, make_optimizer(self.cfg), ss_impl=self.cfg.runtime.ss_impl)
        self.compiled = step.lower(self.state, host).compile()
        self.compile_s = time.perf_counter() - t0
        self.state, m = self.compiled(self.state, host)
        jax.block_until_ready(m)
        self.faults: list[int] = []
        self.kernels: list[onednn.KernelClock] = []

    def __call__(self) -> float:
        _, host = shard(self.state, self.source.batch(0, self.cfg.batch_size))
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        k0 = onednn.kernel_clock()
        t0 = time.perf_counter()
        self.state, m = self.compiled(self.state, host)
        jax.block_until_ready(m)
        dt = time.perf_counter() - t0
        self.faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
        if k0 is not None:
            self.kernels.append(onednn.kernel_clock() - k0)
        return dt


def depth_timer(model, params, source):
    """A callable that runs depth inference of one image of ``source`` (the jitted
    ``Model.jitted_depth``, compiled and run once here) and returns its seconds."""
    images = source.batch(0, 1)
    x, s = images["images"][:, 1], images["semantics"][:, 1]
    jax.block_until_ready(model.jitted_depth(params, x, s))

    def timer() -> float:
        t0 = time.perf_counter()
        jax.block_until_ready(model.jitted_depth(params, x, s))
        return time.perf_counter() - t0
    return timer


def bench(cfg, batch: int, steps: int, infer_runs: int, peak: float) -> dict:
    step = StepTimer(cfg, batch)
    cfg, source, model = step.cfg, step.source, step.model
    onednn_calls = onednn_kernels(step.compiled.as_text())
    cost = step.compiled.cost_analysis()
    times = [step() for _ in range(steps)]
    state = step.state
    step_s = float(np.median(times))
    depth = depth_timer(model, state.params, source)
    infer = float(np.median([depth() for _ in range(infer_runs)]))
    images = source.batch(0, 1)
    jax.block_until_ready(model.jitted_pose(state.params, images["images"]))
    pose = _median_time(lambda: model.jitted_pose(state.params, images["images"]), infer_runs)
    # Each step's own oneDNN time, so that the share is not a ratio of two medians.
    share = [k.run_s / t for k, t in zip(step.kernels, times)] if onednn_calls else []
    onednn_s = {"onednn_run_s_per_step": float(np.median([k.run_s for k in step.kernels])),
                "onednn_wait_s_per_step": float(np.median([k.wait_s for k in step.kernels])),
                "onednn_share_of_step": float(np.median(share))} if share else {}
    params = sum(int(x.size) for x in jax.tree.leaves(state.params))
    peak_mb = _peak_memory_mb()
    if onednn_calls:
        # XLA's cost analysis does not see inside the oneDNN calls: count the same step's
        # FLOPs with XLA's own convolutions (lowered, not compiled; after the memory peak
        # is read, which this second model would raise).
        fast = dataclasses.replace(cfg, runtime=dataclasses.replace(cfg.runtime, conv_impl="fast"))
        model_f, state_f = create(fast)
        step_f = make_train_step(model_f, fast.loss, make_optimizer(fast), ss_impl=fast.runtime.ss_impl)
        cost = step_f.lower(*shard(state_f, source.batch(0, batch))).cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops = float(cost.get("flops", float("nan")))
    return {"height": cfg.height, "width": cfg.width, "batch": batch, "params": params, "compile_s": step.compile_s,
            "step_median_s": step_s, "page_faults_per_step": int(np.median(step.faults)),
            "snippets_per_s": batch / step_s, "gflop_per_step": flops / 1e9, "gflops": flops / 1e9 / step_s,
            "peak_fraction": flops / 1e9 / step_s / peak, "infer_median_ms": infer * 1e3, "pose_median_ms": pose * 1e3,
            "peak_memory_mb": peak_mb, "onednn_calls": onednn_calls, **onednn_s}


def markdown(runs: list[dict]) -> str:
    """The table of one or more runs' ``--json`` files: a row per run and batch size, named
    by the convolutions that ran (the docs' tables are checked against this)."""
    lines = ["| convolutions | batch | compile (s) | step (s) | snippets/s | GFLOP/step | GFLOP/s | of peak | "
             "depth infer (ms) | pose infer (ms) | peak memory (MB) | page faults/step | "
             "oneDNN in step: run / lock wait (s), share |", "|---" * 13 + "|"]
    for run in runs:
        for r in run["results"]:
            kernels = (f"{r['onednn_run_s_per_step']:.2f} / {r['onednn_wait_s_per_step']:.2f}, "
                       f"{100 * r['onednn_share_of_step']:.0f}%" if "onednn_run_s_per_step" in r else "-")
            lines.append(f"| `{run['conv_impl']}` | {r['batch']} | {r['compile_s']:.1f} | {r['step_median_s']:.3f} | "
                         f"{r['snippets_per_s']:.2f} | {r['gflop_per_step']:.0f} | {r['gflops']:.0f} | "
                         f"{100 * r['peak_fraction']:.1f}% | {r['infer_median_ms']:.1f} | {r['pose_median_ms']:.1f} | "
                         f"{r['peak_memory_mb']:.0f} | {r['page_faults_per_step']} | {kernels} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="kitti_eigen", help="config name or file (default: kitti_eigen)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config overrides")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, nargs="+", default=[4])
    p.add_argument("--steps", type=int, default=3, help="timed train steps per batch size (default: 3)")
    p.add_argument("--infer-runs", type=int, default=10, help="timed inference runs (default: 10)")
    p.add_argument("--peak-gflops", type=float, help="the device's fp32 peak (default: estimated on CPU)")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--no-huge-pages", action="store_true",
                   help="do not restart with glibc's huge-page tunable (sdjax.hostmem)")
    args = p.parse_args()
    try:
        cfg = load_config(args.config, [*args.set, f"height={args.height}", f"width={args.width}"])
    except ValueError as e:
        p.error(f"--config / --set: {e}")
    if not args.no_huge_pages:
        hostmem.reexec()
    memory, xla_cpu = hostmem.status(), _xla_cpu.status()
    device = jax.devices()[0]
    peak = args.peak_gflops or (_cpu_peak_gflops() if device.platform == "cpu" else float("nan"))
    rows = [bench(cfg, b, args.steps, args.infer_runs, peak) for b in args.batch]
    where = f"{device.device_kind} ({device.platform}), {platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}"
    impl = resolve_impl(cfg.runtime.conv_impl)
    calls = ", ".join(f"{n} {k}" for k, n in rows[0]["onednn_calls"].items()) or "none"
    print(f"{args.config} at {args.height}x{args.width} on {where}; fp32 peak {peak:.0f} GFLOP/s; "
          f"convolutions: {describe_impl(cfg.runtime.conv_impl)} (conv_impl={cfg.runtime.conv_impl!r}); "
          f"oneDNN kernels in the compiled step: {calls}; L_ss distance: {native.status(cfg.runtime.ss_impl)}; {memory}; "
          f"{xla_cpu}\n")
    result = {"device": where, "config": args.config, "set": args.set, "conv_impl": impl, "host_memory": memory,
              "ss_impl": native.status(cfg.runtime.ss_impl), "xla_cpu": xla_cpu,
              "peak_gflops": peak, "results": rows}
    print(markdown([result]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
