"""The ``sdjax`` command line. Thin: it parses arguments and calls ``sdjax.jobs`` (and the
data tools); defaults come from the functions it calls, and the library's argument errors
are reported in the flags' names."""

from __future__ import annotations

import argparse
import inspect
import json
import os
import signal
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from sdjax import hostmem
from sdjax.config import available_configs, load_config
from sdjax.data.kitti import (
    KittiRaw, camera_matrix, convert_labels, export_annotated_depths, export_gt_depths, lidar_overlay, read_split,
)
from sdjax.data.synthetic.export import export
from sdjax.errors import ArgumentError
from sdjax.outputs import claim_file
from sdjax.evaluation import depth as D
from sdjax.evaluation import pose as P
from sdjax.jobs import (eval_depth, eval_pose, export_model, run_demo, predict_files, run_geometry_demo, run_training,
                        save_json)
from sdjax.jobs.export import FORMATS as EXPORT_FORMATS
from sdjax.jobs.export import PLATFORMS as EXPORT_PLATFORMS
from sdjax.jobs.evaluate import DATA, PAIRS
from sdjax.train import Interrupted, NonFiniteError
from sdjax.train.distributed import ProcessFailed, launch_local
from sdjax.train.loop import claim_workdir

#: The help of ``eval pose --pairs`` and ``demo --pose-pairs``.
PAIRS_HELP = ("how each frame pair is read from the pose network's 3-frame stacks, each holding two pairs: first "
              "(where it is a stack's first pair; default), second (where it is a stack's second) or mean (the mean "
              "of the two)")

#: Library parameters whose flag is not ``--`` + the name with dashes.
_FLAG_OF = {"json_path": "--json", "out_dir": "--out", "input_dir": "--input", "name_or_file": "--config",
            "inputs": "INPUT", "intrinsics": "--fx --fy --cx --cy"}


def _flag(name: str) -> str:
    return _FLAG_OF.get(name, "--" + name.replace("_", "-"))


def _defaults(fn: Callable) -> dict:
    """The keyword defaults of ``fn``: the CLI shows and uses the library's own."""
    return {n: p.default for n, p in inspect.signature(fn).parameters.items() if p.default is not inspect.Parameter.empty}


