"""XLA:CPU's library fusions, layer by layer: each route in its own process, alternated.

    python experiments/bench_fusions.py --rounds 2 --json runs/bench_fusions.json
    python experiments/bench_fusions.py --routes default ynn --impl fast --rounds 1

XLA reads its flags once, when the backend starts, so every route (a set of ``XLA_FLAGS``)
runs ``experiments/bench_layers.py`` in a fresh process; the routes take turns for
``--rounds`` rounds (this machine drifts; alternation spreads the drift over all of them)
and each measurement keeps its median over rounds. Routes: ``default`` (no flag), ``xnn``,
``ynn`` and ``onednn`` (``--xla_cpu_experimental_<lib>_fusion_type`` with individual
convolutions and dots), ``xnn_greedy`` (XNNPACK's greedy graph fusion). Prints, per
implementation, the totals of each route and a per-layer table of forward / input
gradient / weight gradient milliseconds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_INDIVIDUAL = "LIBRARY_FUSION_TYPE_INDIVIDUAL_CONVOLUTION,LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"
ROUTES = {
    "default": "",
    "xnn": f"--xla_cpu_experimental_xnn_fusion_type={_INDIVIDUAL}",
    "ynn": f"--xla_cpu_experimental_ynn_fusion_type={_INDIVIDUAL}",
    "onednn": f"--xla_cpu_experimental_onednn_fusion_type={_INDIVIDUAL}",
    "xnn_greedy": "--xla_cpu_experimental_xnn_graph_fusion_mode=XNN_GRAPH_FUSION_MODE_GREEDY",
}
PARTS = ("fwd_ms", "dx_ms", "dw_ms")


def run_route(route: str, args, out: Path) -> dict:
    env = dict(os.environ, XLA_FLAGS=" ".join(filter(None, [os.environ.get("XLA_FLAGS", ""), ROUTES[route]])))
    cmd = [sys.executable, str(Path(__file__).with_name("bench_layers.py")), "--height", str(args.height), "--width",
           str(args.width), "--batch", str(args.batch), "--runs", str(args.runs), "--impl", *args.impl, "--json",
           str(out)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"bench_fusions: route {route} failed:\n{done.stderr[-3000:]}")
    return json.loads(out.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--routes", nargs="+", default=list(ROUTES), choices=list(ROUTES))
    p.add_argument("--impl", nargs="+", default=["xla", "fast"], choices=["xla", "fast"])
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, default=12, help="images per call (default 12: 3 frames x 4 snippets)")
    p.add_argument("--runs", type=int, default=3, help="timed runs per measurement and round (default: 3)")
    p.add_argument("--rounds", type=int, default=2, help="alternated rounds over the routes (default: 2)")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    results: dict[str, list[dict]] = {r: [] for r in args.routes}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for route in args.routes:
                results[route].append(run_route(route, args, Path(tmp) / f"{route}_{k}.json"))
                t = results[route][-1]["totals"]
                print(f"round {k + 1} {route:>10}: " + ", ".join(f"{i} {t[i]['total_ms']:.0f} ms" for i in args.impl),
                      flush=True)
    layers = results[args.routes[0]][0]["layers"]
    median = {r: [{i: {part: float(np.median([rnd["layers"][n][i][part] for rnd in results[r]])) for part in PARTS}
                   for i in args.impl} for n in range(len(layers))] for r in args.routes}
    # A first layer's input gradient is never needed (its input is data): not counted.
    counted = {part: [n for n in range(len(layers)) if part != "dx_ms" or layers[n]["needs_dx"]] for part in PARTS}
    totals = {r: {i: {part: sum(median[r][n][i][part] for n in counted[part]) for part in PARTS} for i in args.impl}
              for r in args.routes}
    print(f"\n{args.batch} x {args.height} x {args.width}; milliseconds, medians over {args.rounds} rounds; "
          "forward / input gradient / weight gradient\n")
    for i in args.impl:
        print(f"**{i} layers, totals**\n")
        print("| route | forward | input gradient | weight gradient | all | vs default |")
        print("|---|---|---|---|---|---|")
        base = sum(totals.get("default", totals[args.routes[0]])[i].values())
        for r in args.routes:
            t = totals[r][i]
            print(f"| {r} | {t['fwd_ms']:.0f} | {t['dx_ms']:.0f} | {t['dw_ms']:.0f} | {sum(t.values()):.0f} | "
                  f"{sum(t.values()) / base:.2f}x |")
        print(f"\n**{i} layers, per layer** (fwd / dx / dw)\n")
        print("| layer | input | kernel | stride | " + " | ".join(args.routes) + " |")
        print("|---|---|---|---|" + "---|" * len(args.routes))
        for n, layer in enumerate(layers):
            cells = " | ".join(f"{median[r][n][i]['fwd_ms']:.1f} / "
                               f"{median[r][n][i]['dx_ms'] if layer['needs_dx'] else float('nan'):.1f} / "
                               f"{median[r][n][i]['dw_ms']:.1f}" for r in args.routes)
            print(f"| {n} {layer['kind']} | {'x'.join(map(str, layer['x'][1:]))} | {'x'.join(map(str, layer['w']))} "
                  f"| {layer['strides'][0]} | {cells} |")
        print()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"routes": {r: ROUTES[r] for r in args.routes}, "rounds": results,
                                               "median": median, "totals": totals}, indent=2, default=str))


if __name__ == "__main__":
    main()
