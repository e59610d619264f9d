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

``--pull`` also asks, for each class of ``CLASS_PUSHES``, which way every term moves that
class's depth (``sdjax.losses.landscape.class_pull``) at its true depth, half-way pushed and
fully pushed back: printed per term, the mean over drives of the pull (positive: descent
brings the class nearer) and on how many drives it pulls in. With ``--checkpoint`` (a
training workdir, repeatable) the same at that network's own depth of the drives
(median-scaled to the truth per frame, the true pose, the run's own loss settings): what a
trained network is told about the classes it gets wrong.

    python experiments/landscapes.py --drives 12 --motion kitti --pull --checkpoint runs/demo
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
from sdjax.losses.landscape import CLASS_PUSHES, FAR_M, PULL_TERMS, class_pull, landscape, true_geometry
from sdjax.models.inference import predict_depths
from sdjax.train.checkpoint import load_trained

TERMS = ("img", "ss", "3d", "total")
H, W = 64, 208


def drive_landscape(drive, snippets: int, config: ObjectiveConfig) -> dict[str, dict[str, float]]:
    """``probe -> {term: mean over the drive's snippets}``."""
    picks = np.linspace(0, len(drive) - 1, snippets).round().astype(int)
    values = landscape(**true_geometry([drive[int(j)] for j in picks]), config=config)
    return {n: {t: float(np.mean(v[t])) for t in TERMS} for n, v in values.items()}


def pull_factors(factor: float) -> tuple[float, ...]:
    """The truth, half-way and the class probe's push."""
    return 1.0, round((1.0 + factor) / 2, 3), factor


def drive_pull(drive, snippets: int, config: ObjectiveConfig, *,
               network=None) -> dict[str, dict[str, dict[str, float]]]:
    """``class name -> {factor: {term: mean pull over the drive's snippets}}``, for the classes the drive has.

    ``network``: ``(model, params)``: the pull at its depth (factor 1 only, key ``"1.0"``),
    with ``"ratio"`` the median over the class's pixels of its depth over the truth."""
    picks = np.linspace(0, len(drive) - 1, snippets).round().astype(int)
    geometry = true_geometry([drive[int(j)] for j in picks])
    if network is not None:
        truth = geometry["depths"]
        geometry["depths"] = scaled_depths(*network, geometry)
    out = {}
    for label, name, factor in CLASS_PUSHES:
        mask = geometry["semantics"] == label
        if np.any(mask):
            factors = (1.0,) if network is not None else pull_factors(factor)
            pulls = class_pull(**geometry, label=label, factors=factors, config=config)
            out[name] = {str(f): {t: float(np.mean(v)) for t, v in terms.items()} for f, terms in pulls.items()}
            if network is not None:
                out[name]["ratio"] = float(np.median(geometry["depths"][mask] / truth[mask]))
    return out


def scaled_depths(model, params, geometry) -> np.ndarray:
    """The network's depth of every frame of the snippets, each frame median-scaled to its
    true depth (as the evaluation scales it), in the network's range; ``[N, 3, H, W]``."""
    images, labels, truth = geometry["images"], geometry["semantics"], geometry["depths"]
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    D = predict_depths(model, params, flat(images), flat(labels) if model.depth_config.semantic_encoder else None)
    D = D.reshape(truth.shape)
    ratio = np.median(truth, axis=(-2, -1), keepdims=True) / np.median(D, axis=(-2, -1), keepdims=True)
    return np.clip(D * ratio, 0.1, FAR_M).astype(np.float32)


def print_pull(per_drive: list[dict], networks: dict[str, list[dict]] | None = None) -> None:
    """Per class, factor and term: the mean pull over the drives that have the class, and
    how many pull in; then the same at each network's depth (``networks``: name -> per drive)."""
    print("\n| class x factor | " + " | ".join(f"{t}: mean pull, drives pulling in" for t in PULL_TERMS) + " |")
    print("|---|" + "---|" * len(PULL_TERMS))
    rows = [(f"{name} x{f}", per_drive, name, f) for _, name, factor in CLASS_PUSHES for f in pull_factors(factor)]
    for ck, drives in (networks or {}).items():
        for _, name, _ in CLASS_PUSHES:
            ratios = [d[name]["ratio"] for d in drives if name in d]
            if ratios:
                rows.append((f"{name} at {ck} (x{np.median(ratios):.2f})", drives, name, 1.0))
    for label, drives, name, f in rows:
        have = [d[name] for d in drives if name in d]
        cells = []
        for t in PULL_TERMS:
            v = [d[str(f)][t] for d in have if t in d[str(f)]]
            cells.append(f"{np.mean(v):+.2e}, {sum(x > 0 for x in v)}/{len(v)}" if v else "-")
        print(f"| {label} | " + " | ".join(cells) + " |")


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
    p.add_argument("--pull", action="store_true",
                   help="also which way each term moves the poles' and the cars' depth (slower)")
    p.add_argument("--checkpoint", action="append", default=[], metavar="WORKDIR",
                   help="with --pull, also the pull at this trained network's depth (repeatable)")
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
    if args.checkpoint and not args.pull:
        p.error("argument --checkpoint: needs --pull (the pull at a network's depth)")
    networks = {}
    for ck in args.checkpoint:
        try:
            model, params, run, _ = load_trained(ck)
        except ValueError as e:
            p.error(f"argument --checkpoint: {e}")
        networks[ck] = (model, params, run)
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
    pull, at_networks = None, {}
    if args.pull:
        t0 = time.perf_counter()
        pull = [drive_pull(d, args.snippets, config) for d in tqdm(drives, desc="pull", disable=args.no_progress)]
        for ck, (model, params, run) in networks.items():
            at_networks[ck] = [drive_pull(d, args.snippets, run.loss, network=(model, params))
                               for d in tqdm(drives, desc=ck, disable=args.no_progress)]
        print(f"\nPull on each class's depth, {time.perf_counter() - t0:.0f} s (positive: descent brings it nearer)")
        print_pull(pull, at_networks)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"args": vars(args), "per_drive": per_drive, "counts": counts,
                                               "drives_with": present, "cases": [list(c) for c in cases],
                                               "pull": pull, "pull_at": at_networks}, indent=1))


if __name__ == "__main__":
    main()
