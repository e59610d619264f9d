"""The demo, the project's main job: train on the synthetic world, evaluate on held-out
drives, write a report (``sdjax demo``).

``run_demo(workdir, config)`` trains (resuming if ``workdir`` holds a run), scores depth
against the dense ground truth of held-out drives next to a trivial baseline (a constant
depth map, median-scaled like the model: what a network that learned nothing scores) and
pose next to the "Mean Odom." baseline (every step the drive's own mean ground-truth motion),
and writes ``<workdir>/report.md`` with the tables, a depth figure, a trajectory figure and
the loss curve (the numbers also as ``eval_depth.json``, ``eval_pose.json`` and
``baselines.json``).
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from sdjax.evaluation import depth as D
from sdjax.evaluation import pose as P
from sdjax.jobs.evaluate import (MEAN_ODOM, MEAN_ODOM_PAPER, TRAINING_MEAN, TrainedRun, check_pairs, eval_depth,
                                 eval_pose, mean_odom_baselines, save_json, synthetic_drives, training_trajectories)
from sdjax.outputs import Outputs
from sdjax.train import health, train
from sdjax.train.loop import WORKDIR_FILES, WORKDIR_FOLDERS


def _loss_curve(rows: list[dict], out: Path) -> Path:
    """The training diagnostics of ``metrics.jsonl``'s rows: the weighted loss terms, the
    pose net's translation direction (``pose_axis_angle``, ~0 for a forward-driving camera,
    ~90 in the sideways basin) and the depth-range and auto-mask fractions."""
    steps = np.array([r["step"] for r in rows])
    series = lambda k: np.array([r.get(k, np.nan) for r in rows], float)  # noqa: E731
    fig = Figure(figsize=(13, 3), dpi=110)
    axes = fig.subplots(1, 3)
    ax = axes[0]
    ax.plot(steps, series("loss"), label="total", color="k")
    for term in ("img", "ss", "3d", "road", "smooth"):
        if any(term in r for r in rows):
            ax.plot(steps, series(term), label=f"L_{term}", lw=1)
    ax.set_yscale("log")
    ax.set_title("loss terms (unweighted)")
    ax = axes[1]
    ax.plot(steps, series("pose_axis_angle"), label="|angle to optical axis|")
    ax.plot(steps, series("pose_sideways"), label="sideways angle (signed)")
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_title("predicted translation direction (deg)")
    ax = axes[2]
    for key, label in (("depth_floor", "pixels at depth floor"), ("depth_ceiling", "pixels at depth ceiling"),
                       ("automask", "auto-mask kept")):
        ax.plot(steps, series(key), label=label)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("fractions")
    for ax in axes:
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    return out


def baselines(config, *, depth_drives: int = 2, depth_frames: int = 24, pose_drives: int = 1, pose_frames: int = 150,
              run: TrainedRun | None = None) -> dict:
    """The two trivial baselines of the demo's held-out drives, as ``run_demo`` scores them:
    ``{"depth": constant depth (median-scaled), "pose": the "Mean Odom." baseline,
    "pose_paper": Mean Odom. as the paper takes it}``, each pose per drive under
    ``"sequences"`` (named as ``eval_pose`` names them) and their mean at the top level.
    ``"pose"`` moves every pair by the drive's own mean motion, ``"pose_paper"`` by the mean
    motion of the run's training drives (``training_trajectories``; the paper's "dataset
    mean of car motion", ``sdjax.evaluation.mean_odometry``).

    They depend on the resolution, the label noise and the drive sizes, not on the seed
    (the test drives are fixed). With ``run``, its rendered test drives are used (the
    demo renders them once).
    """
    if run is None:
        frames = [d.frame(i) for d in synthetic_drives(config, drives=depth_drives, frames=depth_frames)
                  for i in range(depth_frames)]
        drives = synthetic_drives(config, drives=pose_drives, frames=pose_frames)
    else:
        frames = [f for _, rendered in run.test_drives(drives=depth_drives, frames=depth_frames) for f in rendered]
        drives = [d for d, _ in run.test_drives(drives=pose_drives, frames=pose_frames)]
    gts = [f["depth"] for f in frames]
    constant = D.evaluate_depth([np.ones_like(g) for g in gts], gts, crop="none",
                                dynamic=[f["dynamic"] for f in frames])
    runs = {f"synthetic_{k + 1}": (drive.world.T_w_c.astype(np.float64), None) for k, drive in enumerate(drives)}
    pose = mean_odom_baselines(runs, (TRAINING_MEAN, training_trajectories(config)))
    return {"depth": constant, "pose": pose[MEAN_ODOM], "pose_paper": pose[MEAN_ODOM_PAPER]}


#: What the main job writes in its workdir besides the training run's files.
REPORT_FILES = ("report.md", "eval_depth.json", "eval_pose.json", "baselines.json")
REPORT_FOLDERS = ("figures",)


def run_demo(workdir, config, *, depth_drives: int = 2, depth_frames: int = 24, pose_drives: int = 1,
             pose_frames: int = 150, pose_pairs: str = "first", show_progress: bool = True,
             force: bool = False) -> Path:
    """Runs the whole job; returns the path of ``report.md``. Before training, the workdir
    is checked for files of the report that sdjax did not write (``sdjax.outputs``; replaced
    only with ``force``). ``pose_pairs``: how the held-out drives' frame pairs are read from
    the pose network's 3-frame stacks (``predict_pair_poses``' ``pairs``)."""
    check_pairs(pose_pairs, arg="pose_pairs")  # before training, not after it
    workdir = Path(workdir)
    outputs = Outputs(workdir, arg="workdir", command="demo", force=force)
    outputs.claim(REPORT_FILES + WORKDIR_FILES, folders=REPORT_FOLDERS + WORKDIR_FOLDERS)
    outputs.record(*REPORT_FILES, *REPORT_FOLDERS)
    t0 = time.perf_counter()
    last = train(config, workdir, show_progress=show_progress, force=force)
    train_s = time.perf_counter() - t0
    figures = workdir / "figures"
    run = TrainedRun.load(workdir)  # one restore, one rendering of the test drives, for every score below
    depth = eval_depth(run, drives=depth_drives, frames=depth_frames, figure=figures / "depth.png",
                       json_path=workdir / "eval_depth.json", show_progress=show_progress)
    pose = eval_pose(run, drives=pose_drives, frames=pose_frames, pairs=pose_pairs, out_dir=figures,
                     json_path=workdir / "eval_pose.json", show_progress=show_progress)
    base = baselines(config, depth_drives=depth_drives, depth_frames=depth_frames, pose_drives=pose_drives,
                     pose_frames=pose_frames, run=run)
    constant = base["depth"]
    save_json(workdir / "baselines.json", base)
    rows = [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    curve = _loss_curve(rows, figures / "loss.png")
    warned = health(rows, after=config.loss.automask_warmup)
    gain = 1 - depth["abs_rel"] / constant["abs_rel"]
    follows = [_follows(d) for d, _ in run.test_drives(drives=pose_drives, frames=pose_frames)]
    (workdir / "report.md").write_text(_render(config, last, train_s, depth, base, pose, gain, depth_drives,
                                               depth_frames, pose_frames, curve, workdir, follows, warned))
    return workdir / "report.md"


def report_tables(depth: dict, pose: dict, base: dict) -> dict[str, str]:
    """The report's markdown tables from the main job's results files (``eval_depth.json``,
    ``eval_pose.json``, ``baselines.json``): ``"depth"``, ``"moving objects"`` and ``"per
    class"`` (where the results have them) and ``"pose"``; the docs' copies are checked
    against these."""
    constant, mean_odom = base["depth"], base["pose"]
    tables = {"depth": D.format_table({"sdjax": depth, "constant depth (baseline)": constant})}
    if "dynamic" in depth:
        tables["moving objects"] = D.format_table({"sdjax": depth["dynamic"],
                                                   "constant depth (baseline)": constant["dynamic"]})
    if depth.get("per_class"):
        tables["per class"] = D.format_table(dict(sorted(depth["per_class"].items(),
                                                         key=lambda kv: -kv[1]["pixels"])[:8]))
    # The paper's form of Mean Odom. where baselines.json has it.
    has_paper = "pose_paper" in base
    if len(pose["sequences"]) == 1:
        paper = {PAPER_MEAN_ODOM: base["pose_paper"]} if has_paper else {}
        tables["pose"] = P.format_table({"sdjax": next(iter(pose["sequences"].values())),
                                         "Mean Odom. (baseline)": mean_odom} | paper)
    else:
        paper = {f"{PAPER_MEAN_ODOM}, mean": base["pose_paper"]} if has_paper else {}
        rows = {}
        for name, seq in pose["sequences"].items():
            rows |= {f"sdjax, {name}": seq, f"Mean Odom., {name}": mean_odom["sequences"][name]}
        tables["pose"] = P.format_table(rows | {"sdjax, mean": pose, "Mean Odom., mean": mean_odom} | paper)
    return tables


#: The report's row of the paper's Mean Odom. (``baselines``' ``"pose_paper"``).
PAPER_MEAN_ODOM = f"{MEAN_ODOM_PAPER} ({TRAINING_MEAN})"


def _follows(drive) -> str:
    """What a held-out drive's camera follows, for the report."""
    trajectory = drive.config.trajectory
    if trajectory.startswith("kitti:"):
        start = drive.config.kitti_start
        return f"KITTI odometry {trajectory.removeprefix('kitti:')}'s frames {start}-{start + drive.length - 1}"
    return f"a {trajectory} path"


