"""The method on real KITTI video: two real clips, map-free, several seeds.

    .venv/bin/python experiments/real_clips.py --workdir runs/real_clips --seeds 0 1 2 3 4 --publish docs/real_clips

Reads the two real 51-frame clips of ``../shared/data/kitti_real`` (raw drive 0009, city;
odometry sequence 04, a straight road with ground-truth poses). No semantic maps exist for
them, so every run is map-free (``data.semantics=none``). Rows, each trained one per seed:

* **constant depth** (median-scaled) and **Mean Odom.**: the trivial baselines;
* **row prior**: a depth that varies only with the image row, each row the median LiDAR
  depth at that height (``sdjax.jobs.clips.row_prior``), from the clip's own LiDAR (an
  oracle for anything that learned only the road's profile) and from the other clip's
  (that profile carried over): what the cross-clip rows must beat to have learned more;
* **sim-to-real**: ``synthetic_small`` map-free (the main job's budget), never shown a real
  frame; the synthetic camera already has KITTI's normalised intrinsics (fx = 0.58 W,
  fy = 1.92 H, the principal point at the centre), its 1.65 m height and, at 64 x 208,
  KITTI's aspect (3.25 against 1242 / 375 = 3.31);
* **fit to a clip**: self-supervised on that clip's own frames, from scratch and from the
  sim-to-real checkpoint of the same seed (``train(..., init_from=...)``). No label is used
  in training, so scoring the clip it was fitted to is the test-time adaptation protocol;
  scoring the *other* clip is the cross-clip result;
* **fine-tuned from sim-to-real**: the same fit from the sim-to-real checkpoint at a tenth of
  the learning rate (``--finetune-lr``, transfer learning's usual step down): whether a
  gentler fit keeps more of what the synthetic world taught, which a fit at the full rate
  overwrites within 100 steps (the other clip's abs_rel in the learning curves).

Depth: the Eigen protocol (Garg crop, 80 m cap, per-image median scaling) on each clip's
LiDAR frames; pose: 5-/3-frame snippet ATE and trajectory ATE on sequence 04's poses.

Resumable: each run trains in ``WORKDIR/runs/<name>`` (resuming from its checkpoint) and is
scored once into ``WORKDIR/results/<name>.json``; rerunning the command redoes only what is
missing, then writes ``WORKDIR/real_clips.md`` / ``.json`` and the figures in
``WORKDIR/figures``. ``--only`` limits the run kinds, so a table can be built in stages.
A finished run is reused only by an invocation of its own setting (steps, size, ``--set``
overrides, the fine-tune rate); one of another is refused, naming its file.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import cv2
import jax
import numpy as np
from matplotlib.figure import Figure

from sdjax import hostmem
from sdjax.config import load_config
from sdjax.data.io import resize_image
from sdjax.jobs import clips as C
from sdjax.train import load_trained, train

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_seeds import as_command, train_minutes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "kitti_real"
KINDS = ("scratch", "sim", "fromsim", "finetune")
#: The run kinds that start from the same seed's sim-to-real checkpoint.
FROM_SIM = ("fromsim", "finetune")
#: Overrides every run shares: map-free, the main job's network sizes and learning rate.
COMMON = ["data.semantics=none", "depth.width=0.25", "pose.width=0.5", "batch_size=4", "lr=1e-3", "runtime.log_every=10",
          "runtime.image_every=1000000", "runtime.workers=2"]
CURVE_EVERY = 100
#: The widest picture ``--publish`` copies into the repository (a strip is 3 frames at full resolution).
PUBLISH_WIDTH = 1000


def run_names(clips, seeds, kinds) -> list[tuple[str, str, str | None, int]]:
    """``(name, kind, clip or None, seed)`` in the order they run: seed by seed, so a run
    cut short leaves every row with the same seeds; within a seed the fits from scratch,
    then sim-to-real, then the fits from it (at the fits' learning rate, then fine-tuned)."""
    out = []
    for s in seeds:
        if "scratch" in kinds:
            out += [(f"fit_{c}_scratch_s{s}", "scratch", c, s) for c in clips]
        if "sim" in kinds or any(k in kinds for k in FROM_SIM):
            out.append((f"sim_s{s}", "sim", None, s))
        for kind in FROM_SIM:
            if kind in kinds:
                out += [(f"fit_{c}_{kind}_s{s}", kind, c, s) for c in clips]
    return out


def setting(kind, args) -> dict:
    """What a run's result depends on beyond its name (kept in its results file, so that a
    finished run is reused only by an invocation that asks for the same)."""
    out = {"steps": args.sim_steps if kind == "sim" else args.fit_steps, "height": args.height, "width": args.width,
           "set": list(args.set)}
    if kind == "finetune":
        out["lr"] = args.finetune_lr
    return out


def stale(result: dict, kind, args) -> dict | None:
    """The setting ``result`` was made with where it differs from what ``args`` asks
    (``None``: reusable). Results written before settings were kept are judged by step."""
    want = setting(kind, args)
    made = result.get("setting", {"steps": result.get("step")})
    diff = {k: made[k] for k in made if made[k] != want.get(k)}
    return diff or None


def config_for(kind, clip, seed, args, workdir: Path):
    size = [f"height={args.height}", f"width={args.width}", f"seed={seed}"]
    extra = list(args.set)
    if kind == "sim":
        return load_config("synthetic_small", COMMON + size + [f"steps={args.sim_steps}"] + extra)
    c = args.clips[clip]
    split = c.write_split(workdir / "splits" / clip / "train_files.txt")
    base = "kitti_eigen" if c.layout == "raw" else "kitti_odom"
    lr = [f"lr={args.finetune_lr}"] if kind == "finetune" else []
    return load_config(base, COMMON + size + lr + [
        f"data.root={c.root}", f"data.layout={c.layout}", f"data.split={split}", f"steps={args.fit_steps}",
        f"runtime.checkpoint_every={CURVE_EVERY}", f"runtime.keep_checkpoints={args.fit_steps // CURVE_EVERY + 1}",
        *extra])


def score(run_dir: Path, clips: dict, gts: dict, *, curve: bool, figures: Path | None, name: str) -> dict:
    """Every clip's depth (and sequence 04's pose) of the run's last checkpoint and, with
    ``curve``, of each kept checkpoint."""
    model, params, config, last = load_trained(run_dir)
    minutes = train_minutes(run_dir / "metrics.jsonl")
    size = (config.height, config.width)

    def at(p, fig):
        r = {}
        for cname, clip in clips.items():
            r[cname] = C.score_depth(model, p, clip, gts[cname], size=size, figure=fig and figures / f"{name}_{cname}.png")
            if clip.has_poses():
                r[f"{cname}_pose"] = C.score_pose(model, p, clip, size=size,
                                                  figure=fig and figures / f"{name}_trajectory.png")
        return r

    results = {"step": last, "train_minutes": minutes.get(last), "final": at(params, figures is not None)}
    if curve:
        ckpt_steps = sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
        results["curve"] = []
        for k in ckpt_steps:
            p = params if k == last else load_trained(run_dir, step=k)[1]
            r = at(p, False)
            results["curve"].append({"step": k, "minutes": minutes.get(k),
                                     **{c: r[c]["abs_rel"] for c in clips}})
    return results


def _stats(values):
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def table(results: dict, baselines: dict, clips: dict, seeds, *, finetune_lr: float | None = None,
          row_priors: dict | None = None) -> tuple[str, dict]:
    """The markdown table and its numbers: a row per run kind (mean ± std over seeds, how
    many seeds beat the baseline) and the baselines; ``finetune_lr`` labels the fine-tuned
    rows; ``row_priors`` (``{"own": {clip: scores}, "other": {clip: scores}}``, from
    ``row_priors``) adds the row-prior baselines' rows."""
    labels = {"sim": "sim-to-real (synthetic only)"}
    for c in clips:
        labels[f"scratch_{c}"] = f"fit to {c}, from scratch"
        labels[f"fromsim_{c}"] = f"fit to {c}, from sim-to-real"
        rate = f" (lr {finetune_lr:g})" if finetune_lr else ""
        labels[f"finetune_{c}"] = f"fit to {c}, fine-tuned from sim-to-real{rate}"
    cols = [(c, "abs_rel") for c in clips] + [(c, "a1") for c in clips]
    pose_clip = next((c for c, clip in clips.items() if clip.has_poses()), None)
    if pose_clip:
        cols += [(f"{pose_clip}_pose", "ate_5_mean"), (f"{pose_clip}_pose", "ate_3_mean")]
    head = ["row", "seeds"] + [f"{k.replace('_mean', '')} {c.replace('_pose', '')}" for c, k in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = {}
    base_row = ["constant depth / Mean Odom. (baselines)", "-"]
    for c, k in cols:
        base_row.append(f"{baselines[c][k]:.3f}")
    lines.append("| " + " | ".join(base_row) + " |")
    prior_labels = {"own": "row prior, the clip's own LiDAR (an oracle)", "other": "row prior, the other clip's LiDAR"}
    for which, label in prior_labels.items():
        if row_priors and which in row_priors:
            got = row_priors[which]
            lines.append("| " + " | ".join([label, "-"] + [f"{got[c][k]:.3f}" if c in got else "-" for c, k in cols])
                         + " |")
    for key, label in labels.items():
        kind, _, clip = key.partition("_")
        names = [f"sim_s{s}" if kind == "sim" else f"fit_{clip}_{kind}_s{s}" for s in seeds]
        have = [results[n] for n in names if n in results]
        if not have:
            continue
        cells, numbers = [label, str(len(have))], {}
        for c, k in cols:
            vals = [h["final"][c][k] for h in have]
            mean, std = _stats(vals)
            better = sum((v < baselines[c][k]) if k != "a1" else (v > baselines[c][k]) for v in vals)
            tag = ""
            if kind != "sim" and c.replace("_pose", "") == clip:
                tag = " (TTA)"
            elif kind != "sim":
                tag = " (cross)"
            cells.append(f"{mean:.3f} ± {std:.3f}, {better}/{len(vals)}{tag}")
            numbers[f"{c}/{k}"] = {"mean": mean, "std": std, "better": better, "n": len(vals), "values": vals}
        minutes = [h["train_minutes"] for h in have if h.get("train_minutes") is not None]
        numbers["train_minutes_mean"] = float(np.mean(minutes)) if minutes else None
        rows[key] = numbers
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), rows


def row_priors(clips: dict, gts: dict) -> dict:
    """The row-prior baselines of every clip: from its own LiDAR (``"own"``) and from the
    other clips' LiDAR pooled (``"other"``; with one clip, none)."""
    out = {"own": {c: C.row_prior(clip, gts[c], gts[c]) for c, clip in clips.items()}}
    if len(clips) > 1:
        out["other"] = {c: C.row_prior(clip, gts[c], [g for o in clips if o != c for g in gts[o]])
                        for c, clip in clips.items()}
    return out


def curve_figure(path: Path, results: dict, baselines: dict, clips: dict, seeds) -> Path:
    """abs_rel on the fitted clip against training steps, from scratch and from sim-to-real."""
    fig = Figure(figsize=(5 * len(clips), 3.4), dpi=110)
    axes = np.atleast_1d(fig.subplots(1, len(clips)))
    for ax, c in zip(axes, clips):
        for kind, colour, label in (("scratch", "tab:blue", "from scratch"), ("fromsim", "tab:orange", "from sim-to-real"),
                                    ("finetune", "tab:green", "fine-tuned from sim-to-real")):
            for s in seeds:
                r = results.get(f"fit_{c}_{kind}_s{s}")
                if r and r.get("curve"):
                    ax.plot([p["step"] for p in r["curve"]], [p[c] for p in r["curve"]], "-o", ms=3, color=colour,
                            alpha=0.8, label=label if s == seeds[0] else None)
        ax.axhline(baselines[c]["abs_rel"], color="grey", ls="--", label="constant depth")
        ax.set_title(f"fit to {c}: abs_rel on its LiDAR frames")
        ax.set_xlabel("training step")
        ax.set_ylabel("abs_rel")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    return path


def publish(target: Path, workdir: Path, seed: int) -> None:
    """Copies ``real_clips.md``, ``real_clips.json`` and the figures of the runs of ``seed``
    (and of the baselines and the learning curve) into ``target``, each picture at most
    ``PUBLISH_WIDTH`` pixels wide (the full-resolution strips stay in the workdir)."""
    target.mkdir(parents=True, exist_ok=True)
    for name in ("real_clips.md", "real_clips.json"):
        shutil.copy(workdir / name, target / name)
    for fig in sorted((workdir / "figures").glob("*.png")):
        if fig.stem.startswith(("constant_", "learning_curve")) or f"_s{seed}_" in fig.stem:
            image = cv2.imread(str(fig), cv2.IMREAD_COLOR)
            if image is None:
                raise OSError(f"{fig}: not a readable PNG")
            h, w = image.shape[:2]
            if w > PUBLISH_WIDTH:
                image = resize_image(image, round(h * PUBLISH_WIDTH / w), PUBLISH_WIDTH)
            if not cv2.imwrite(str(target / fig.name), image, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
                raise OSError(f"{target / fig.name}: could not write the image")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", default="runs/real_clips", help="output folder (default: %(default)s)")
    p.add_argument("--data", default=str(DEFAULT_DATA), help="the real-KITTI folder (default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default: 0 1 2)")
    p.add_argument("--fit-steps", type=int, default=600, help="steps of each fit to a clip (default: %(default)s)")
    p.add_argument("--sim-steps", type=int, default=1200, help="steps of each sim-to-real run (default: %(default)s)")
    p.add_argument("--height", type=int, default=64, help="training height (default: %(default)s)")
    p.add_argument("--width", type=int, default=208, help="training width (default: %(default)s)")
    p.add_argument("--finetune-lr", type=float, default=1e-4,
                   help="learning rate of the fine-tuned fits (default: %(default)s, a tenth of the fits' 1e-3)")
    p.add_argument("--only", nargs="+", choices=KINDS, default=list(KINDS),
                   help="run kinds to train and score (default: all; the table shows every finished run)")
    p.add_argument("--publish", metavar="DIR", help="also copy the table, the numbers (real_clips.json) and the "
                   "figures of the first seed's runs into DIR (the README's are in docs/real_clips/)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a config override for every run, sim-to-real and fits (repeatable), e.g. --set loss.scales=1")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    if argv is None:  # a command, not a test: huge pages for XLA's buffers (sdjax.hostmem), as `sdjax train`
        hostmem.reexec()
    for name in ("fit_steps", "sim_steps"):
        if getattr(args, name) < CURVE_EVERY:
            p.error(f"argument --{name.replace('_', '-')}: expected at least {CURVE_EVERY}, got {getattr(args, name)}")
    if not 0 < args.finetune_lr < 1:
        p.error(f"argument --finetune-lr: expected a learning rate in (0, 1), got {args.finetune_lr}")
    if len(set(args.seeds)) != len(args.seeds) or min(args.seeds) < 0:
        p.error(f"argument --seeds: expected distinct seeds >= 0, got {args.seeds}")
    if not Path(args.data).is_dir():
        p.error(f"argument --data: {args.data}: no such folder (the real KITTI clips, ../shared/data/kitti_real)")
    try:
        load_config("synthetic_small", COMMON + args.set)
    except ValueError as e:
        p.error(f"argument --set: {e}")
    workdir = Path(args.workdir)
    args.clips = clips = C.real_clips(args.data)
    for name, kind, _, _ in run_names(list(clips), args.seeds, args.only):
        out = workdir / "results" / f"{name}.json"
        made = out.is_file() and stale(json.loads(out.read_text()), kind, args)
        if made:
            p.error(f"--workdir {workdir}: {out.name} is a run of another setting ({made}; this invocation asks "
                    f"{ {k: v for k, v in setting(kind, args).items() if k in made} }): give another --workdir "
                    "(nothing was changed)")
    t0 = time.perf_counter()
    # Every fit runs the same program (only data and seeds differ): compiled once, then cached.
    jax.config.update("jax_compilation_cache_dir", str(workdir / "jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    gts = {c: C.ground_truth(clip, workdir / "gt" / f"{c}.npz") for c, clip in clips.items()}
    figures = workdir / "figures"
    baselines = {c: C.constant_depth(clip, gts[c], figure=figures / f"constant_{c}.png") for c, clip in clips.items()}
    baselines |= {f"{c}_pose": C.mean_odometry(clip) for c, clip in clips.items() if clip.has_poses()}
    priors = row_priors(clips, gts)
    results_dir = workdir / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    for name, kind, clip, seed in run_names(list(clips), args.seeds, args.only):
        out = results_dir / f"{name}.json"
        run_dir = workdir / "runs" / name
        if out.is_file():
            continue
        print(f"== {name}", flush=True)
        config = config_for(kind, clip, seed, args, workdir)
        init_from = workdir / "runs" / f"sim_s{seed}" if kind in FROM_SIM else None
        train(config, run_dir, show_progress=not args.no_progress, init_from=init_from)
        if kind in args.only:
            r = score(run_dir, clips, gts, curve=kind != "sim", figures=figures if seed == args.seeds[0] else None,
                      name=name)
            out.write_text(json.dumps(r | {"setting": setting(kind, args)}, indent=2))
    results = {p.stem: json.loads(p.read_text()) for p in sorted(results_dir.glob("*.json"))}
    text, rows = table(results, baselines, clips, args.seeds, finetune_lr=args.finetune_lr, row_priors=priors)
    curve_figure(figures / "learning_curve.png", results, baselines, clips, args.seeds)
    (workdir / "real_clips.json").write_text(json.dumps({"rows": rows, "baselines": baselines, "row_priors": priors,
                                                         "runs": results}, indent=2))
    minutes = [r["train_minutes"] for r in results.values() if r.get("train_minutes") is not None]
    text += (f"\n\nTraining: {len(minutes)} runs, {sum(minutes):.0f} min in all "
             f"({args.fit_steps} steps a fit, {args.sim_steps} a sim-to-real run, {args.height}x{args.width}).")
    (workdir / "real_clips.md").write_text(text + "\n")
    if args.publish:
        publish(Path(args.publish), workdir, args.seeds[0])
    print(text)
    print(f"\nwall time of this invocation: {(time.perf_counter() - t0) / 60:.1f} min; wrote {workdir}/real_clips.md")
    return 0


if __name__ == "__main__":
    sys.exit(as_command(main, "real_clips"))