def _int_at_least(minimum: int):
    """An argparse type: an integer no smaller than ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    return parse


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {value}")
    return value


_image_size = _int_at_least(8)
_count = _int_at_least(1)


def _progress(p: argparse.ArgumentParser, what: str = "no progress bar") -> None:
    p.add_argument("--no-progress", action="store_true", help=what)


#: The output rule (``sdjax.outputs``), in every writing command's help.
OUTPUT_RULE = ("Output files: a command writes only files it owns. Each folder it writes into keeps a manifest "
               "(.sdjax-outputs.json) of what sdjax wrote there; a file it would replace that sdjax did not write is "
               "refused before anything is computed (--force replaces it), and it never writes into an input folder "
               "or over an input file.")


def _force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="replace output files that sdjax did not write (never an input): see 'Output files' below")
    p.epilog = OUTPUT_RULE


def _config_args(p: argparse.ArgumentParser, *, required: bool, default: str | None = None) -> None:
    p.add_argument("--config", required=required, default=default,
                   help=f"a config name ({', '.join(available_configs())}: sdjax/configs/) or a path to a .py file"
                   + (f" (default: {default})" if default else ""))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set steps=100 --set depth.width=0.5 (repeatable)")


def _given(args: argparse.Namespace, flag: str) -> bool:
    """Whether ``flag`` was on the command line (not just its default)."""
    return any(a == flag or a.startswith(flag + "=") for a in args.argv)


def _refuse_unused(args: argparse.Namespace, flags, why: str) -> None:
    """Every flag acts or is refused: ``flags`` have no effect here (``why``)."""
    for flag in flags:
        if _given(args, flag):
            raise ArgumentError(f"argument {flag}: has no effect {why}; drop it")


#: ``eval``'s flags that a source does not read: (command, source) -> (flags, why).
_UNUSED = {
    ("depth", "given"): (["--data", "--root", "--split", "--drives", "--frames"],
                         "with --pred-disps (the disparities given are scored)"),
    ("depth", "synthetic"): (["--root", "--split", "--gt"], "with --data synthetic (its own drives and depth)"),
    ("depth", "kitti"): (["--drives", "--frames"], "with --data kitti (the split's frames)"),
    ("pose", "given"): (["--data", "--root", "--sequences", "--drives", "--frames", "--pairs"],
                        "with --pred (the trajectory given is scored)"),
    ("pose", "synthetic"): (["--root", "--sequences", "--gt"], "with --data synthetic (its own drives and poses)"),
    ("pose", "kitti"): (["--drives", "--frames", "--gt"], "with --data kitti (the sequences' own poses)"),
}


def _check_eval_flags(args: argparse.Namespace) -> None:
    given = args.pred_disps if args.eval_command == "depth" else args.pred
    _refuse_unused(args, *_UNUSED[args.eval_command, "given" if given else args.data])


# --- commands -------------------------------------------------------------------------

def _demo(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.set)
    report = run_demo(args.workdir, config, depth_drives=args.depth_drives, depth_frames=args.depth_frames,
                      pose_drives=args.pose_drives, pose_frames=args.pose_frames, pose_pairs=args.pose_pairs,
                      show_progress=not args.no_progress, force=args.force)
    print(f"\nreport: {report}")
    return 0


def _geometry_demo(args: argparse.Namespace) -> int:
    summary = run_geometry_demo(args.workdir, height=args.height, width=args.width, force=args.force)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.workdir}/geometry_demo.png and {args.workdir}/geometry_demo.json")
    return 0


def _synth_export(args: argparse.Namespace) -> int:
    if args.frames < 3:
        raise SystemExit(f"sdjax synth export: argument --frames: a drive needs at least 3 frames, got {args.frames}")
    summary = export(args.out, drives=args.drives, frames=args.frames, height=args.height, width=args.width,
                     seed=args.seed, lidar=not args.no_lidar, odometry=not args.no_odometry,
                     semantic_noise=args.semantic_noise, trajectory=args.trajectory, force=args.force)
    print(f"wrote {len(summary['raw'])} drives under {args.out} (raw layout"
          f"{', odometry layout' if summary['odometry'] else ''}); split files:")
    for name, path in summary["splits"].items():
        print(f"  {name}: {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.set)
    if args.local_processes is not None:
        cluster = [f for f, v in (("--distributed", args.distributed), ("--coordinator", args.coordinator),
                                  ("--num-processes", args.num_processes), ("--process-id", args.process_id)) if v]
        if cluster:
            raise SystemExit(f"sdjax train: argument --local-processes: chooses the cluster itself; drop {cluster[0]}")
        argv = ["train", "--config", args.config, "--workdir", args.workdir, "--join-timeout", str(args.join_timeout),
                "--heartbeat-timeout", str(args.heartbeat_timeout),
                *[a for kv in args.set for a in ("--set", kv)], *(["--no-progress"] if args.no_progress else []),
                *(["--init-from", args.init_from] if args.init_from else []), *(["--force"] if args.force else [])]
        claim_workdir(args.workdir, force=args.force)  # before the launcher writes logs/ there
        try:
            rc = launch_local(argv, args.local_processes, log_dir=Path(args.workdir) / "logs")
            if rc == 130:
                print(f"sdjax train: interrupted; every process saved its checkpoint in {args.workdir}/checkpoints",
                      file=sys.stderr)
            return rc
        except ProcessFailed as e:
            print(f"sdjax train: error: {e}", file=sys.stderr)
            return 1
    try:
        last = run_training(config, args.workdir, distributed=args.distributed, coordinator=args.coordinator,
                            num_processes=args.num_processes, process_id=args.process_id,
                            join_timeout=args.join_timeout, heartbeat_timeout=args.heartbeat_timeout,
                            show_progress=not args.no_progress,
                            init_from=args.init_from, force=args.force)
    except Interrupted as e:
        print(f"sdjax train: {e}", file=sys.stderr)
        return e.exit_code
    except NonFiniteError as e:
        print(f"sdjax train: stopped: {e}. The last good checkpoint is kept in {args.workdir}/checkpoints.",
              file=sys.stderr)
        return 1
    loss = f" (loss {last['loss']:.4f})" if "loss" in last else ""
    done = "already trained to" if last.get("already_done") else "trained to"
    print(f"{done} step {last.get('step')}{loss}; checkpoints in {args.workdir}/checkpoints, metrics in "
          f"{args.workdir}/metrics.jsonl")
    return 0


def _kitti_export_gt(args: argparse.Namespace) -> int:
    lines = read_split(args.split, "test")
    source = args.source or ("annotated" if args.annotated or Path(str(args.split)).name == "eigen_benchmark"
                             else "lidar")
    if source == "annotated":
        _refuse_unused(args, ["--depth", "--pixel"], "on annotated ground truth (KITTI's own maps are read as they are)")
    else:
        _refuse_unused(args, ["--annotated"], "with --source lidar")
    if source == "annotated":
        if args.root is None and args.annotated is None:
            raise SystemExit("sdjax kitti export-gt: annotated ground truth needs --annotated (KITTI's "
                             "data_depth_annotated folder) or --root (a raw folder holding them, monodepth2's layout)")
        out = export_annotated_depths(lines, args.out, annotated=args.annotated, raw=args.root,
                                      show_progress=not args.no_progress, force=args.force)
        where = args.annotated or args.root
        print(f"wrote {len(lines)} annotated ground-truth depth maps (from {where}) to {out}")
        return 0
    if args.root is None:
        raise SystemExit("sdjax kitti export-gt: LiDAR ground truth needs --root (the KITTI raw folder)")
    out = export_gt_depths(KittiRaw(args.root), lines, args.out, depth=args.depth, pixel=args.pixel,
                           show_progress=not args.no_progress, force=args.force)
    print(f"wrote {len(lines)} ground-truth depth maps to {out}")
    return 0


def _kitti_overlay(args: argparse.Namespace) -> int:
    out = lidar_overlay(KittiRaw(args.root), args.drive, args.frame, args.out, side=args.side, force=args.force)
    print(f"wrote {out}")
    return 0


def _kitti_convert_labels(args: argparse.Namespace) -> int:
    written = convert_labels(args.input, args.out, show_progress=not args.no_progress, force=args.force)
    print(f"wrote {len(written)} trainId maps under {args.out}")
    return 0


def _eval_depth(args: argparse.Namespace) -> int:
    _check_eval_flags(args)
    json_out = _json_output(args, args.gt, args.pred_disps)
    r = eval_depth(args.checkpoint, data=args.data, root=args.root, split=args.split, gt=args.gt,
                   pred_disps=args.pred_disps, drives=args.drives, frames=args.frames, scaling=args.scaling,
                   crop=args.crop, figure=args.figure, show_progress=not args.no_progress, force=args.force)
    print(D.format_table({"depth": r}, title=f"{r['images']} images, {r['scaling']} scaling, crop {r['crop']}"))
    if "dynamic" in r:
        print(f"\nmoving-object pixels ({r['dynamic']['pixels']}):")
        print(D.format_table({"dynamic": r["dynamic"]}))
    if r.get("per_class"):
        print("\nper class:")
        print(D.format_table(r["per_class"]))
    _write_json(json_out, args.json, r)
    return 0


def _eval_pose(args: argparse.Namespace) -> int:
    _check_eval_flags(args)
    json_out = _json_output(args, args.pred, args.gt)
    r = eval_pose(args.checkpoint, data=args.data, root=args.root, sequences=args.sequences, pred=args.pred,
                  gt=args.gt, drives=args.drives, frames=args.frames, pairs=args.pairs, out_dir=args.out,
                  show_progress=not args.no_progress, force=args.force)
    print(P.format_table(r["sequences"]))
    rows = {"prediction": r} | {f"{key} ({b['over']})": b for key, b in r["baselines"].items()}
    n = len(r["sequences"])
    print(f"\nThe mean over the {n} sequences, beside" if n > 1 else "\nBeside", "the Mean Odom. baselines:\n")
    print(P.format_table(rows))
    _write_json(json_out, args.json, r)
    return 0


def _json_output(args: argparse.Namespace, *inputs):
    """``--json``'s file claimed before anything is computed (``sdjax.outputs``)."""
    return args.json and claim_file(args.json, arg="json_path", command=f"eval {args.eval_command}",
                                    force=args.force, keep=inputs)