def _render(config, last, train_s, depth, base, pose, gain, depth_drives, depth_frames, pose_frames,
            curve, workdir, follows, warned) -> str:
    rel = lambda p: Path(p).resolve().relative_to(workdir.resolve()).as_posix()  # noqa: E731
    if len(follows) == 1:
        drives = f"One held-out drive of {pose_frames} frames"
    else:
        drives = (f"{len(follows)} held-out drives of {pose_frames} frames ("
                  + "; ".join(f"synthetic_{k + 1}: {f}" for k, f in enumerate(follows)) + ")")
    tables = report_tables(depth, pose, base)  # with the paper's Mean Odom. row
    constant = base["depth"]
    lines = [
        "# sdjax: training and evaluation on the synthetic world", "",
        f"Config: {config.height}x{config.width}, batch {config.batch_size}, {config.steps} steps, lr {config.lr}, "
        f"depth-network width {config.depth.width} ({'dual encoder' if config.depth.semantic_encoder else 'RGB only'}), "
        f"loss terms {', '.join(config.loss.terms)}; {config.data.train_drives} training drives x "
        f"{config.data.frames_per_drive} frames, label noise {config.data.semantic_noise}. "
        f"Trained to step {last.get('step', config.steps)} (final loss {last.get('loss', float('nan')):.4f}) in "
        f"{train_s / 60:.1f} min on {platform.machine()} (this invocation; a resumed run counts only its own steps).", "",
        "## Depth", "",
        f"{depth['images']} frames of {depth_drives} held-out drives, dense exact ground truth, per-image median "
        "scaling, depth in (1e-3, 80) m, no crop.", "",
        tables["depth"], "",
        f"The model's abs_rel is **{100 * abs(gain):.0f}% {'lower' if gain > 0 else 'higher (worse)'}** than the "
        f"constant baseline's ({depth['abs_rel']:.3f} vs {constant['abs_rel']:.3f}).", "",
    ]
    if "range" in depth:
        r = depth["range"]
        lines += [f"Depth range (raw predictions on valid pixels): {100 * r['at_floor']:.2f} % at the network's "
                  f"depth floor, {100 * r['at_ceiling']:.2f} % at its ceiling; spread p95/p5 {r['range_p95_p5']:.2f} "
                  f"(ground truth {r['gt_range_p95_p5']:.2f}).", ""]
    if "moving objects" in tables:
        lines += ["On moving-object pixels only:", "", tables["moving objects"], ""]
    if "per class" in tables:
        lines += ["Per class (the 8 largest):", "", tables["per class"], ""]
    lines += [f"![depth]({rel(depth['figure'])})", "",
              "Columns: image, prediction (median-scaled), ground truth, abs-rel error (black 0, yellow >= 0.3).", "",
              "## Pose", "",
              f"{drives}; snippet ATE as SfMLearner (the paper's Table 2), the "
              "chained trajectory after a Sim(3) alignment"
              + ("; each frame pair the mean of the two 3-frame stacks' estimates of it" if pose.get("pairs") == "mean"
                 else "") + ".", "",
              tables["pose"], "",
              *(f"![trajectory]({rel(seq['figure'])})" for seq in pose["sequences"].values()), "",
              "## Training", "", f"![training diagnostics]({rel(curve)})", "",
              "Left: the loss terms; middle: the pose net's translation direction; right: the fraction of pixels "
              "at the depth network's floor and ceiling and the auto-mask's kept fraction (all in `metrics.jsonl` "
              "and TensorBoard).", "",
              *(line for w in warned for line in (f"**Warning** (`sdjax.train.watch`): {w}", "")),
              "Reproduce: `sdjax demo --workdir DIR` (the same config: `sdjax train --config synthetic_small`, then "
              "`sdjax eval depth` and `sdjax eval pose` with `--checkpoint DIR`).", ""]
    return "\n".join(lines)
