"""The objective's landscape on many drives, each judged on its own: is every term lowest
at the true geometry?

    python experiments/landscapes.py --drives 24
    python experiments/landscapes.py --drives 24 --motion kitti --cars --json runs/landscapes.json

For each of ``--drives`` held-out drives (the "val" split: worlds no test or training run
uses), ``--snippets`` snippets of 64 x 208 frames with their true depth (the sky at the
network's 100 m ceiling) and pose, every probe of ``sdjax.losses.landscape`` (depth scaled,
everything far or near, the depth range narrowed or widened, the depth blurred, the poles or
the cars pushed back (on the drives that have them), no motion, velocity errors on each
pose axis) is scored by every
term, averaged over the drive's snippets. Printed: per probe and term, on how many drives
the probe is *not above* the truth (0 everywhere is what a loss needs), then each such
case with its values. ``L_road`` and the smoothness term do not see the pose and are not
judged on it. Streets are static unless ``--cars`` (moving cars break the static-scene
model every term assumes).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sdjax.config import override
from sdjax.data.synthetic.dataset import MOTIONS, SplitSpec, make_split
from sdjax.losses import ObjectiveConfig
from sdjax.losses.landscape import landscape, true_geometry

TERMS = ("img", "ss", "3d", "total")
H, W = 64, 208


def drive_landscape(drive, snippets: int, config: ObjectiveConfig) -> dict[str, dict[str, float]]:
    """``probe -> {term: mean over the drive's snippets}``."""
    picks = np.linspace(0, len(drive) - 1, snippets).round().astype(int)
    values = landscape(**true_geometry([drive[int(j)] for j in picks]), config=config)
    return {n: {t: float(np.mean(v[t])) for t in TERMS} for n, v in values.items()}


def judge(per_drive: list[dict]) -> tuple[dict, list]:
    """``(counts {probe: {term: drives not above the truth}}, cases [(drive, probe, term, value, truth)])``
    over the drives that have the probe (a class probe only where the class is)."""
    names = list(dict.fromkeys(n for values in per_drive for n in values if n != "truth"))
    counts = {n: {t: 0 for t in TERMS} for n in names}
    cases = []
    for d, values in enumerate(per_drive):
        for n in names:
            if n not in values:
                continue
            for t in TERMS:
                if not values[n][t] > values["truth"][t]:
                    counts[n][t] += 1
                    cases.append((d, n, t, values[n][t], values["truth"][t]))
    return counts, cases


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--drives", type=int, default=24, help="held-out drives (default: 24)")
    p.add_argument("--snippets", type=int, default=3, help="snippets per drive (default: 3)")
    p.add_argument("--frames", type=int, default=8, help="frames per drive (default: 8)")
    p.add_argument("--motion", choices=MOTIONS, default="procedural", help="how the drives move (default: procedural)")
    p.add_argument("--cars", action="store_true", help="moving cars in the streets (default: static streets)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="an ObjectiveConfig field, e.g. --set point_error=metric (repeatable)")
    p.add_argument("--json", help="also write every drive's values, the counts and the cases here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.drives < 1 or args.snippets < 1 or args.frames < 3:
        p.error(f"--drives and --snippets: expected at least 1, --frames at least 3; got {args.drives}, "
                f"{args.snippets}, {args.frames}")
    try:
        config = override(ObjectiveConfig(), args.set) if args.set else ObjectiveConfig()
    except ValueError as e:
        p.error(f"argument --set: {e}")
    world = {} if args.cars else {"cars_ahead": 0, "cars_oncoming": 0}
    drives = make_split("val", SplitSpec(args.drives, args.frames, H, W), motion=args.motion, **world)
    t0 = time.perf_counter()
    per_drive = [drive_landscape(d, args.snippets, config)
                 for d in tqdm(drives, desc="drives", disable=args.no_progress)]
    counts, cases = judge(per_drive)
    present = {n: sum(n in values for values in per_drive) for n in counts}
    print(f"{args.drives} drives ({args.motion} motion, {'with' if args.cars else 'no'} moving cars), "
          f"{args.snippets} snippets each, {time.perf_counter() - t0:.0f} s\n")
    print("| probe | " + " | ".join(f"{t}: drives not above the truth" for t in TERMS) + " |")
    print("|---|" + "---|" * len(TERMS))
    for n, c in counts.items():
        print(f"| {n} | " + " | ".join(f"{c[t]}/{present[n]}" for t in TERMS) + " |")
    print(f"\n{len(cases)} cases" + (":" if cases else " (every term above its truth on every drive)"))
    for d, n, t, v, truth in cases:
        print(f"  drive {d} ({drives[d].config.trajectory}): {t} at {n} {v:.5g} <= truth {truth:.5g}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"args": vars(args), "per_drive": per_drive, "counts": counts,
                                               "drives_with": present, "cases": [list(c) for c in cases]}, indent=1))


if __name__ == "__main__":
    main()