def _write_json(outputs, path, results: dict) -> None:
    """After the tables are printed, so a JSON path that cannot be written loses nothing."""
    if path:
        save_json(path, results, outputs=outputs)
        print(f"\nwrote {path}")


def _intrinsics(args: argparse.Namespace):
    """``predict``'s K from ``--calib`` or ``--fx --fy --cx --cy`` (None: the default), and where it came from."""
    given = {f: getattr(args, f) for f in ("fx", "fy", "cx", "cy")}
    named = [f"--{f}" for f, v in given.items() if v is not None]
    if (named or args.calib) and not args.pointcloud:
        raise ArgumentError(f"{', '.join(named + (['--calib'] if args.calib else []))}: used only for point clouds; "
                            "add --pointcloud or drop them")
    if args.calib and named:
        raise ArgumentError(f"--calib and {', '.join(named)}: give the intrinsics one way")
    if named and len(named) < 4:
        missing = [f"--{f}" for f, v in given.items() if v is None]
        raise ArgumentError(f"{', '.join(named)}: the intrinsics need --fx, --fy, --cx and --cy together; missing "
                            f"{', '.join(missing)}")
    if args.calib:
        return camera_matrix(args.calib, 2), f"{args.calib} (camera 2)"
    if named:
        return np.array([[args.fx, 0, args.cx], [0, args.fy, args.cy], [0, 0, 1]], np.float64), "--fx --fy --cx --cy"
    return None, "given"


