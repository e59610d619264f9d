"""The loss alone: forward and backward of the paper's objective, term by term, and SSIM's
hand-written VJP against autodiff of the same formula.

    python experiments/bench_loss.py                       # 128 x 416, batch 4
    python experiments/bench_loss.py --height 256 --width 832 --json runs/bench_loss.json
    python experiments/bench_loss.py --ss-impl xla         # L_ss's distance without the C++ kernel

The objective (all terms, then each term alone) runs on a batch of synthetic snippets with
fixed depths and poses, jitted and vmapped as in the train step; timed are the forward
pass and the gradient with respect to the depths and poses. SSIM is timed on the maps the
step computes (batch x 4 scales x 2 sources at full resolution): ``_ssim`` with its VJP,
and ``_ssim.fun`` (the same formula, no custom VJP) under autodiff. Medians after
compilation, milliseconds.
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bench_layers import _median_ms  # the same timer (this folder; run as a script)
from sdjax import losses
from sdjax.losses import native
from sdjax.data.pipeline import SyntheticSource
from sdjax.losses import photometric
from sdjax.losses.objective import TERMS, ObjectiveConfig


def objective_rows(height: int, width: int, batch: int, runs: int, ss_impl: str = "auto") -> list[dict]:
    source = SyntheticSource(seed=0, drives=1, frames=batch + 2, height=height, width=width, semantic_noise=0.5,
                             flip=False, jitter=False)
    b = source.batch(0, batch)
    rng = np.random.default_rng(0)
    depths = [jnp.asarray(5 + rng.uniform(size=(batch, 3, height >> s, width >> s)), jnp.float32) for s in range(4)]
    T = jnp.broadcast_to(jnp.eye(4, dtype=jnp.float32), (batch, 2, 4, 4)).at[..., 2, 3].set(0.5)
    rows = []
    for terms in [TERMS] + [(t,) for t in TERMS]:
        objective = functools.partial(losses.objective, config=ObjectiveConfig(terms=terms), ss_impl=ss_impl)

        def loss(depths, T, images, semantics, K, objective=objective):
            keys = jax.random.split(jax.random.key(0), batch)
            total, _, _ = jax.vmap(lambda im, d, T_, s, K, k: objective(im, d, T_, s, K, key=k))(
                images, depths, T, semantics, K, keys)
            return jnp.mean(total)

        # The snippet is an argument, as in the train step: closed over, XLA would fold
        # everything that depends on the labels alone (the smoothed maps) into constants.
        args = (depths, T, jnp.asarray(b["images"]), jnp.asarray(b["semantics"]), jnp.asarray(b["K"]))
        rows.append({"terms": "all" if terms == TERMS else terms[0],
                     "forward_ms": _median_ms(jax.jit(loss), *args, runs=runs),
                     "forward_backward_ms": _median_ms(jax.jit(jax.grad(loss, argnums=(0, 1))), *args, runs=runs)})
    return rows


def ssim_rows(height: int, width: int, batch: int, runs: int) -> list[dict]:
    n = batch * 4 * 2  # snippets x scales x sources, all at full resolution
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.uniform(size=(n, 3, height, width)), jnp.float32)
    y = jnp.asarray(rng.uniform(size=(n, 3, height, width)), jnp.float32)
    rows = []
    for name, fn in (("hand-written VJP", photometric._ssim), ("autodiff", photometric._ssim.fun)):
        total = lambda x, y, fn=fn: jnp.sum(jax.vmap(fn)(x, y))  # noqa: E731
        rows.append({"ssim": name, "maps": n, "forward_ms": _median_ms(jax.jit(total), x, y, runs=runs),
                     "forward_backward_ms": _median_ms(jax.jit(jax.grad(total, argnums=(0, 1))), x, y, runs=runs)})
    return rows


def markdown(runs: list[dict]) -> str:
    """The objective's table, a column per run's ``--json`` file (named by its ``L_ss``
    distance), then the first run's SSIM table (the docs' tables are checked against it)."""
    lines = ["| terms | " + " | ".join(f"`{r['ss_impl']}` `L_ss`: forward / + backward (ms)" for r in runs) + " |",
             "|---" * (len(runs) + 1) + "|"]
    for i, row in enumerate(runs[0]["objective"]):
        cells = (f"{r['objective'][i]['forward_ms']:.0f} / {r['objective'][i]['forward_backward_ms']:.0f}" for r in runs)
        lines.append(f"| {row['terms']} | " + " | ".join(cells) + " |")
    ssim = runs[0]["ssim"]
    lines += ["", f"| SSIM on the step's {ssim[0]['maps']} maps | forward (ms) | forward + backward (ms) |", "|---|---|---|"]
    lines += [f"| {r['ssim']} | {r['forward_ms']:.0f} | {r['forward_backward_ms']:.0f} |" for r in ssim]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--runs", type=int, default=5, help="timed runs per row (default: 5)")
    p.add_argument("--ss-impl", choices=native.IMPLS, default="auto",
                   help="L_ss's smoothed distance: auto (default), native (the C++ kernel) or xla")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    if min(args.height, args.width) < 16 or args.batch < 1 or args.runs < 1:
        p.error(f"need height, width >= 16 and batch, runs >= 1; got {args.height}x{args.width}, "
                f"batch {args.batch}, runs {args.runs}")
    obj = objective_rows(args.height, args.width, args.batch, args.runs, args.ss_impl)
    ssim = ssim_rows(args.height, args.width, args.batch, args.runs)
    print(f"objective at {args.height}x{args.width}, batch {args.batch}, on {jax.devices()[0].device_kind}; "
          f"L_ss distance: {native.status(args.ss_impl)}:\n")
    result = {"args": vars(args), "ss_impl": native.resolve(args.ss_impl), "objective": obj, "ssim": ssim}
    print(markdown([result]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
