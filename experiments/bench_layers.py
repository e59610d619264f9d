"""Layer-by-layer benchmark of the depth network's convolutions: forward, input gradient,
weight gradient, for each ``conv_impl`` side by side.

    python experiments/bench_layers.py --height 128 --width 416 --batch 12
    python experiments/bench_layers.py --impl fast xla --json runs/bench_layers.json

Every convolution the dual-encoder depth network runs (batch = 3 frames x 4 snippets by
default, as in the training step) is timed on its own, jitted, after compilation: the
forward pass, the vector-Jacobian product with respect to the input (not needed for the
first layer of each encoder, whose input is data: shown, not counted in the totals) and
with respect to the kernel. Prints a markdown table (milliseconds, medians) and the
totals per implementation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
from flax import nnx

from bench import _median_time  # the harness's timer (this folder; run as a script)
from sdjax.models import DepthNet, DepthNetConfig
from sdjax.models import layers as L
from sdjax.models import onednn


def network_layers(height: int, width: int, batch: int) -> list[dict]:
    """The depth network's convolutions in call order: kind, input shape, kernel shape,
    strides, padding, and whether the input gradient is needed."""
    seen: list[dict] = []
    net = DepthNet(DepthNetConfig(), rngs=nnx.Rngs(0))
    first = {id(net.rgb.layers[0]), id(net.sem.layers[0])}
    calls = {L.Conv: L.Conv.__call__, L.ConvTranspose: L.ConvTranspose.__call__}

    def recorder(cls):
        def call(self, x):
            seen.append({"kind": "convT" if cls is L.ConvTranspose else "conv", "x": tuple(x.shape),
                         "w": tuple(self.kernel.shape), "strides": tuple(self.strides),
                         "padding": self.padding, "needs_dx": id(self) not in first})
            return calls[cls](self, x)
        return call

    try:
        for cls in calls:
            cls.__call__ = recorder(cls)
        x = jax.ShapeDtypeStruct((batch, height, width, 3), jnp.float32)
        s = jax.ShapeDtypeStruct((batch, height, width, 19), jnp.float32)
        jax.eval_shape(lambda a, b: net(a, b), x, s)
    finally:
        for cls, fn in calls.items():
            cls.__call__ = fn
    return seen


def _op(layer: dict, impl: str):
    st, pad = layer["strides"], layer["padding"]
    if layer["kind"] == "convT":
        if impl == "xla":
            return lambda x, w: jax.lax.conv_transpose(x, w, st, "SAME", dimension_numbers=L._DN)
        if impl == "onednn":
            return lambda x, w: onednn.conv_transpose(x, w, st)
        return lambda x, w: L.conv_transpose(x, w, st)
    if impl == "xla":
        return lambda x, w: jax.lax.conv_general_dilated(x, w, st, pad, dimension_numbers=L._DN)
    if impl == "onednn":
        return lambda x, w: onednn.conv(x, w, st, pad)
    return lambda x, w: L.conv(x, w, st, pad)


def _median_ms(fn, *args, runs: int) -> float:
    jax.block_until_ready(fn(*args))  # compile and allocate first: not timed
    return 1e3 * _median_time(lambda: fn(*args), runs)


def time_layer(layer: dict, impl: str, runs: int) -> dict:
    f = _op(layer, impl)
    kx, kw = jax.random.split(jax.random.key(0))
    x = jax.random.normal(kx, layer["x"], jnp.float32)
    w = 0.05 * jax.random.normal(kw, layer["w"], jnp.float32)
    dy = jnp.ones(jax.eval_shape(f, x, w).shape, jnp.float32)
    fwd = jax.jit(f)
    dx = jax.jit(lambda x, w, g: jax.vjp(lambda a: f(a, w), x)[1](g)[0])
    dw = jax.jit(lambda x, w, g: jax.vjp(lambda b: f(x, b), w)[1](g)[0])
    return {"fwd_ms": _median_ms(fwd, x, w, runs=runs), "dx_ms": _median_ms(dx, x, w, dy, runs=runs),
            "dw_ms": _median_ms(dw, x, w, dy, runs=runs)}


def _impls(result: dict) -> list[str]:
    return result.get("impls", list(result["totals"]))


def _header(impls: list[str]) -> str:
    return " | ".join(f"{i}: fwd / dx / dw" for i in impls) + " |"


def _totals(result: dict, impls: list[str]) -> str:
    return " | ".join(f"**{t['fwd_ms']:.0f} / {t['dx_ms']:.0f} / {t['dw_ms']:.0f} = {t['total_ms']:.0f}**"
                      for t in (result["totals"][i] for i in impls)) + " |"


def markdown(result: dict) -> str:
    """Every layer's forward / input gradient / weight gradient per implementation, then
    the totals, from a ``--json`` file (the docs' table is checked against it)."""
    impls = _impls(result)
    lines = ["| layer | input | kernel | stride | " + _header(impls), "|---|---|---|---|" + "---|" * len(impls)]
    for n, r in enumerate(result["layers"]):
        cells = " | ".join(f"{r[i]['fwd_ms']:.1f} / {r[i]['dx_ms'] if r['needs_dx'] else float('nan'):.1f} / "
                           f"{r[i]['dw_ms']:.1f}" for i in impls)
        lines.append(f"| {n} {r['kind']} | {'x'.join(map(str, r['x'][1:]))} | {'x'.join(map(str, r['w']))} | "
                     f"{r['strides'][0]} | {cells} |")
    lines.append("| **total** | | | | " + _totals(result, impls))
    return "\n".join(lines)


def totals_markdown(result: dict) -> str:
    """The totals alone, as a table of one row (performance.md's summary of ``markdown``)."""
    impls = _impls(result)
    return "\n".join(["| | " + _header(impls), "|---|" + "---|" * len(impls),
                      f"| **all {len(result['layers'])} convolutions** | " + _totals(result, impls)])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, default=12, help="images per call (default 12: 3 frames x 4 snippets)")
    p.add_argument("--impl", nargs="+", default=["xla", "fast"], choices=[i for i in L.IMPLS if i != "auto"])
    p.add_argument("--runs", type=int, default=3, help="timed runs per measurement (default: 3)")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    layers = network_layers(args.height, args.width, args.batch)
    rows = []
    for layer in layers:
        row = {**layer, **{impl: time_layer(layer, impl, args.runs) for impl in args.impl}}
        rows.append(row)
        cells = " | ".join(f"{row[i]['fwd_ms']:.1f} / {row[i]['dx_ms']:.1f} / {row[i]['dw_ms']:.1f}" for i in args.impl)
        print(f"{layer['kind']} {layer['x']} -> {layer['w']} s{layer['strides'][0]}: {cells}", flush=True)
    print(f"\n{args.batch} x {args.height} x {args.width}, {jax.devices()[0].device_kind}, jax {jax.__version__}; "
          "milliseconds, forward / input gradient / weight gradient\n")
    totals = {}
    for i in args.impl:
        fwd = sum(r[i]["fwd_ms"] for r in rows)
        dx = sum(r[i]["dx_ms"] for r in rows if r["needs_dx"])
        dw = sum(r[i]["dw_ms"] for r in rows)
        totals[i] = {"fwd_ms": fwd, "dx_ms": dx, "dw_ms": dw, "total_ms": fwd + dx + dw}
    result = {"height": args.height, "width": args.width, "batch": args.batch, "impls": args.impl, "layers": rows,
              "totals": totals}
    print(markdown(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
