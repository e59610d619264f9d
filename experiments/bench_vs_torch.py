"""The train step and depth inference against the PyTorch reference, alternated step by step.

    python experiments/bench_vs_torch.py --rounds 2                 # 128 x 416, batch 4
    python experiments/bench_vs_torch.py --rounds 2 --huge-pages-for-torch   # both with huge pages

Each round starts two worker processes side by side (their thread pools would fight in one):
this project's train step (``experiments/bench.py``'s ``StepTimer``: the paper's step,
``kitti_eigen``, dual encoder, depth on all three frames, all losses at four scales) and the
same step in PyTorch (``experiments/torch_ref_step.py``, channels-last). Both compile and
warm up, then run their steps one at a time, taking turns (J T, T J, J T, ...): while one
computes the other waits on a pipe, idle. Then the same with depth inference of one image at
the inference size (fresh workers). Taking turns step by step puts each pair of steps in
the same phase of a noisy machine (here the same step took 4.6 s or 8 s an hour apart,
more than any difference measured between the two implementations); the ratio reported is
the median over all pairs of JAX / PyTorch (< 1: JAX faster), beside each side's median
time. ``--json`` writes every time. Needs ``pip install torch==2.13.0``.

The JAX worker runs, like the ``sdjax`` command, with glibc's huge-page tunable
(``sdjax.hostmem``: XLA's per-step buffers are then mapped in 2 MB pages). PyTorch runs as
installed, without it, unless ``--huge-pages-for-torch`` gives it the same environment.

``torch_ref_step.py`` is the project's PyTorch reference of one training step (from
``shared/bench``), copied here unchanged; its worker here builds the step as that script's
``main`` does.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Marks the workers' protocol lines on their stdout (libraries may print there too).
TAG = "@@bench "


# --- the workers (run as `bench_vs_torch.py --worker ...`) -----------------------------

def _jax_timer(kind: str, h: int, w: int, b: int):
    import bench
    from sdjax.config import load_config
    from sdjax.train import create
    cfg = load_config("kitti_eigen", [f"height={h}", f"width={w}"])
    if kind == "step":
        return bench.StepTimer(cfg, b)
    cfg, source = bench.bench_config(cfg, 1)
    model, state = create(cfg)
    return bench.depth_timer(model, state.params, source)


def _torch_timer(kind: str, h: int, w: int, b: int):
    import time
    import torch
    import torch.nn.functional as F
    import torch_ref_step as R
    # As torch_ref_step.main sets up (its defaults: 2 threads, seed 0, no FTZ, channels-last).
    torch.set_flush_denormal(False)
    torch.set_num_threads(2)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    fmt = torch.channels_last
    depth_net, pose_net = R.DispNet(2), R.PoseNet()
    for net in (depth_net, pose_net):
        R.init_weights(net)
        net.to(memory_format=fmt)
    if kind == "infer":
        depth_net.eval()
        x = R.normalise(torch.rand(1, 3, h, w, generator=g)).contiguous(memory_format=fmt)
        sem = F.one_hot(R.blocky_labels(g, 1, h, w)[1][:, 0], R.N_CLS).permute(0, 3, 1, 2).float()
        sem = sem.contiguous(memory_format=fmt)

        def infer() -> float:
            t0 = time.perf_counter()
            with torch.inference_mode():
                depth_net(x, sem)[0].sum().item()
            return time.perf_counter() - t0
        return infer
    batch, intr = R.make_batch(g, b, h, w), R.kitti_intrinsics(h, w)
    opt = torch.optim.Adam(list(depth_net.parameters()) + list(pose_net.parameters()), lr=2e-4, betas=(0.9, 0.99))

    def step() -> float:
        t0 = time.perf_counter()
        terms, _ = R.compute_losses(depth_net, pose_net, batch, intr, 3, fmt)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()
        loss = terms["total"].item()
        dt = time.perf_counter() - t0
        if loss != loss:
            raise FloatingPointError("PyTorch's loss is NaN")
        return dt
    return step


def worker(side: str, kind: str, h: int, w: int, b: int, warmup: int) -> None:
    """Builds the timer, runs ``warmup`` untimed calls, says ``ready``, then answers each
    ``run`` line on stdin with one call's seconds, until ``quit`` or end of input."""
    timer = (_jax_timer if side == "jax" else _torch_timer)(kind, h, w, b)
    for _ in range(warmup):
        timer()
    print(TAG + "ready", flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        print(f"{TAG}{timer():.6f}", flush=True)


# --- the driver ------------------------------------------------------------------------

class Worker:
    """One worker process; its stderr goes to a file, shown if it fails."""

    def __init__(self, side: str, kind: str, h: int, w: int, b: int, warmup: int, env: dict, log: Path):
        self.name, self.log = f"{side} {kind}", log
        self._err = log.open("w")
        self.p = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker", side, kind,
                                   str(h), str(w), str(b), str(warmup)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=self._err, text=True, env=env, cwd=HERE)

    def _answer(self) -> str:
        for line in self.p.stdout:
            if line.startswith(TAG):
                return line[len(TAG):].strip()
        self.p.wait()
        self._err.close()
        raise SystemExit(f"bench_vs_torch: the {self.name} worker exited ({self.p.returncode}):\n"
                         f"{self.log.read_text()[-3000:]}")

    def ready(self) -> None:
        if self._answer() != "ready":
            raise SystemExit(f"bench_vs_torch: the {self.name} worker did not start")

    def run(self) -> float:
        self.p.stdin.write("run\n")
        self.p.stdin.flush()
        return float(self._answer())

    def close(self) -> None:
        self.p.stdin.write("quit\n")
        self.p.stdin.close()
        self.p.wait()
        self._err.close()


