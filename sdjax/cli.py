"""The ``sdjax`` command line. Thin: every command calls into the library."""

from __future__ import annotations

import argparse
import json
import sys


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


_image_size = _int_at_least(8)
_count = _int_at_least(1)


def _demo(args: argparse.Namespace) -> int:
    from sdjax.config import load_config
    from sdjax.evaluation.report import main_job

    config = load_config(args.config, args.set)
    report = main_job(args.workdir, config, depth_drives=args.depth_drives, depth_frames=args.depth_frames,
                      pose_frames=args.pose_frames, show_progress=not args.no_progress)
    print(f"\nreport: {report}")
    return 0


def _geometry_demo(args: argparse.Namespace) -> int:
    from sdjax.demo import run_geometry_demo

    summary = run_geometry_demo(args.workdir, height=args.height, width=args.width)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.workdir}/geometry_demo.png and {args.workdir}/geometry_demo.json")
    return 0


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


def _synth_export(args: argparse.Namespace) -> int:
    from sdjax.data.synthetic.export import export

    if args.frames < 3:
        raise SystemExit(f"sdjax synth export: argument --frames: a drive needs at least 3 frames, got {args.frames}")
    summary = export(args.out, drives=args.drives, frames=args.frames, height=args.height, width=args.width,
                     seed=args.seed, lidar=not args.no_lidar, odometry=not args.no_odometry,
                     semantic_noise=args.semantic_noise, trajectory=args.trajectory)
    print(f"wrote {len(summary['raw'])} drives under {args.out} (raw layout"
          f"{', odometry layout' if summary['odometry'] else ''}); split files:")
    for name, path in summary["splits"].items():
        print(f"  {name}: {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from sdjax.config import load_config
    from sdjax.train import Interrupted, NonFiniteError, train

    config = load_config(args.config, args.set)
    if args.distributed:
        import jax

        # Coordinator, process count and index from the cluster environment (SLURM, TPU
        # pods, or JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID).
        jax.distributed.initialize()
    try:
        last = train(config, args.workdir, show_progress=not args.no_progress)
    except Interrupted as e:
        print(f"sdjax train: {e}", file=sys.stderr)
        return 130
    except NonFiniteError as e:
        print(f"sdjax train: stopped: {e}. The last good checkpoint is kept in {args.workdir}/checkpoints.",
              file=sys.stderr)
        return 1
    print(f"trained to step {last.get('step')} (loss {last.get('loss', float('nan')):.4f}); "
          f"checkpoints in {args.workdir}/checkpoints, metrics in {args.workdir}/metrics.jsonl")
    return 0


def _kitti_export_gt(args: argparse.Namespace) -> int:
    from sdjax.data.kitti import KittiRaw, export_gt_depths, read_split

    lines = read_split(args.split, "test")
    out = export_gt_depths(KittiRaw(args.root), lines, args.out, depth=args.depth, pixel=args.pixel,
                           show_progress=not args.no_progress)
    print(f"wrote {len(lines)} ground-truth depth maps to {out}")
    return 0


def _kitti_convert_labels(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2
    from tqdm.auto import tqdm

    from sdjax.data.semantics import labelids_to_trainids

    src, dst = Path(args.input), Path(args.out)
    files = sorted(p for p in src.rglob("*.png")) if src.is_dir() else []
    if not files:
        raise ValueError(f"--input {src}: no .png label maps found")
    for path in tqdm(files, desc="convert labels", unit="map", disable=args.no_progress):
        labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if labels is None or labels.ndim != 2:
            raise ValueError(f"{path}: expected a single-channel label map of Cityscapes labelIds")
        try:
            train = labelids_to_trainids(labels)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(target), train)
    print(f"wrote {len(files)} trainId maps under {dst}")
    return 0


def _eval_depth(args: argparse.Namespace) -> int:
    from sdjax.evaluation.depth import format_table
    from sdjax.evaluation.run import eval_depth

    if (args.checkpoint is None) == (args.pred_disps is None):
        raise ValueError("sdjax eval depth: give --checkpoint DIR, or --pred-disps PRED.npy with --gt GT.npz")
    r = eval_depth(args.checkpoint, data=args.data, root=args.root, split=args.split, gt=args.gt,
                   pred_disps=args.pred_disps, drives=args.drives, frames=args.frames, scaling=args.scaling,
                   crop=args.crop, figure=args.figure, json_path=args.json, show_progress=not args.no_progress)
    print(format_table({"depth": r}, title=f"{r['images']} images, {r['scaling']} scaling, crop {r['crop']}"))
    if "dynamic" in r:
        print(f"\nmoving-object pixels ({r['dynamic']['pixels']}):")
        print(format_table({"dynamic": r["dynamic"]}))
    if r.get("per_class"):
        print("\nper class:")
        print(format_table(r["per_class"]))
    if args.json:
        print(f"\nwrote {args.json}")
    return 0


def _eval_pose(args: argparse.Namespace) -> int:
    from sdjax.evaluation.pose import format_table
    from sdjax.evaluation.run import eval_pose

    if (args.checkpoint is None) == (args.pred is None):
        raise ValueError("sdjax eval pose: give --checkpoint DIR, or --pred PRED.txt with --gt GT.txt")
    r = eval_pose(args.checkpoint, data=args.data, root=args.root, sequences=args.sequences, pred=args.pred,
                  gt=args.gt, drives=args.drives, frames=args.frames, out_dir=args.out, json_path=args.json,
                  show_progress=not args.no_progress)
    print(format_table(r["sequences"]))
    if args.json:
        print(f"\nwrote {args.json}")
    return 0


def _predict(args: argparse.Namespace) -> int:
    from sdjax.evaluation.predict import predict_files

    written = predict_files(args.checkpoint, args.inputs, args.out, semantics=args.semantics,
                            show_progress=not args.no_progress)
    print(f"wrote {len(written)} depth maps (.npy and .png) to {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sdjax",
        description="Semantics-driven unsupervised monocular depth and ego-motion, in JAX.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    demo = sub.add_parser(
        "demo",
        help="the main job: train on the synthetic world, evaluate on held-out drives, write a report",
        description="Trains the small config on the built-in synthetic world (about 8 minutes on 2 CPU cores), "
        "evaluates depth and pose on held-out drives next to trivial baselines, and writes WORKDIR/report.md "
        "with tables and figures. Rerunning resumes from the latest checkpoint.",
    )
    demo.add_argument("--workdir", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--config", default="synthetic_small", help="config name or file (default: synthetic_small)")
    demo.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override a config field, e.g. --set steps=100 (repeatable)")
    demo.add_argument("--depth-drives", type=_count, default=2, help="held-out drives for depth (default: 2)")
    demo.add_argument("--depth-frames", type=_count, default=24, help="frames per depth drive (default: 24)")
    demo.add_argument("--pose-frames", type=_int_at_least(5), default=150,
                      help="frames of the held-out pose drive (default: 150, about 150 m)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.set_defaults(func=_demo)
    geo = sub.add_parser(
        "geometry-demo",
        help="warp an analytic street scene with its exact depth and pose (geometry check)",
        description="Renders three frames of an analytic street scene, warps t-1 and t+1 "
        "into t with reproject + bilinear sampling, and writes a figure and JSON summary.",
    )
    geo.add_argument("--workdir", default="runs/geometry_demo", help="output folder (default: runs/geometry_demo)")
    geo.add_argument("--height", type=_image_size, default=96, help="image height (default: 96)")
    geo.add_argument("--width", type=_image_size, default=320, help="image width (default: 320)")
    geo.set_defaults(func=_geometry_demo)

    synth = sub.add_parser("synth", help="the synthetic driving world")
    synth_sub = synth.add_subparsers(dest="synth_command", metavar="COMMAND", required=True)
    ex = synth_sub.add_parser(
        "export",
        help="render drives and write them in KITTI's raw and odometry layouts",
        description="Renders procedural drives (RGB, semantics, simulated 64-beam LiDAR) and writes "
        "them in KITTI's raw layout (<date>/<date>_drive_<id>_sync/...) and odometry layout "
        "(sequences/NN, poses/NN.txt), with split files in monodepth2's format under splits/.",
    )
    ex.add_argument("--out", required=True, help="output folder")
    ex.add_argument("--drives", type=_count, default=3, help="number of drives (default: 3)")
    ex.add_argument("--frames", type=_count, default=20, help="frames per drive, at least 3 (default: 20)")
    ex.add_argument("--height", type=_image_size, default=128, help="image height (default: 128)")
    ex.add_argument("--width", type=_image_size, default=416, help="image width (default: 416)")
    ex.add_argument("--seed", type=int, default=0, help="seed of the first drive; drive k uses seed + k (default: 0)")
    ex.add_argument("--trajectory", default="procedural", help="'procedural' or 'kitti:04|09|10' (default: procedural)")
    ex.add_argument("--semantic-noise", type=_nonneg_float, default=0.5,
                    help="strength of segmentation-like label noise, 0 = exact labels (default: 0.5)")
    ex.add_argument("--no-lidar", action="store_true", help="skip the velodyne_points scans")
    ex.add_argument("--no-odometry", action="store_true", help="skip the odometry layout")
    ex.set_defaults(func=_synth_export)

    kitti = sub.add_parser("kitti", help="KITTI data tools (ground truth, semantic maps)")
    kitti_sub = kitti.add_subparsers(dest="kitti_command", metavar="COMMAND", required=True)
    gt = kitti_sub.add_parser(
        "export-gt",
        help="LiDAR ground-truth depth of a test split, like monodepth2's export_gt_depth.py",
        description="Projects the velodyne scan of every line of a split into camera 2 and saves the sparse "
        "depth maps, in the split's order, as OUT (npz: `data`, one map per line, and `files`).",
    )
    gt.add_argument("--root", required=True, help="KITTI raw folder (holding <date>/<date>_drive_<id>_sync)")
    gt.add_argument("--split", required=True,
                    help="a split name in the package (eigen, eigen_benchmark) or a split file in monodepth2's format")
    gt.add_argument("--out", required=True, help="output .npz, e.g. gt_depths.npz")
    gt.add_argument("--depth", choices=("lidar_x", "camera_z"), default="lidar_x",
                    help="lidar_x: the LiDAR's forward distance, as monodepth2 and SfMLearner store it (default); "
                    "camera_z: depth along the camera's optical axis")
    gt.add_argument("--pixel", choices=("kitti", "centre"), default="kitti",
                    help="kitti: round(u) - 1 as monodepth2 (default); centre: round(u)")
    gt.add_argument("--no-progress", action="store_true", help="no progress bar")
    gt.set_defaults(func=_kitti_export_gt)
    conv = kitti_sub.add_parser(
        "convert-labels",
        help="convert Cityscapes labelId maps to the trainId maps the pipeline reads",
        description="Reads every .png under INPUT (Cityscapes labelIds 0..33, e.g. *_labelIds.png) and writes "
        "the same tree under OUT with trainIds (0..18, 255 = ignore).",
    )
    conv.add_argument("--input", required=True, help="folder of labelId PNGs")
    conv.add_argument("--out", required=True, help="output folder")
    conv.add_argument("--no-progress", action="store_true", help="no progress bar")
    conv.set_defaults(func=_kitti_convert_labels)

    ev = sub.add_parser("eval", help="depth and pose metrics (the paper's Tables 1 and 2)")
    ev_sub = ev.add_subparsers(dest="eval_command", metavar="COMMAND", required=True)
    ed = ev_sub.add_parser(
        "depth",
        help="Eigen depth metrics of a checkpoint, or of precomputed disparities",
        description="Scores depth like the paper, SfMLearner and monodepth2: the prediction resized to the "
        "ground truth, depth in (1e-3, 80) m, per-image median scaling, metrics averaged over images. "
        "On synthetic data also per semantic class and on moving-object pixels.",
    )
    ed.add_argument("--checkpoint", help="a training workdir (or its checkpoints/ folder)")
    ed.add_argument("--data", choices=("synthetic", "kitti"), default="synthetic",
                    help="synthetic: held-out drives of the built-in world (default); kitti: the split below")
    ed.add_argument("--root", help="KITTI raw folder (--data kitti)")
    ed.add_argument("--split", default="eigen", help="test split name or file (--data kitti; default: eigen)")
    ed.add_argument("--gt", help="ground-truth .npz (from `sdjax kitti export-gt`; computed if absent)")
    ed.add_argument("--pred-disps", help="score these disparities instead ([N, h, w] .npy, like monodepth2's "
                    "--ext_disp_to_eval); needs --gt")
    ed.add_argument("--drives", type=_count, default=2, help="synthetic test drives (default: 2)")
    ed.add_argument("--frames", type=_count, default=24, help="frames per synthetic drive (default: 24)")
    ed.add_argument("--scaling", choices=("median", "global", "none"), default="median",
                    help="per-image median ratio (default), one ratio for the set, or none")
    ed.add_argument("--crop", choices=("garg", "none"), help="default: garg for KITTI, none for synthetic")
    ed.add_argument("--figure", help="write a comparison strip (image | prediction | ground truth | error) here")
    ed.add_argument("--json", help="write the metrics here")
    ed.add_argument("--no-progress", action="store_true", help="no progress bar")
    ed.set_defaults(func=_eval_depth)
    ep = ev_sub.add_parser(
        "pose",
        help="snippet ATE, trajectory ATE and KITTI odometry errors of a checkpoint or a trajectory file",
        description="SfMLearner's ATE over 5- and 3-frame snippets (least-squares scale), the full trajectory "
        "chained from adjacent pairs and aligned with Umeyama Sim(3) (ATE RMSE, KITTI t_err %% and r_err "
        "deg/100 m over 100..800 m segments).",
    )
    ep.add_argument("--checkpoint", help="a training workdir (or its checkpoints/ folder)")
    ep.add_argument("--data", choices=("synthetic", "kitti"), default="synthetic",
                    help="synthetic: held-out drives (default); kitti: odometry sequences under --root")
    ep.add_argument("--root", help="KITTI odometry folder (holding sequences/ and poses/)")
    ep.add_argument("--sequences", type=int, nargs="+", default=[9, 10], help="odometry sequences (default: 9 10)")
    ep.add_argument("--pred", help="score this trajectory (KITTI format, one 3x4 pose per frame); needs --gt")
    ep.add_argument("--gt", help="ground-truth trajectory in KITTI format")
    ep.add_argument("--drives", type=_count, default=1, help="synthetic test drives (default: 1)")
    ep.add_argument("--frames", type=_int_at_least(3), default=150,
                    help="frames per synthetic drive; KITTI errors need >= 100 m, ~1 m per frame (default: 150)")
    ep.add_argument("--out", help="write trajectories (KITTI and TUM formats) and a top-view plot here")
    ep.add_argument("--json", help="write the metrics here")
    ep.add_argument("--no-progress", action="store_true", help="no progress bar")
    ep.set_defaults(func=_eval_pose)

    pr = sub.add_parser(
        "predict",
        help="depth maps (.npy and colour PNG) for images, folders or videos",
        description="Predicts depth with a trained checkpoint for each image (or every image in a folder, or "
        "every frame of a video) and writes <name>_depth.npy and <name>_depth.png (magma) under --out.",
    )
    pr.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, folders of images, or videos")
    pr.add_argument("--checkpoint", required=True, help="a training workdir (or its checkpoints/ folder)")
    pr.add_argument("--out", required=True, help="output folder")
    pr.add_argument("--semantics", help="folder of trainId PNGs named like the images (dual-encoder models)")
    pr.add_argument("--no-progress", action="store_true", help="no progress bar")
    pr.set_defaults(func=_predict)

    tr = sub.add_parser(
        "train",
        help="train the depth and pose networks",
        description="Trains (or resumes, from the latest complete checkpoint in WORKDIR) the depth and pose "
        "networks with the paper's objective. Configs live in experiments/configs/.",
    )
    tr.add_argument("--config", required=True, help="a config name in experiments/configs/ or a path to a .py file")
    tr.add_argument("--workdir", required=True, help="where checkpoints, metrics.jsonl, tensorboard/ and images/ go")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config field, e.g. --set steps=100 --set depth.width=0.5 (repeatable)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument("--distributed", action="store_true",
                    help="multi-host: call jax.distributed.initialize() first; each process feeds its slice of the batch")
    tr.set_defaults(func=_train)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:  # bad values the library rejects, with its message
        parser.exit(2, f"sdjax: error: {e}\n")


if __name__ == "__main__":
    sys.exit(main())
