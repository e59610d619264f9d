"""The training step's compile time against its run time, per set of XLA:CPU flags.

    python experiments/bench_compile.py --rounds 2
    python experiments/bench_compile.py --variants default 0-legacy --set depth.width=0.25 --json runs/bench_compile.json
    python experiments/bench_compile.py --variants default "--xla_cpu_enable_fast_math=true"

A variant is a preset (``VARIANTS``: ``default`` is XLA's own settings, ``1`` and ``0`` its
optimisation levels, ``-legacy`` with the elemental IR emitters instead of the fusion
emitters) or a string of XLA flags; it goes before the caller's ``XLA_FLAGS``. XLA reads
its flags once, when the backend starts, so each variant runs in a fresh process; the
variants take turns for ``--rounds`` rounds (this machine drifts; alternation spreads the
drift over all of them). A process builds the config's model, traces, lowers and compiles
its training step with the persistent compilation cache off, then times ``--steps`` steps.
Prints per variant the medians over rounds: trace, lower and compile seconds, milliseconds
per step, and the first step's loss. The default config is the tests' tiny one
(``tests/train/tiny.py``: 48 x 160, batch 2, networks at width 0.125).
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


#: Named flag sets. ``xla_cpu_use_fusion_emitters=false`` has XLA:CPU emit its fused loops
#: with the elemental IR emitter instead of the MLIR fusion emitters.
VARIANTS = {
    "default": "",
    "1": "--xla_backend_optimization_level=1",
    "0": "--xla_backend_optimization_level=0",
    "1-legacy": "--xla_backend_optimization_level=1 --xla_cpu_use_fusion_emitters=false",
    "0-legacy": "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false",
}


def variant_flags(variant: str) -> str:
    """``XLA_FLAGS`` for a variant: its flags, then the caller's."""
    return " ".join(filter(None, [VARIANTS.get(variant, variant), os.environ.get("XLA_FLAGS", "")]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", nargs="+", default=["default", "1", "0-legacy"], metavar="VARIANT",
                   help=f"presets ({', '.join(VARIANTS)}) or strings of XLA flags (default: default 1 0-legacy)")
    p.add_argument("--config", default="synthetic_small", help="a config name or file (default: synthetic_small)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config overrides after the tiny ones (repeatable)")
    p.add_argument("--steps", type=int, default=5, help="timed steps per process (default: 5)")
    p.add_argument("--rounds", type=int, default=2, help="alternated rounds over the variants (default: 2)")
    p.add_argument("--json", help="write every measurement and the medians here")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.steps < 1 or args.rounds < 1:
        p.error(f"--steps and --rounds: expected at least 1, got {args.steps} and {args.rounds}")
    bad = [v for v in args.variants if v not in VARIANTS and not v.startswith("--")]
    if bad:
        p.error(f"--variants {' '.join(bad)}: expected a preset ({', '.join(VARIANTS)}) or XLA flags starting with --")
    sets = [*TINY, *args.set]
    if args.child:  # the parent checked the config
        print(json.dumps(measure(args.config, sets, args.steps)))
        return
    try:
        from sdjax.config import load_config

        load_config(args.config, sets)
    except ValueError as e:
        p.error(f"--config / --set: {e}")
    runs: dict[str, list[dict]] = {variant: [] for variant in args.variants}
    for r in range(args.rounds):
        for variant in args.variants:
            cmd = [sys.executable, __file__, "--child", "--config", args.config, "--steps", str(args.steps),
                   *[a for s in args.set for a in ("--set", s)]]
            env = dict(os.environ, XLA_FLAGS=variant_flags(variant), JAX_ENABLE_X64="0")
            done = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if done.returncode != 0:
                raise SystemExit(f"bench_compile: variant {variant!r} failed:\n{done.stderr[-3000:]}")
            runs[variant].append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1}/{args.rounds} {variant}: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in runs[variant][-1].items()), flush=True)
    medians = {variant: {k: float(np.median([m[k] for m in ms])) for k in ms[0]} for variant, ms in runs.items()}
    width = max(8, *map(len, medians))
    print(f"\n{'variant':>{width}} {'trace s':>8} {'lower s':>8} {'compile s':>10} {'step ms':>8} {'loss':>10}")
    for variant, m in medians.items():
        print(f"{variant:>{width}} {m['trace_s']:8.1f} {m['lower_s']:8.1f} {m['compile_s']:10.1f} "
              f"{m['step_ms']:8.0f} {m['loss']:10.6f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"sets": sets, "flags": {v: variant_flags(v) for v in runs},
                                               "runs": runs, "medians": medians}, indent=1))


if __name__ == "__main__":
    main()