def alternate(kind: str, n: int, args, tmp: Path) -> dict:
    """Starts a JAX and a PyTorch worker for ``kind`` ("step" or "infer"), lets both warm up
    at once, then times ``n`` calls each, taking turns. Seconds per side, in order."""
    from sdjax import hostmem
    h, w, b = (args.height, args.width, args.batch) if kind == "step" else (args.infer_height, args.infer_width, 1)
    warmup = 1 if kind == "step" else 3
    torch_env = hostmem.with_huge_pages() if args.huge_pages_for_torch else dict(os.environ)
    workers = {"jax": Worker("jax", kind, h, w, b, warmup, hostmem.with_huge_pages(), tmp / f"jax_{kind}.log"),
               "torch": Worker("torch", kind, h, w, b, warmup, torch_env, tmp / f"torch_{kind}.log")}
    for wk in workers.values():
        wk.ready()
    times = {"jax": [], "torch": []}
    for i in range(n):
        for side in ("jax", "torch") if i % 2 == 0 else ("torch", "jax"):
            times[side].append(workers[side].run())
    for wk in workers.values():
        wk.close()
    return times


def summary(times: dict) -> dict:
    ratios = [j / t for j, t in zip(times["jax"], times["torch"])]
    return {"jax": statistics.median(times["jax"]), "torch": statistics.median(times["torch"]),
            "ratio": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--infer-height", type=int, default=256)
    p.add_argument("--infer-width", type=int, default=832)
    p.add_argument("--rounds", type=int, default=2, help="fresh pairs of workers (default: 2)")
    p.add_argument("--steps", type=int, default=4, help="timed steps per side and round (default: 4)")
    p.add_argument("--infer-runs", type=int, default=10, help="timed inferences per side and round (default: 10)")
    p.add_argument("--json", help="write every time and the summary here")
    p.add_argument("--huge-pages-for-torch", action="store_true",
                   help="run PyTorch with the glibc huge-page tunable sdjax's benchmark sets for itself "
                        "(sdjax.hostmem); default: PyTorch as installed")
    p.add_argument("--worker", nargs=6, metavar=("SIDE", "KIND", "H", "W", "B", "WARMUP"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        side, kind, *sizes = args.worker
        return worker(side, kind, *map(int, sizes))
    for name in ("height", "width", "batch", "infer_height", "infer_width", "rounds", "steps", "infer_runs"):
        if getattr(args, name) < 1:
            p.error(f"argument --{name.replace('_', '-')}: must be at least 1, got {getattr(args, name)}")
    all_times = {"step": {"jax": [], "torch": []}, "infer": {"jax": [], "torch": []}}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for kind, n in (("step", args.steps), ("infer", args.infer_runs)):
                t = alternate(kind, n, args, Path(tmp))
                for side in t:
                    all_times[kind][side] += t[side]
                s = summary(t)
                unit, f = ("s", 1) if kind == "step" else ("ms", 1e3)
                print(f"round {r + 1} {kind}: JAX {s['jax'] * f:.3f} {unit}, PyTorch {s['torch'] * f:.3f} {unit}, "
                      f"ratio {s['ratio']:.2f} ({s['ratio_min']:.2f}-{s['ratio_max']:.2f} over {n} pairs)", flush=True)
    st, inf = summary(all_times["step"]), summary(all_times["infer"])
    print(f"\n| | JAX (sdjax) | PyTorch (channels-last) | ratio, median of pairs (range) |\n|---|---|---|---|\n"
          f"| train step {args.batch}x{args.height}x{args.width} (s) | {st['jax']:.3f} | {st['torch']:.3f} | "
          f"{st['ratio']:.2f} ({st['ratio_min']:.2f}-{st['ratio_max']:.2f}) |\n"
          f"| depth inference 1x{args.infer_height}x{args.infer_width} (ms) | {inf['jax'] * 1e3:.1f} | "
          f"{inf['torch'] * 1e3:.1f} | {inf['ratio']:.2f} ({inf['ratio_min']:.2f}-{inf['ratio_max']:.2f}) |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"times_s": all_times, "step": st, "infer": inf, "args": vars(args)},
                                              indent=2))


if __name__ == "__main__":
    main()
