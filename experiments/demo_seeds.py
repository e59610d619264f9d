"""The main job (``sdjax demo``) over several seeds: how far its numbers move from run to run.

    python experiments/demo_seeds.py --workdir runs/demo_seeds --seeds 0 1 2
    python experiments/demo_seeds.py --workdir runs/kitti_seeds --set data.motion=kitti \
        --set pose.rotation_scale=0.1 --pose-drives 2      # a variant: KITTI's motion

Runs ``sdjax.jobs.run_demo`` once per seed in ``<workdir>/seed<N>`` (the seed sets the
initialisation and the data order; the held-out drives and the baselines are the same for
every seed), reusing a finished run and resuming an interrupted one, then writes
``<workdir>/seeds.md`` and ``seeds.json``: one row per seed, the mean ± std, the two
trivial baselines (Mean Odom. in two forms: each drive's own mean motion, and the paper's,
the training drives' mean), and how many seeds beat each baseline. One run's numbers alone
can mislead: rounding alone (another CPU, another convolution kernel) sends the same seed
along another trajectory, and at this budget the 5-frame ATE moves by a third. Two
held-out pose drives are a small sample of KITTI's 09 and 10: ``--pose-drives 10`` scores
five of each (about 30 s more a seed; a finished folder is scored again, not retrained), and
``--pose-pairs mean`` reads each frame pair as the mean of the pose net's two estimates of
it (``sdjax demo --pose-pairs``; likewise scored again).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sdjax import hostmem, jobs
from sdjax.config import load_config
from sdjax.jobs.demo import PAPER_MEAN_ODOM, baselines
from sdjax.models.inference import PAIRS
from sdjax.train import Interrupted

#: Columns: (header, source file, key path, lower is better).
COLUMNS = (
    ("abs_rel", "depth", ("abs_rel",), True),
    ("a1", "depth", ("a1",), False),
    ("abs_rel, moving objects", "depth", ("dynamic", "abs_rel"), True),
    ("ATE 5-frame (m)", "pose", ("ate_5_mean",), True),
    ("ATE 3-frame (m)", "pose", ("ate_3_mean",), True),
    ("trajectory ATE (m)", "pose", ("ate_rmse",), True),
    ("t_err (%)", "pose", ("t_err",), True),
    ("r_err (deg/100 m)", "pose", ("r_err",), True),
)


def _get(results: dict, path: tuple[str, ...]) -> float:
    for key in path:
        results = results[key]
    return float("nan") if results is None else float(results)  # JSON's null: a metric undefined there (nan)


def _load(files: dict[str, Path], *, step: int, pose_drives: int, pose_pairs: str = "first") -> dict | None:
    """A finished run's results, or None where a file is missing or unreadable, or its pose
    was scored at another step, on another number of drives or with other pairs than asked
    for (a folder reused with ``--steps``, ``--pose-drives`` or ``--pose-pairs`` changed: its
    numbers would not be this table's; a file from before ``pairs`` was recorded used
    ``"first"``)."""
    try:
        results = {k: json.loads(f.read_text()) for k, f in files.items()}
        pose = results["pose"]  # one drive's numbers, or the mean over several (eval_pose's top level)
        if pose["step"] != step or pose["drives"] != pose_drives or pose.get("pairs", "first") != pose_pairs:
            return None
        results["pose"] = next(iter(pose["sequences"].values())) if len(pose["sequences"]) == 1 else pose
        for _, source, path, _ in COLUMNS:  # every column is there
            _get(results[source], path)
        return results
    except (OSError, ValueError, KeyError, TypeError, StopIteration):
        return None


def train_minutes(metrics: Path) -> dict[int, float]:
    """Cumulative training minutes at each logged step (compilation included), from the
    steps-per-second of ``metrics.jsonl``."""
    out, prev, total = {}, 0, 0.0
    for line in metrics.read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            total += (row["step"] - prev) / max(row["steps_per_s"], 1e-9)
            prev = row["step"]
            out[row["step"]] = total / 60
    return out


def run_seed(workdir: Path, seed: int, *, steps: int | None, show_progress: bool, sets: tuple[str, ...] = (),
             pose_drives: int = 1, pose_pairs: str = "first") -> dict:
    """One seed's main job: ``{"depth": ..., "pose": ...}``, read from its folder when it
    finished there with these steps and pose drives; otherwise (no results, a damaged
    results file, or results of another step or drive count) the job runs, which resumes
    from the folder's latest checkpoint (training on to ``steps``, or only scoring again)
    and rewrites the results. ``sets`` are
    config overrides (``KEY=VALUE``) after the seed's, for a variant of the main job;
    ``pose_drives`` and ``pose_pairs`` its held-out pose drives and how their frame pairs
    are read (``sdjax demo --pose-drives``, ``--pose-pairs``)."""
    out = workdir / f"seed{seed}"
    files = {"depth": out / "eval_depth.json", "pose": out / "eval_pose.json"}
    config = load_config("synthetic_small", [f"seed={seed}", *([f"steps={steps}"] if steps else []), *sets])
    results = _load(files, step=config.steps, pose_drives=pose_drives, pose_pairs=pose_pairs)
    if results is None:
        jobs.run_demo(out, config, pose_drives=pose_drives, pose_pairs=pose_pairs, show_progress=show_progress)
        results = _load(files, step=config.steps, pose_drives=pose_drives, pose_pairs=pose_pairs)
        if results is None:
            raise RuntimeError(f"demo_seeds: the main job of seed {seed} left no readable results in {out}")
    return results


def table(rows: dict[int, dict], base: dict) -> tuple[str, dict]:
    """The markdown table and its numbers."""
    values = {name: [_get(r[source], path) for r in rows.values()] for name, source, path, _ in COLUMNS}

    def against(suffix):  # the baseline of each column in base[source + suffix] (nan where absent)
        baseline = {name: _get(base[source + suffix], path) if source + suffix in base else float("nan")
                    for name, source, path, _ in COLUMNS}
        beats = {name: sum((v < baseline[name]) if lower else (v > baseline[name]) for v in values[name])
                 for name, _, _, lower in COLUMNS}
        return baseline, beats

    baseline, beats = against("")
    numbers = {"values": values, "baseline": baseline, "beats": beats, "seeds": list(rows)}
    if "pose_paper" in base:  # the paper's Mean Odom. (the training drives' mean motion); no depth
        numbers["baseline_paper"], numbers["beats_paper"] = against("_paper")
    return render(numbers), numbers


def render(numbers: dict) -> str:
    """``seeds.json``'s numbers as the markdown table (the README's is checked against it).
    A metric undefined on a run (KITTI's t_err and r_err on a drive shorter than 100 m) is
    ``n/a``, and so are its mean and its seed count."""
    names, values, seeds = [name for name, *_ in COLUMNS], numbers["values"], numbers["seeds"]
    finite = {n: bool(np.all(np.isfinite(values[n]))) for n in names}

    def row(label, cells):
        return f"| {label} | " + " | ".join(cells) + " |"

    def cell(v):
        return f"{v:.4g}" if np.isfinite(v) else "n/a"

    def mean(n):
        if not finite[n]:
            return "n/a"
        return f"{np.mean(values[n]):.4g} ± {np.std(values[n], ddof=1) if len(seeds) > 1 else 0:.2g}"

    lines = [row("seed", names), "|" + "---|" * (len(COLUMNS) + 1)]
    lines += [row(seed, (cell(values[n][i]) for n in names)) for i, seed in enumerate(seeds)]
    lines.append(row("mean ± std", (mean(n) for n in names)))
    def count(baseline, beats):
        counted = (finite[n] and np.isfinite(baseline[n]) for n in names)
        return (f"{beats[n]}/{len(seeds)}" if c else "n/a" for n, c in zip(names, counted))

    lines.append(row("baseline (constant depth / Mean Odom.)", (cell(numbers["baseline"][n]) for n in names)))
    lines.append(row("seeds better than the baseline", count(numbers["baseline"], numbers["beats"])))
    if "baseline_paper" in numbers:  # the paper's Mean Odom.: pose columns only
        pose = [source == "pose" for _, source, _, _ in COLUMNS]
        lines.append(row(PAPER_MEAN_ODOM,
                         (cell(numbers["baseline_paper"][n]) if p else "—" for n, p in zip(names, pose))))
        lines.append(row("seeds better than it", (c if p else "—" for c, p in
                                                  zip(count(numbers["baseline_paper"], numbers["beats_paper"]), pose))))
    return "\n".join(lines)


def as_command(main, name: str) -> int:
    """``main()``'s exit status, run as a command: a Ctrl-C or SIGTERM while a run trains
    (``Interrupted``, raised once its checkpoint is saved) ends in one line and the shell's
    code (130, 143) instead of a traceback; the same command then resumes."""
    try:
        return main()
    except Interrupted as e:
        print(f"{name}: {e}; the same command resumes from it", file=sys.stderr)
        return e.exit_code


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=Path("runs/demo_seeds"), help="output folder (default: runs/demo_seeds)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default: 0 1 2)")
    ap.add_argument("--steps", type=int, default=None, help="training steps (default: the config's, 1200)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for a variant of the main job, after the seed's (repeatable)")
    ap.add_argument("--pose-drives", type=int, default=1, help="held-out pose drives (default: 1, as sdjax demo)")
    ap.add_argument("--pose-pairs", choices=PAIRS, default="first",
                    help="how frame pairs are read from the pose net's 3-frame stacks (sdjax demo --pose-pairs; "
                    "default: first)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    if argv is None:  # a command, not a test: huge pages for XLA's buffers (sdjax.hostmem), as `sdjax train`
        hostmem.reexec()
    if any(s < 0 for s in args.seeds) or len(set(args.seeds)) != len(args.seeds):
        ap.error(f"--seeds: expected distinct integers >= 0, got {args.seeds}")
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps: expected an integer >= 1, got {args.steps}")
    if args.pose_drives < 1:
        ap.error(f"--pose-drives: expected an integer >= 1, got {args.pose_drives}")
    try:
        config = load_config("synthetic_small", args.sets)
    except (ValueError, TypeError, KeyError) as e:
        ap.error(f"--set: {e}")
    rows = {s: run_seed(args.workdir, s, steps=args.steps, show_progress=not args.no_progress, sets=tuple(args.sets),
                        pose_drives=args.pose_drives, pose_pairs=args.pose_pairs) for s in args.seeds}
    md, numbers = table(rows, baselines(config, pose_drives=args.pose_drives))
    numbers["pose_pairs"] = args.pose_pairs
    args.workdir.mkdir(parents=True, exist_ok=True)
    (args.workdir / "seeds.md").write_text(md + "\n")
    (args.workdir / "seeds.json").write_text(json.dumps(numbers, indent=2))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(as_command(main, "demo_seeds"))
