"""Semantics on against off at the main job's scale: does the paper's use of the maps help?

    python experiments/semantics.py --workdir runs/semantics --seeds 0 1 2

Each row is the main job (``sdjax demo``: ``synthetic_small``, 1200 steps, the same
held-out drives and baselines) with one change:

- ``all``: the paper's method as the main job runs it (both encoders, every term);
- ``map-free``: ``data.semantics=none``: no semantic encoder, no mismatch mask M, no
  L_ss, no L_road (the maps are not used at all);
- ``RGB-only encoder``: every term, ``depth.semantic_encoder=false`` (the maps reach the
  losses, not the depth network).

Runs seed by seed (every row of seed 0 before seed 1), so that an interrupted invocation
leaves complete pairs; a finished run is read, an interrupted one resumes from its
checkpoint (``experiments/demo_seeds.py``'s ``run_seed``). Writes ``<workdir>/semantics.md``
and ``semantics.json``: per row, mean ± std over seeds of depth (all pixels, moving
objects, the classes in ``CLASSES``) and pose; then per seed the difference of each row
from ``all`` (same seed = same initialisation and data order), its mean and how many seeds
it is better on.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sdjax import hostmem

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_seeds import as_command, run_seed, train_minutes  # noqa: E402

#: Row name -> the overrides of the main job's config.
ROWS = {
    "all": [],
    "map-free": ["data.semantics=none"],
    "RGB-only encoder": ["depth.semantic_encoder=false"],
}
BASE_ROW = "all"
#: The classes with their own abs_rel column (the issue's: thin, far, moving and flat).
CLASSES = ("car", "pole", "traffic sign", "vegetation", "road")
#: Columns: (header, source file, key path, lower is better).
COLUMNS = (
    ("abs_rel", "depth", ("abs_rel",), True),
    ("a1", "depth", ("a1",), False),
    ("moving objects", "depth", ("dynamic", "abs_rel"), True),
    *((c, "depth", ("per_class", c, "abs_rel"), True) for c in CLASSES),
    ("ATE 5-frame (m)", "pose", ("ate_5_mean",), True),
    ("ATE 3-frame (m)", "pose", ("ate_3_mean",), True),
)


def value(results: dict, source: str, path: tuple[str, ...]) -> float:
    """One column's number of one run; NaN where the run has none (a class absent)."""
    r = results[source]
    for key in path:
        if not isinstance(r, dict) or key not in r:
            return float("nan")
        r = r[key]
    return float(r)


def folder(workdir: Path, row: str) -> Path:
    return workdir / row.replace(" ", "_").replace("-", "_")


def table(runs: dict[str, dict[int, dict]], baseline: dict | None = None) -> tuple[str, dict]:
    """``runs[row][seed]`` -> the markdown tables (``render``) and their numbers: per row and
    column the seeds' values, ``baseline``'s row where given (the main job's
    ``baselines.json``), and per row the paired differences from ``BASE_ROW``."""
    numbers = {row: {h: [value(r, s, p) for r in seeds.values()] for h, s, p, _ in COLUMNS} | {"seeds": list(seeds)}
               for row, seeds in runs.items()}
    if baseline is not None:
        numbers["baseline"] = {h: value(baseline, s, p) for h, s, p, _ in COLUMNS}
    base = runs.get(BASE_ROW, {})
    numbers["differences"] = {}
    for row, seeds in runs.items():
        paired = [s for s in seeds if s in base and row != BASE_ROW]
        if paired:
            numbers["differences"][row] = {"seeds": paired} | {
                h: [value(seeds[s], source, path) - value(base[s], source, path) for s in paired]
                for h, source, path, _ in COLUMNS}
    return render(numbers), numbers


