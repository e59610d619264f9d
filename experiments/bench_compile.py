"""The training step's compile time against its run time, per XLA:CPU optimisation level.

    python experiments/bench_compile.py --rounds 2
    python experiments/bench_compile.py --levels default 1 --set depth.width=0.25 --json runs/bench_compile.json

XLA reads its flags once, when the backend starts, so each level (``default``: no flag, or
``--xla_backend_optimization_level=N``, put before the caller's ``XLA_FLAGS``) runs in a
fresh process; the levels take turns for ``--rounds`` rounds (this machine drifts;
alternation spreads the drift over all of them). A process builds the config's model,
traces, lowers and compiles its training step with the persistent compilation cache off,
then times ``--steps`` steps. Prints per level the medians over rounds: trace, lower and
compile seconds, milliseconds per step, and the first step's loss. The default config is
the tests' tiny one (``tests/train/tiny.py``: 48 x 160, batch 2, networks at width 0.125).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TINY = ["batch_size=2", "height=48", "width=160", "depth.width=0.125", "pose.width=0.125", "lr=1e-3",
        "data.train_drives=2", "data.frames_per_drive=8", "runtime.workers=1"]


def measure(config_name: str, sets: list[str], steps: int) -> dict:
    """One process's measurement (the persistent compilation cache off)."""
    import jax
    import jax.numpy as jnp

    from sdjax.config import load_config
    from sdjax.data.pipeline import make_source
    from sdjax.train import create, make_optimizer, make_train_step

    jax.config.update("jax_enable_compilation_cache", False)
    config = load_config(config_name, sets)
    model, state = create(config)
    batch = {k: jnp.asarray(v) for k, v in make_source(config, show_progress=False).batch(0, config.batch_size).items()}
    step = make_train_step(model, config.loss, make_optimizer(config), ss_impl=config.runtime.ss_impl)
    t0 = time.perf_counter()
    traced = step.trace(state, batch)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    state, metrics = compiled(state, batch)
    loss = float(metrics["loss"])
    t = time.perf_counter()
    for _ in range(steps):
        state, metrics = compiled(state, batch)
    jax.block_until_ready(state)
    return {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2,
            "step_ms": 1e3 * (time.perf_counter() - t) / steps, "loss": loss}


def level_flags(level: str) -> str:
    return " ".join(filter(None, ["" if level == "default" else f"--xla_backend_optimization_level={level}",
                                  os.environ.get("XLA_FLAGS", "")]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--levels", nargs="+", default=["default", "1", "0"], choices=["default", "0", "1", "2", "3"])
    p.add_argument("--config", default="synthetic_small", help="a config name or file (default: synthetic_small)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config overrides after the tiny ones (repeatable)")
    p.add_argument("--steps", type=int, default=5, help="timed steps per process (default: 5)")
    p.add_argument("--rounds", type=int, default=2, help="alternated rounds over the levels (default: 2)")
    p.add_argument("--json", help="write every measurement and the medians here")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.steps < 1 or args.rounds < 1:
        p.error(f"--steps and --rounds: expected at least 1, got {args.steps} and {args.rounds}")
    sets = [*TINY, *args.set]
    if args.child:
        print(json.dumps(measure(args.config, sets, args.steps)))
        return
    runs: dict[str, list[dict]] = {level: [] for level in args.levels}
    for r in range(args.rounds):
        for level in args.levels:
            cmd = [sys.executable, __file__, "--child", "--config", args.config, "--steps", str(args.steps),
                   *[a for s in args.set for a in ("--set", s)]]
            env = dict(os.environ, XLA_FLAGS=level_flags(level), JAX_ENABLE_X64="0")
            done = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if done.returncode != 0:
                raise SystemExit(f"bench_compile: level {level} failed:\n{done.stderr[-3000:]}")
            runs[level].append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1}/{args.rounds} level {level}: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in runs[level][-1].items()), flush=True)
    medians = {level: {k: float(np.median([m[k] for m in ms])) for k in ms[0]} for level, ms in runs.items()}
    print(f"\n{'level':>8} {'trace s':>8} {'lower s':>8} {'compile s':>10} {'step ms':>8} {'loss':>10}")
    for level, m in medians.items():
        print(f"{level:>8} {m['trace_s']:8.1f} {m['lower_s']:8.1f} {m['compile_s']:10.1f} {m['step_ms']:8.0f} "
              f"{m['loss']:10.6f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"sets": sets, "runs": runs, "medians": medians}, indent=1))


if __name__ == "__main__":
    main()