def _predict(args: argparse.Namespace) -> int:
    K, source = _intrinsics(args)
    written = predict_files(args.checkpoint, args.inputs, args.out, semantics=args.semantics, poses=args.poses,
                            pointcloud=args.pointcloud, intrinsics=K, intrinsics_source=source,
                            video_out=args.video_out, show_progress=not args.no_progress, force=args.force)
    depths = [p for p in written if p.name.endswith("_depth.npy")]
    print(f"wrote {len(depths)} depth maps (.npy and .png){' and point clouds (.ply)' if args.pointcloud else ''} "
          f"to {args.out}")
    for video in (p for p in written if p.suffix == ".mp4"):
        print(f"wrote {video} (each frame beside its depth)")
    if args.poses:
        print(f"wrote the trajectory of {len(depths)} frames (the pose network's scale): {args.out}/trajectory.txt "
              "(KITTI), trajectory_tum.txt (TUM), trajectory.png; score it with sdjax eval pose --pred "
              f"{args.out}/trajectory.txt --gt GT")
    return 0


def _export(args: argparse.Namespace) -> int:
    summary = export_model(args.checkpoint, args.out, format=args.format, height=args.height, width=args.width,
                           batch=args.batch, platforms=args.platforms, force=args.force)
    shapes = lambda part: ", ".join("x".join(map(str, a["shape"])) for a in summary[part]["inputs"])  # noqa: E731
    where = f", for {', '.join(summary['platforms'])}" if summary["platforms"] else ""
    print(f"wrote {args.out}/{summary['depth']['file']} ({shapes('depth')}), {args.out}/{summary['pose']['file']} "
          f"({shapes('pose')}) and export.json: step {summary['step']}{where}")
    return 0


# --- the parser, one builder per command ----------------------------------------------

def _add_demo(sub) -> None:
    d = _defaults(run_demo)
    p = sub.add_parser(
        "demo",
        help="the main job: train on the synthetic world, evaluate on held-out drives, write a report",
        description="Trains the small config on the built-in synthetic world (4-12 minutes on 2 CPU cores, by the CPU), "
        "evaluates depth and pose on held-out drives next to trivial baselines, and writes WORKDIR/report.md "
        "with tables and figures. Rerunning resumes from the latest checkpoint.",
    )
    p.add_argument("--workdir", default="runs/demo", help="output folder (default: runs/demo)")
    _config_args(p, required=False, default="synthetic_small")
    p.add_argument("--depth-drives", type=_count, default=d["depth_drives"],
                   help="held-out drives for depth (default: %(default)s)")
    p.add_argument("--depth-frames", type=_count, default=d["depth_frames"],
                   help="frames per depth drive (default: %(default)s)")
    p.add_argument("--pose-drives", type=_count, default=d["pose_drives"],
                   help="held-out drives for pose (default: %(default)s; with data.motion=kitti the first follows "
                   "KITTI 09, the second 10)")
    p.add_argument("--pose-frames", type=_int_at_least(5), default=d["pose_frames"],
                   help="frames per held-out pose drive (default: %(default)s, about 1 m per frame)")
    p.add_argument("--pose-pairs", choices=PAIRS, default=d["pose_pairs"], help=PAIRS_HELP)
    _progress(p, "no progress bars")
    _force(p)
    p.set_defaults(func=_demo)


def _add_geometry_demo(sub) -> None:
    d = _defaults(run_geometry_demo)
    p = sub.add_parser(
        "geometry-demo",
        help="warp an analytic street scene with its exact depth and pose (geometry check)",
        description="Renders three frames of an analytic street scene, warps t-1 and t+1 "
        "into t with reproject + bilinear sampling, and writes a figure and JSON summary.",
    )
    p.add_argument("--workdir", default="runs/geometry_demo", help="output folder (default: runs/geometry_demo)")
    p.add_argument("--height", type=_image_size, default=d["height"], help="image height (default: %(default)s)")
    p.add_argument("--width", type=_image_size, default=d["width"], help="image width (default: %(default)s)")
    _force(p)
    p.set_defaults(func=_geometry_demo)