def render(numbers: dict) -> str:
    """``semantics.json``'s numbers -> the two markdown tables: mean ± std per row (and the
    baselines' row), then each row's per-seed differences from ``BASE_ROW``."""
    heads = [h for h, *_ in COLUMNS]
    rows = [r for r, v in numbers.items() if isinstance(v, dict) and "seeds" in v]  # the runs' rows, not metadata
    lines = ["| row | seeds | " + " | ".join(heads) + " |", "|---|---|" + "---|" * len(heads)]
    for row in rows:
        cells = []
        for h in heads:
            v = np.array(numbers[row][h], dtype=float)
            if np.isnan(v).all():  # a class none of the runs has pixels of
                cells.append("—")
            else:
                cells.append(f"{np.mean(v):.4f} ± {np.std(v, ddof=1):.4f}" if len(v) > 1 else f"{v[0]:.4f}")
        lines.append(f"| {row} | {len(numbers[row]['seeds'])} | " + " | ".join(cells) + " |")
    if "baseline" in numbers:
        cells = ("—" if np.isnan(v) else f"{v:.4f}" for v in (float(numbers["baseline"][h]) for h in heads))
        lines.append("| constant depth / Mean Odom. | — | " + " | ".join(cells) + " |")
    diff = [f"| row - {BASE_ROW} | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for row, d_row in numbers.get("differences", {}).items():
        cells = []
        for h, _, _, lower in COLUMNS:
            d = np.array(d_row[h], dtype=float)
            if np.isnan(d).all():
                cells.append("—")
                continue
            better = int(np.sum(d < 0 if lower else d > 0))
            cells.append(f"{np.mean(d):+.4f} ({', '.join(f'{x:+.4f}' for x in d)}; {better}/{len(d)} better)")
        diff.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + f"\n\nPer seed, each row minus `{BASE_ROW}` (same seed = same initialisation and data " \
        "order; lower is better but for a1):\n\n" + "\n".join(diff)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--workdir", type=Path, default=Path("runs/semantics"), help="output folder (default: runs/semantics)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default: 0 1 2)")
    ap.add_argument("--rows", nargs="+", choices=list(ROWS), default=list(ROWS), help="rows to run (default: all three)")
    ap.add_argument("--steps", type=int, default=None, help="training steps per run (default: the config's, 1200)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    if argv is None:  # a command, not a test: huge pages for XLA's buffers (sdjax.hostmem), as `sdjax train`
        hostmem.reexec()
    if any(s < 0 for s in args.seeds) or len(set(args.seeds)) != len(args.seeds):
        ap.error(f"--seeds: expected distinct integers >= 0, got {args.seeds}")
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps: expected an integer >= 1, got {args.steps}")
    t0 = time.perf_counter()
    runs: dict[str, dict[int, dict]] = {row: {} for row in args.rows}
    for seed in args.seeds:
        for row in args.rows:
            print(f"semantics: {row}, seed {seed}", flush=True)
            runs[row][seed] = run_seed(folder(args.workdir, row), seed, steps=args.steps, sets=ROWS[row],
                                       show_progress=not args.no_progress)
    wall = time.perf_counter() - t0
    minutes = sum(max(train_minutes(folder(args.workdir, row) / f"seed{seed}" / "metrics.jsonl").values())
                  for row in args.rows for seed in args.seeds)
    first = folder(args.workdir, args.rows[0]) / f"seed{args.seeds[0]}" / "baselines.json"
    md, numbers = table(runs, json.loads(first.read_text()))  # the same for every run (fixed drives)
    steps = args.steps or 1200
    header = (f"The main job (synthetic_small, {steps} steps) per row and seed; depth on its held-out drives (median "
              f"scaling), pose on its held-out drive; {platform.machine()}; training: {len(args.rows) * len(args.seeds)} "
              f"runs, {minutes:.0f} min in all (this invocation {wall / 60:.1f} min: a finished run is read, not "
              "trained again)")
    (args.workdir / "semantics.md").write_text(header + "\n\n" + md + "\n")
    (args.workdir / "semantics.json").write_text(json.dumps({"steps": steps, "wall_s": wall, "train_minutes": minutes,
                                                             **numbers}, indent=2))
    print(header + "\n\n" + md)
    return 0


if __name__ == "__main__":
    raise SystemExit(as_command(main, "semantics"))