def _add_synth(sub) -> None:
    d = dict(drives=3, frames=20, height=128, width=416, seed=0, trajectory="procedural", semantic_noise=0.5)
    synth = sub.add_parser("synth", help="the synthetic driving world")
    p = synth.add_subparsers(dest="synth_command", metavar="COMMAND", required=True).add_parser(
        "export",
        help="render drives and write them in KITTI's raw and odometry layouts",
        description="Renders procedural drives (RGB, semantics, simulated 64-beam LiDAR) and writes "
        "them in KITTI's raw layout (<date>/<date>_drive_<id>_sync/...) and odometry layout "
        "(sequences/NN, poses/NN.txt), with split files in monodepth2's format under splits/.",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--drives", type=_count, default=d["drives"], help="number of drives (default: %(default)s)")
    p.add_argument("--frames", type=_count, default=d["frames"],
                   help="frames per drive, at least 3 (default: %(default)s)")
    p.add_argument("--height", type=_image_size, default=d["height"], help="image height (default: %(default)s)")
    p.add_argument("--width", type=_image_size, default=d["width"], help="image width (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d["seed"],
                   help="seed of the first drive; drive k uses seed + k (default: %(default)s)")
    p.add_argument("--trajectory", default=d["trajectory"],
                   help="'procedural' or 'kitti:NN', NN a KITTI odometry sequence 00..10 (default: %(default)s)")
    p.add_argument("--semantic-noise", type=_nonneg_float, default=d["semantic_noise"],
                   help="strength of segmentation-like label noise, 0 = exact labels (default: %(default)s)")
    p.add_argument("--no-lidar", action="store_true", help="skip the velodyne_points scans")
    p.add_argument("--no-odometry", action="store_true", help="skip the odometry layout")
    _force(p)
    p.set_defaults(func=_synth_export)


def _add_kitti(sub) -> None:
    d = _defaults(export_gt_depths)
    kitti = sub.add_parser("kitti", help="KITTI data tools (ground truth, semantic maps)")
    kitti_sub = kitti.add_subparsers(dest="kitti_command", metavar="COMMAND", required=True)
    p = kitti_sub.add_parser(
        "export-gt",
        help="ground-truth depth of a test split (LiDAR or KITTI's annotated maps), like monodepth2's "
        "export_gt_depth.py",
        description="Saves the ground-truth depth of every line of a split, in the split's order, as OUT (npz: "
        "`data`, one map per line, `files` and `kind`). LiDAR: the velodyne scan projected into camera 2 (the "
        "Eigen split). Annotated: KITTI's data_depth_annotated maps (the eigen_benchmark split, the default "
        "there), scored by `eval depth` as monodepth2 does: every annotated pixel, no Garg crop.",
    )
    p.add_argument("--root", help="KITTI raw folder (holding <date>/<date>_drive_<id>_sync); for annotated ground "
                   "truth without --annotated, the maps are looked for inside its drive folders (monodepth2)")
    p.add_argument("--source", choices=("lidar", "annotated"),
                   help="default: annotated for eigen_benchmark or with --annotated, else lidar")
    p.add_argument("--annotated", help="KITTI's data_depth_annotated folder (train/ and val/ of drive folders, "
                   ".../proj_depth/groundtruth/image_02/*.png: docs/kitti.md)")
    p.add_argument("--split", required=True,
                   help="a split name in the package (eigen, eigen_benchmark) or a split file in monodepth2's format")
    p.add_argument("--out", required=True, help="output .npz, e.g. gt_depths.npz")
    p.add_argument("--depth", choices=("lidar_x", "camera_z"), default=d["depth"],
                   help="lidar_x: the LiDAR's forward distance, as monodepth2 and SfMLearner store it (default); "
                   "camera_z: depth along the camera's optical axis")
    p.add_argument("--pixel", choices=("kitti", "centre"), default=d["pixel"],
                   help="kitti: round(u) - 1 as monodepth2 (default); centre: round(u)")
    _progress(p)
    _force(p)
    p.set_defaults(func=_kitti_export_gt)
    p = kitti_sub.add_parser(
        "overlay",
        help="the LiDAR scan of a raw frame drawn over its image (a calibration check)",
        description="Projects the velodyne scan of one frame into the camera (the calibration's P_rect, R_rect, "
        "velo-to-cam) and draws the points over the image, coloured by depth (near red, far blue), as a PNG.",
    )
    p.add_argument("--root", required=True, help="KITTI raw folder (holding <date>/<date>_drive_<id>_sync)")
    p.add_argument("--drive", required=True, help="the drive folder, e.g. 2011_09_26/2011_09_26_drive_0009_sync")
    p.add_argument("--frame", type=int, required=True, help="frame number")
    p.add_argument("--side", choices=("l", "r"), default="l", help="l: camera 2 (default), r: camera 3")
    p.add_argument("--out", required=True, help="output PNG")
    _force(p)
    p.set_defaults(func=_kitti_overlay)
    p = kitti_sub.add_parser(
        "convert-labels",
        help="convert Cityscapes labelId maps to the trainId maps the pipeline reads",
        description="Reads every .png under INPUT (Cityscapes labelIds 0..33, e.g. *_labelIds.png) and writes "
        "the same tree under OUT with trainIds (0..18, 255 = ignore).",
    )
    p.add_argument("--input", required=True, help="folder of labelId PNGs")
    p.add_argument("--out", required=True, help="output folder (not the input folder)")
    _progress(p)
    _force(p)
    p.set_defaults(func=_kitti_convert_labels)


def _add_eval(sub) -> None:
    ev_sub = sub.add_parser("eval", help="depth and pose metrics (the paper's Tables 1 and 2)").add_subparsers(
        dest="eval_command", metavar="COMMAND", required=True)
    d = _defaults(eval_depth)
    p = ev_sub.add_parser(
        "depth",
        help="Eigen depth metrics of a checkpoint, or of precomputed disparities",
        description="Scores depth like the paper, SfMLearner and monodepth2: the prediction resized to the "
        "ground truth, depth in (1e-3, 80) m, per-image median scaling, metrics averaged over images. "
        "On synthetic data also per semantic class and on moving-object pixels.",
    )
    p.add_argument("--checkpoint", help="a training workdir (or its checkpoints/ folder)")
    p.add_argument("--data", choices=DATA, default=d["data"],
                   help="synthetic: held-out drives of the built-in world (default); kitti: the split below")
    p.add_argument("--root", help="KITTI raw folder (--data kitti)")
    p.add_argument("--split", default=d["split"], help="test split name or file (--data kitti; default: %(default)s)")
    p.add_argument("--gt", help="ground-truth .npz (from `sdjax kitti export-gt`; computed if absent)")
    p.add_argument("--pred-disps", help="score these disparities instead ([N, h, w] .npy, like monodepth2's "
                   "--ext_disp_to_eval); needs --gt")
    p.add_argument("--drives", type=_count, default=d["drives"], help="synthetic test drives (default: %(default)s)")
    p.add_argument("--frames", type=_count, default=d["frames"],
                   help="frames per synthetic drive (default: %(default)s)")
    p.add_argument("--scaling", choices=D.SCALINGS, default=d["scaling"],
                   help="per-image median ratio (default), one ratio for the set, or none")
    p.add_argument("--crop", choices=D.CROPS, help="default: garg for KITTI, none for synthetic")
    p.add_argument("--figure", help="write a comparison strip (image | prediction | ground truth | error) here")
    p.add_argument("--json", help="write the metrics here")
    _progress(p)
    _force(p)
    p.set_defaults(func=_eval_depth)
    d = _defaults(eval_pose)
    p = ev_sub.add_parser(
        "pose",
        help="snippet ATE, trajectory ATE and KITTI odometry errors of a checkpoint or a trajectory file",
        description="SfMLearner's ATE over 5- and 3-frame snippets (least-squares scale), the full trajectory "
        "chained from adjacent pairs and aligned with Umeyama Sim(3) (ATE RMSE, KITTI t_err % and r_err "
        "deg/100 m over 100..800 m segments).",
    )
    p.add_argument("--checkpoint", help="a training workdir (or its checkpoints/ folder)")
    p.add_argument("--data", choices=DATA, default=d["data"],
                   help="synthetic: held-out drives (default); kitti: odometry sequences under --root")
    p.add_argument("--root", help="KITTI odometry folder (holding sequences/ and poses/)")
    p.add_argument("--sequences", type=int, nargs="+", default=list(d["sequences"]),
                   help="odometry sequences (default: 9 10)")
    p.add_argument("--pred", help="score this trajectory; needs --gt. KITTI format (a 3x4 pose per frame), "
                   "kitti-odom-eval's (frame index, then the 3x4 pose) or TUM's (timestamp tx ty tz qx qy qz qw)")
    p.add_argument("--gt", help="ground-truth trajectory: KITTI format (poses/NN.txt), or TUM when --pred is")
    p.add_argument("--drives", type=_count, default=d["drives"], help="synthetic test drives (default: %(default)s)")
    p.add_argument("--frames", type=_int_at_least(3), default=d["frames"],
                   help="frames per synthetic drive; KITTI errors need >= 100 m, ~1 m per frame (default: %(default)s)")
    p.add_argument("--pairs", choices=PAIRS, default=d["pairs"], help=PAIRS_HELP)
    p.add_argument("--out", help="write trajectories (KITTI and TUM formats) and a top-view plot here")
    p.add_argument("--json", help="write the metrics here")
    _progress(p)
    _force(p)
    p.set_defaults(func=_eval_pose)


def _add_predict(sub) -> None:
    p = sub.add_parser(
        "predict",
        help="depth maps (.npy and colour PNG) for images, folders or videos",
        description="Predicts depth with a trained checkpoint for each image (or every image in a folder, or "
        "every frame of a video) and writes <name>_depth.npy and <name>_depth.png (magma) under --out.",
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, folders of images, or videos")
    p.add_argument("--checkpoint", required=True, help="a training workdir (or its checkpoints/ folder)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--semantics", help="folder of trainId PNGs named like the images (dual-encoder models)")
    p.add_argument("--poses", action="store_true",
                   help="also chain the pose network over the frames (one video, one folder of frames in name "
                   "order, or image files in order; at least 3): OUT/trajectory.txt (KITTI), trajectory_tum.txt "
                   "(TUM) and a top view, trajectory.png, in the network's own scale")
    p.add_argument("--video-out", action="store_true",
                   help="also write the image inputs, in order, as OUT/depth.mp4: each frame beside its depth, "
                   "10 frames/s (a video input always gets OUT/<video>_depth.mp4, at its own rate)")
    g = p.add_argument_group("point clouds", "--pointcloud writes OUT/<name>_points.ply per frame: each pixel's 3D "
                             "point (camera frame, the network's depth scale) coloured by the image, through the "
                             "intrinsics of the input frames: --calib, or --fx --fy --cx --cy (pixels, centres at "
                             "integers), or by default fx = fy = 0.58 x width (KITTI's field of view) and the image "
                             "centre. The file's header says which.")
    g.add_argument("--pointcloud", action="store_true", help="also write a coloured PLY point cloud per frame")
    g.add_argument("--calib", metavar="FILE", help="a KITTI calibration file (raw calib_cam_to_cam.txt or odometry "
                   "calib.txt): camera 2's intrinsics, for frames at KITTI's native size")
    for name in ("fx", "fy", "cx", "cy"):
        g.add_argument(f"--{name}", type=float if name in ("cx", "cy") else _positive_float, metavar="PX",
                       help=f"intrinsics: {name} in pixels of the input frames")
    _progress(p)
    _force(p)
    p.set_defaults(func=_predict)


def _add_export(sub) -> None:
    p = sub.add_parser(
        "export",
        help="the depth and pose networks as StableHLO or ONNX, for other platforms and callers without sdjax",
        description="Writes OUT/depth.stablehlo and OUT/pose.stablehlo (jax.export's serialized programs, the "
        "weights included, lowered for --platforms; load one with jax alone: jax.export.deserialize(open(path, "
        "'rb').read()).call(...)), or with --format onnx OUT/depth.onnx and OUT/pose.onnx, and OUT/export.json "
        "(inputs, outputs, step).",
    )
    p.add_argument("--checkpoint", required=True, help="a training workdir (or its checkpoints/ folder)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--format", choices=sorted(EXPORT_FORMATS), default="stablehlo",
                   help="stablehlo (jax.export, for --platforms) or onnx (jax2onnx: the onnx extra, pip install "
                   "'sdjax[onnx]') (default: %(default)s)")
    p.add_argument("--height", type=_count, help="input height of the exported programs (default: the run's)")
    p.add_argument("--width", type=_count, help="input width (default: the run's)")
    p.add_argument("--batch", type=_count, default=1, help="images (snippets) per call (default: %(default)s)")
    p.add_argument("--platforms", nargs="+", default=["cpu"], choices=list(EXPORT_PLATFORMS),
                   help="platforms to lower for, one program for all (stablehlo; default: cpu)")
    _force(p)
    p.set_defaults(func=_export)


def _add_train(sub) -> None:
    d = _defaults(run_training)
    p = sub.add_parser(
        "train",
        help="train the depth and pose networks",
        description="Trains (or resumes, from the latest complete checkpoint in WORKDIR) the depth and pose "
        "networks with the paper's objective. Configs live in sdjax/configs/.",
    )
    _config_args(p, required=True)
    p.add_argument("--workdir", required=True, help="where checkpoints, metrics.jsonl, tensorboard/ and images/ go")
    p.add_argument("--init-from", metavar="CKPT_OR_WORKDIR",
                   help="start a new run from this checkpoint's network weights (not its optimizer or step; like "
                   "monodepth2's --load_weights_folder). Layers must match in shape; a map-free run from a "
                   "dual-encoder checkpoint takes the RGB encoder, decoder and pose net. Ignored when WORKDIR "
                   "already holds a checkpoint (the run resumes from it). What was taken: WORKDIR/init_from.json")
    _progress(p)
    g = p.add_argument_group(
        "several processes (multi-host)",
        "Every process runs the same command; each loads its rows of the batch, process 0 writes the logs. On "
        "SLURM or a TPU pod, --distributed finds the cluster itself; elsewhere name it with --coordinator, "
        "--num-processes and --process-id; --local-processes N starts N on this machine.")
    g.add_argument("--distributed", action="store_true",
                   help="join the cluster the environment describes (SLURM, TPU pod, JAX_COORDINATOR_ADDRESS/"
                   "JAX_NUM_PROCESSES/JAX_PROCESS_ID) with jax.distributed.initialize()")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address (implies --distributed)")
    g.add_argument("--num-processes", type=_count, metavar="N", help="how many processes the run has")
    g.add_argument("--process-id", type=int, metavar="I", help="this process's number, 0..N-1 (0 writes the logs)")
    g.add_argument("--join-timeout", type=_positive_float, default=d["join_timeout"], metavar="S",
                   help="stop if the others have not joined within S seconds (default: %(default)s)")
    g.add_argument("--heartbeat-timeout", type=_positive_float, default=d["heartbeat_timeout"], metavar="S",
                   help="stop the others when a process has not answered for S seconds (default: %(default)s)")
    g.add_argument("--local-processes", type=_count, metavar="N",
                   help="start N processes of this command on this machine (loopback, one CPU device each; "
                   "processes 1..N-1 log to WORKDIR/logs/) and wait for them")
    _force(p)
    p.set_defaults(func=_train)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sdjax",
        description="Semantics-driven unsupervised monocular depth and ego-motion, in JAX.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (_add_demo, _add_geometry_demo, _add_synth, _add_kitti, _add_eval, _add_predict, _add_export, _add_train):
        add(sub)
    return parser


def run() -> int:
    """The ``sdjax`` command: ``main`` in a process started with huge pages for XLA's big
    buffers (``sdjax.hostmem.reexec``: the command restarts itself once, after parsing,
    so ``--help`` and argument errors do not)."""
    return main(restart=True)


def main(argv: list[str] | None = None, *, restart: bool = False) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if restart:
        hostmem.reexec()
    previous = _terminate_as_interrupt()
    try:
        return args.func(args)
    except KeyboardInterrupt as e:  # Terminated too
        code = 143 if isinstance(e, Terminated) else 130
        print(f"sdjax {args.command}: {'stopped by SIGTERM' if code == 143 else 'interrupted'}; files it had "
              "finished are kept", file=sys.stderr)
        if not restart:
            return code
        # The signal may have landed inside a JAX computation whose threads are still
        # running: the interpreter's shutdown would crash under them (SIGSEGV).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    except ArgumentError as e:  # the library's argument names, told as flags
        parser.exit(2, f"sdjax: error: {e.render({n: _flag(n) for n in e.arguments})}\n")
    except ValueError as e:  # bad values the library rejects (configs, data), with its message
        parser.exit(2, f"sdjax: error: {e}\n")
    except OSError as e:  # a folder not writable, a full disk, a path that is a file: say which
        where = f"{e.filename}: " if e.filename else ""
        parser.exit(1, f"sdjax: error: {where}{e.strerror or e}\n")
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM outside training (which handles it itself, like Ctrl-C): the command stops
    as it would on Ctrl-C, with the shell's code 143."""


def _terminate_as_interrupt():
    """SIGTERM raises ``Terminated`` and SIGINT ``KeyboardInterrupt`` (Python's own, in place
    of ``sdjax.__main__``'s start-up handler); returns the SIGTERM handler replaced (None off
    the main thread)."""
    def handler(signum, frame):
        raise Terminated

    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return None


if __name__ == "__main__":
    sys.exit(main())
