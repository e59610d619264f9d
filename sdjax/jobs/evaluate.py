"""What ``sdjax eval depth`` and ``sdjax eval pose`` do: gather the data, predict, score.

Data sources (``data=``):

* ``"synthetic"``: held-out drives of the built-in world (seeds disjoint from training),
  rendered at the checkpoint's resolution, with dense exact depth, exact labels for the
  per-class breakdown, moving-object masks and exact poses. The networks see the noisy
  labels they were trained with.
* ``"kitti"``: the Eigen test split from KITTI raw (ground truth from ``export-gt`` or
  computed from the velodyne scans) or odometry sequences with their pose files.
* precomputed predictions (``pred_disps`` / ``pred``) scored against given ground truth.

The metrics themselves are ``sdjax.evaluation`` (pure functions of arrays); this module
loads the checkpoint (``sdjax.train.load_trained``) and the data around them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from tqdm.auto import tqdm

from sdjax.data.io import read_image, read_labels, resize_image, resize_labels
from sdjax.data import trajectory
from sdjax.data.kitti import GT_KINDS, KittiOdometry, KittiRaw, export_gt_depths, read_split
from sdjax.data.synthetic.dataset import SplitSpec, SyntheticDrive, make_split
from sdjax.data.synthetic.world import load_kitti_poses
from sdjax.errors import ArgumentError
from sdjax.outputs import Outputs, claim_file
from sdjax.evaluation import depth as D
from sdjax.evaluation import pose as P
from sdjax.evaluation.figures import depth_strip, trajectory_plot
from sdjax.models import predict_depths, predict_pair_poses
from sdjax.models.inference import PAIRS
from sdjax.train.checkpoint import load_trained

#: The values of ``data=``.
DATA = ("synthetic", "kitti")


class LazyFrames:
    """Images (or label maps) read from files on slicing, resized to ``height x width``."""

    def __init__(self, paths, height: int, width: int, *, labels: bool = False):
        self.paths, self.height, self.width, self.labels = list(paths), height, width, labels

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return np.stack([self[i] for i in range(*index.indices(len(self)))])
        path = self.paths[index]
        if self.labels:
            return resize_labels(read_labels(path), self.height, self.width)
        return resize_image(read_image(path), self.height, self.width)


def synthetic_drives(config, *, drives: int, frames: int) -> list[SyntheticDrive]:
    """The held-out test drives of the synthetic world at ``config``'s resolution and noise."""
    return make_split("test", SplitSpec(drives, frames, config.height, config.width),
                      motion=config.data.motion, semantic_noise=config.data.semantic_noise)


def training_trajectories(config) -> list[np.ndarray]:
    """The camera poses ``T_w_c [frames, 4, 4]`` of ``config``'s synthetic training drives
    (the worlds only: nothing is rendered), what the paper's "Mean Odom." averages
    (``sdjax.evaluation.mean_odometry(..., over=...)``)."""
    d = config.data
    spec = SplitSpec(d.train_drives, d.frames_per_drive, config.height, config.width)
    return [drive.world.T_w_c.astype(np.float64) for drive in make_split("train", spec, motion=d.motion)]


@dataclasses.dataclass(eq=False)
class TrainedRun:
    """A run's checkpoint, read once, and the synthetic test frames it is scored on,
    rendered once: what several evaluations of one run share (``run_demo`` scores depth,
    pose and the baselines from one). ``eval_depth`` and ``eval_pose`` take one in place
    of a checkpoint path."""

    checkpoint: Path
    model: Any
    params: Any
    config: Any
    step: int
    _rendered: dict = dataclasses.field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, checkpoint) -> "TrainedRun":
        """``load_trained(checkpoint)`` (parameters only), kept with the path."""
        model, params, config, step = load_trained(checkpoint)
        return cls(Path(checkpoint), model, params, config, step)

    def test_drives(self, *, drives: int, frames: int, show_progress: bool = False
                    ) -> list[tuple[SyntheticDrive, list[dict]]]:
        """``synthetic_drives`` with each drive's ``frames`` rendered (``drive.frame(i)``), on
        first use for that size."""
        key = (drives, frames)
        if key not in self._rendered:
            self._rendered[key] = [
                (d, [d.frame(i) for i in tqdm(range(frames), desc=f"render test drive {k + 1}", unit="frame",
                                              disable=not show_progress)])
                for k, d in enumerate(synthetic_drives(self.config, drives=drives, frames=frames))]
        return self._rendered[key]


def _check_data(data: str) -> None:
    if data not in DATA:
        raise ArgumentError(f"{{data}}: expected one of {', '.join(map(repr, DATA))}", data=repr(data))


def check_pairs(pairs: str, *, arg: str = "pairs") -> None:
    """Refuses a ``pairs`` reading not in ``PAIRS``, named as the caller's argument ``arg``."""
    if pairs not in PAIRS:
        raise ArgumentError(f"{{{arg}}}: expected one of {', '.join(map(repr, PAIRS))}", **{arg: repr(pairs)})


def _finite_or_null(value):
    """``value`` with every non-finite float as ``None``: JSON has no NaN (``null`` means
    undefined, e.g. KITTI's t_err on a trajectory shorter than 100 m)."""
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def save_json(path, results: dict, *, outputs: Outputs | None = None) -> None:
    """Writes ``results`` as strict JSON to ``path`` (folders made; non-finite numbers as
    ``null``) and records it in ``outputs`` (``sdjax.outputs.claim_file``'s); nothing when
    ``path`` is falsy."""
    if path:
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(json.dumps(_finite_or_null(results), indent=2, allow_nan=False))
        except OSError as e:
            raise OSError(e.errno, f"could not write the results ({e.strerror}: {e.filename})", str(path)) from None
        if outputs is not None:
            outputs.record(Path(path).name)


def load_gt_depths(gt) -> list[np.ndarray]:
    """A ground-truth file of ``export-gt`` or monodepth2 (``np.savez(..., data=...)``):
    ``N`` maps ``[H, W]`` of depth in metres, 0 where unknown; each checked."""
    path = Path(gt)
    if not path.is_file():
        raise ArgumentError("{gt}: no such file", gt=path)
    try:
        data = np.load(path, allow_pickle=True, encoding="latin1")["data"]
        maps = [np.asarray(d, np.float32) for d in data]
    except Exception as e:  # noqa: BLE001
        raise ArgumentError(f"{{gt}}: not a ground-truth .npz with a `data` array of depth maps "
                            f"({type(e).__name__}: {e})", gt=path) from None
    if not maps:
        raise ArgumentError("{gt}: holds no ground-truth maps", gt=path)
    for i, d in enumerate(maps):
        if d.ndim != 2:
            raise ArgumentError(f"{{gt}}: map {i} has shape {d.shape}, expected [H, W]", gt=path)
        bad = ~np.isfinite(d) | (d < 0)
        if bad.any():
            raise ArgumentError(f"{{gt}}: map {i} has {int(bad.sum())} pixels that are negative, nan or inf "
                                "(depth in metres, 0 where unknown)", gt=path)
    return maps


def gt_kind(gt) -> str:
    """What a ground-truth file holds: ``"annotated"`` (KITTI's annotated maps) or
    ``"lidar"`` (projected scans; also every file without a ``kind``, as monodepth2's)."""
    try:
        with np.load(gt, allow_pickle=True) as f:
            kind = str(f["kind"]) if "kind" in f.files else "lidar"
    except Exception as e:  # noqa: BLE001 - load_gt_depths says what is wrong with the file
        raise ArgumentError(f"{{gt}}: not a ground-truth .npz ({type(e).__name__}: {e})", gt=gt) from None
    if kind not in GT_KINDS:
        raise ArgumentError(f"{{gt}}: `kind` is {kind!r}, expected one of {', '.join(GT_KINDS)}", gt=gt)
    return kind


def protocol(kind: str) -> dict:
    """The crop and ground-truth cap of monodepth2's ``evaluate_depth.py`` for a kind of
    ground truth: Garg's crop and 80 m for LiDAR (``eigen``), every annotated pixel
    (``eigen_benchmark``)."""
    return {"crop": "garg", "gt_max_depth": None} if kind == "lidar" else {"crop": "none", "gt_max_depth": np.inf}


def load_disparities(pred_disps, gts: Sequence[np.ndarray], *, gt="the ground truth") -> list[np.ndarray]:
    """An ``[N, h, w]`` ``.npy`` of disparities (as monodepth2's ``--ext_disp_to_eval``) ->
    ``N`` depth maps, checked against the ``N`` ground-truth maps first: a real numeric
    dtype, finite, positive, and each map the shape of its ground truth up to scale
    (``gt``: the ground truth's file, for the messages)."""
    path = Path(pred_disps)
    if not path.is_file():
        raise ArgumentError("{pred_disps}: no such file", pred_disps=path)
    try:
        disps = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - pickles, text, a renamed file: not a plain .npy array
        raise ArgumentError(f"{{pred_disps}}: not a .npy array of disparities ({type(e).__name__}: {e})",
                            pred_disps=path) from None
    if not isinstance(disps, np.ndarray) or disps.ndim != 3 or 0 in disps.shape:
        raise ArgumentError(f"{{pred_disps}}: expected [N, h, w] disparities, got shape "
                            f"{getattr(disps, 'shape', None)}", pred_disps=path)
    if disps.dtype == bool or not (np.issubdtype(disps.dtype, np.floating) or np.issubdtype(disps.dtype, np.integer)):
        raise ArgumentError(f"{{pred_disps}}: expected real numbers, got dtype {disps.dtype}", pred_disps=path)
    if len(disps) != len(gts):
        raise ArgumentError(f"{{pred_disps}} holds {len(disps)} predictions but {{gt}} holds {len(gts)} "
                            "ground-truth maps; they must be the same frames in the same order",
                            pred_disps=path, gt=gt)
    disps = disps.astype(np.float64)
    for problem, bad in (("nan or inf", ~np.isfinite(disps)), ("<= 0 (a disparity is 1 / depth)", disps <= 0)):
        per_image = bad.reshape(len(disps), -1).sum(1)
        if per_image.any():
            first = int(np.argmax(per_image > 0))
            raise ArgumentError(f"{{pred_disps}}: {int((per_image > 0).sum())} of {len(disps)} maps have values "
                                f"{problem}, the first is map {first} ({int(per_image[first])} pixels)",
                                pred_disps=path)
    h, w = disps.shape[1:]
    for i, g in enumerate(gts):
        if not 0.5 < (w / h) / (g.shape[1] / g.shape[0]) < 2:
            raise ArgumentError(f"{{pred_disps}}: maps are {h} x {w} but ground-truth map {i} is {g.shape[0]} x "
                                f"{g.shape[1]}: not the same picture (transposed?)", pred_disps=path)
    return [1.0 / d for d in disps]


def _synthetic_depth(run: TrainedRun, *, drives, frames, bar, show_progress, **_) -> dict:
    frames_all = [f for _, rendered in run.test_drives(drives=drives, frames=frames, show_progress=show_progress)
                  for f in rendered]
    images = np.stack([f["rgb"] for f in frames_all])
    bar.total = len(images)
    preds = list(predict_depths(run.model, run.params, images, np.stack([f["semantics"] for f in frames_all]),
                                progress=bar))
    return dict(preds=preds, gts=[f["depth"] for f in frames_all], images=images, crop="none",
                semantics=[f["semantics_exact"] for f in frames_all], dynamic=[f["dynamic"] for f in frames_all],
                source={"data": "synthetic test drives", "drives": drives, "frames": frames})


def _kitti_depth(run: TrainedRun, *, root, split, gt, bar, show_progress, force, **_) -> dict:
    model, params, config, checkpoint = run.model, run.params, run.config, run.checkpoint
    if not root:
        raise ArgumentError("data='kitti' needs {root:name} (the KITTI raw folder)", root=None)
    raw = KittiRaw(root, semantic_pattern=config.data.semantic_pattern or None)
    lines = read_split(split, "test")
    images = LazyFrames([raw.image_path(l.folder, l.frame, l.side) for l in lines], config.height, config.width)
    sem_maps = None
    if config.depth.semantic_encoder:
        sem_maps = LazyFrames([raw.semantic_path(l.folder, l.frame, l.side) for l in lines], config.height,
                              config.width, labels=True)
    bar.total = len(images)
    preds = list(predict_depths(model, params, images, sem_maps, progress=bar))
    if gt is None:
        gt = Path(checkpoint) / f"gt_depths_{Path(str(split)).stem}.npz"
        out = claim_file(gt, arg="checkpoint", command="eval depth", force=force)
        export_gt_depths(raw, lines, gt, show_progress=show_progress)
        out.record(gt.name)
    gts = load_gt_depths(gt)
    if len(gts) != len(preds):
        raise ArgumentError(f"{{gt}} holds {len(gts)} maps but split {split} has {len(preds)} frames", gt=gt)
    return dict(preds=preds, gts=gts, images=images, **protocol(gt_kind(gt)), semantics=None, dynamic=None,
                source={"data": "kitti", "root": str(root), "split": str(split), "gt": str(gt)})


def _depth_figure(path, images, preds, gts, *, crop: str, scaling: str, gt_max_depth=None) -> str:
    """Up to 4 evenly spaced examples, each prediction scaled by its metric's ratio."""
    picks = np.linspace(0, len(gts) - 1, min(4, len(gts))).astype(int)
    ratios = D.scale_ratios(preds, gts, crop=crop, scaling=scaling, gt_max_depth=gt_max_depth)
    rows = [(images[int(i)], D.resize_to(np.asarray(preds[i], np.float64), gts[i].shape) * ratios[i], gts[i])
            for i in picks]
    return str(depth_strip(path, rows))


def eval_depth(checkpoint=None, *, data: str = "synthetic", root=None, split: str = "eigen", gt=None,
               pred_disps=None, drives: int = 2, frames: int = 24, scaling: str = "median", crop: str | None = None,
               figure=None, json_path=None, show_progress: bool = True, force: bool = False) -> dict:
    """Depth metrics of a checkpoint (or of precomputed disparities); see the module docstring.

    Args:
      checkpoint: a training workdir or its ``checkpoints/`` folder, or a ``TrainedRun``
        already loaded (or None with ``pred_disps``).
      data: ``"synthetic"`` or ``"kitti"`` (then ``root``: the KITTI raw folder, ``split``:
        the test split, ``gt``: its ground-truth ``.npz``, computed into the checkpoint
        folder when None).
      pred_disps: an ``[N, h, w]`` ``.npy`` of disparities to score against ``gt``.
      drives, frames: synthetic test drives and frames per drive.
      scaling, crop: as ``sdjax.evaluation.evaluate_depth`` (crop default: garg for KITTI,
        none for synthetic).
      figure: write a comparison strip here (a checkpoint's: precomputed disparities have
        no images); json_path: write the results here (strict JSON, ``null`` for nan).
      force: replace a ``figure`` or ``json_path`` that sdjax did not write
        (``sdjax.outputs``).

    Returns:
      ``evaluate_depth``'s dict plus the source, the scaling and crop, and (for a
      checkpoint) ``range``: the depth-range statistics.
    """
    if (checkpoint is None) == (pred_disps is None):
        raise ArgumentError("give {checkpoint:name}, or {pred_disps:name} with {gt:name}", checkpoint=checkpoint,
                            pred_disps=pred_disps, gt=gt)
    if figure and pred_disps is not None:
        raise ArgumentError("{figure:name} draws the images beside their predictions, and {pred_disps:name} has "
                            "no images: drop {figure:name}, or score the checkpoint", figure=figure,
                            pred_disps=pred_disps)
    inputs = [gt, pred_disps]
    figure_out = figure and claim_file(figure, arg="figure", command="eval depth", force=force, keep=inputs)
    json_out = json_path and claim_file(json_path, arg="json_path", command="eval depth", force=force, keep=inputs)
    got = dict(semantics=None, dynamic=None, images=None)
    if pred_disps is not None:
        if gt is None:
            raise ArgumentError("{pred_disps:name} needs {gt:name} (a ground-truth .npz, e.g. from "
                                "`sdjax kitti export-gt`)", pred_disps=pred_disps, gt=gt)
        gts = load_gt_depths(gt)
        preds = load_disparities(pred_disps, gts, gt=gt)
        got.update(preds=preds, gts=gts, **protocol(gt_kind(gt)),
                   source={"predictions": str(pred_disps), "gt": str(gt)})
    else:
        _check_data(data)
        run = checkpoint if isinstance(checkpoint, TrainedRun) else TrainedRun.load(checkpoint)
        config = run.config
        bar = tqdm(desc="predict depth", unit="image", disable=not show_progress)
        gather = {"synthetic": _synthetic_depth, "kitti": _kitti_depth}[data]
        got = gather(run, root=root, split=split, gt=gt, drives=drives, frames=frames, bar=bar,
                     show_progress=show_progress, force=force)
        bar.close()
        got["source"] |= {"checkpoint": str(run.checkpoint), "step": run.step}
    preds, gts = got["preds"], got["gts"]
    crop = crop or got["crop"]
    gt_max = got.get("gt_max_depth")
    try:
        results = D.evaluate_depth(preds, gts, crop=crop, scaling=scaling, semantics=got["semantics"],
                                   dynamic=got["dynamic"], gt_max_depth=gt_max)
    except ValueError as e:  # e.g. a map with no valid pixel: told in the ground truth's name
        gt_file = got["source"].get("gt")
        if gt_file is None:
            raise
        raise ArgumentError(f"{{gt}}: {str(e).removeprefix('evaluate_depth: ')} (crop {crop!r})",
                            gt=gt_file) from None
    results |= {"scaling": scaling, "crop": crop, "gt_cap": "80 m" if gt_max is None else "none", **got["source"]}
    if pred_disps is None:
        results["range"] = D.range_statistics(preds, gts, config.depth.depth_range())
    if figure and got["images"] is not None:
        results["figure"] = _depth_figure(figure, got["images"], preds, gts, crop=crop, scaling=scaling,
                                          gt_max_depth=gt_max)
        figure_out.record(Path(figure).name)
    save_json(json_path, results, outputs=json_out or None)
    return results


def _synthetic_poses(run: TrainedRun, *, drives, frames, pairs, show_progress, **_) -> dict:
    runs = {}
    for k, (drive, rendered) in enumerate(run.test_drives(drives=drives, frames=frames, show_progress=show_progress)):
        images = np.stack([f["rgb"] for f in rendered])
        runs[f"synthetic_{k + 1}"] = (drive.world.T_w_c.astype(np.float64),
                                      predict_pair_poses(run.model, run.params, images, pairs=pairs))
    return runs


def _frame_list(frames: list[int], most: int = 5) -> str:
    """``[3, 4, 9]`` -> ``"3, 4, 9"``; more than ``most`` end with ``"... (N in all)"``."""
    shown = ", ".join(str(f) for f in frames[:most])
    return shown + (f", ... ({len(frames)} in all)" if len(frames) > most else "")


def _kitti_poses(run: TrainedRun, *, root, sequences, pairs, show_progress, **_) -> dict:
    model, params, config = run.model, run.params, run.config
    if not root:
        raise ArgumentError("data='kitti' needs {root:name} (the KITTI odometry folder)", root=None)
    odo = KittiOdometry(root)
    runs = {}
    for seq in sequences:
        folder = str(seq)
        frames_on_disk = sorted(odo.frames(folder, "l"))
        T_all = odo.trajectory(folder, "l")  # camera 2, whose images the network sees
        if not frames_on_disk:
            raise ArgumentError(f"sequence {int(seq):02d} under {{root}}: no camera-2 images", root=root)
        first, last = frames_on_disk[0], frames_on_disk[-1]
        # A cut of a sequence (its images a run of consecutive frames) is scored on those.
        missing = sorted(set(range(first, last + 1)) - set(frames_on_disk))
        if missing or last >= len(T_all):
            why = (f"frame{'s' if len(missing) > 1 else ''} {_frame_list(missing)} missing" if missing
                   else f"frames {len(T_all)}-{last} have no pose")
            raise ArgumentError(f"sequence {int(seq):02d} under {{root}}: {len(frames_on_disk)} images (frames "
                                f"{first}-{last}) for {len(T_all)} poses ({why}); scoring needs the images of "
                                "consecutive frames that all have a pose", root=root)
        T_gt = T_all[first:last + 1]
        images = LazyFrames([odo.image_path(folder, f, "l") for f in frames_on_disk], config.height, config.width)
        bar = tqdm(total=len(images) - 2, desc=f"predict poses {int(seq):02d}", unit="frame",
                   disable=not show_progress)
        runs[f"{int(seq):02d}"] = (T_gt, predict_pair_poses(model, params, images, pairs=pairs, progress=bar))
        bar.close()
    return runs


#: What ``eval pose`` writes per sequence under ``out_dir``: ``<name><suffix>``.
TRAJECTORY_FILES = ("_pred.txt", "_pred_tum.txt", "_gt.txt", "_gt_tum.txt", "_trajectory.png")

def _file_poses(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    """The ground-truth and predicted poses ``T_w_c [M, 4, 4]`` of the frames ``pred`` has
    (``trajectory.read_matched``), at least one 5-frame snippet of them."""
    T_gt, T_pred = trajectory.read_matched(pred, gt)
    if len(T_pred) < P.MIN_POSES:
        raise ArgumentError(f"{{pred}}: {len(T_pred)} poses; at least {P.MIN_POSES} are needed (one 5-frame "
                            "snippet)", pred=pred)
    return T_gt, T_pred


#: The pose numbers at the top level of ``eval_pose``'s results: their mean over sequences.
POSE_HEADLINE = ("ate_5_mean", "ate_5_std", "ate_3_mean", "ate_3_std", "ate_rmse", "t_err", "r_err", "t_angle_mean",
                 "rotation_gain")


def pose_headline(sequences: dict[str, dict]) -> dict[str, float]:
    """``POSE_HEADLINE``'s numbers averaged over per-sequence pose results."""
    return {key: float(np.mean([r[key] for r in sequences.values()])) for key in POSE_HEADLINE}


def eval_pose(checkpoint=None, *, data: str = "synthetic", root=None, sequences: Sequence[int] = (9, 10), pred=None,
              gt=None, drives: int = 1, frames: int = 150, pairs: str = "first", out_dir=None, json_path=None,
              show_progress: bool = True, force: bool = False) -> dict:
    """Pose metrics per sequence: a checkpoint's predictions, or a trajectory file ``pred``
    against a ground-truth file ``gt``. Writes trajectories in KITTI and TUM formats and a
    top-view plot under ``out_dir`` when given.

    Trajectory files: KITTI's 12 numbers per line (one pose per frame of ``gt``);
    kitti-odom-eval's and DF-VO's 13 (the frame index first, any increasing subset of
    ``gt``'s frames); or TUM's 8 (``timestamp tx ty tz qx qy qz qw``, with ``gt`` in TUM
    format too: each pose is matched to the ground truth's nearest timestamp, within
    ``trajectory.TUM_MAX_DIFF_S``). With ``data="kitti"`` the ground truth is camera 2's trajectory
    (``KittiOdometry.trajectory``). ``force`` replaces files under ``out_dir`` (or a
    ``json_path``) that sdjax did not write (``sdjax.outputs``); at least ``MIN_POSES``
    poses per sequence, and a ground truth that moves. ``pairs``: how a checkpoint's
    frame pairs are read from its 3-frame stacks (``predict_pair_poses``: ``"first"``,
    ``"second"`` or ``"mean"``).

    Returns:
      ``{"sequences": {name: evaluate_pose's dict}, ...source}`` and, at the top level,
      the means over sequences of the headline numbers.
    """
    if (checkpoint is None) == (pred is None):
        raise ArgumentError("give {checkpoint:name}, or {pred:name} with {gt:name}", checkpoint=checkpoint,
                            pred=pred, gt=gt)
    if pred is not None and gt is None:
        raise ArgumentError("{pred:name} needs {gt:name} (the ground-truth poses)", pred=pred, gt=gt)
    check_pairs(pairs)
    names = ([Path(pred).stem] if pred is not None else [f"synthetic_{k + 1}" for k in range(drives)]
             if data == "synthetic" else [f"{int(s):02d}" for s in sequences])
    outputs = None
    if out_dir:
        outputs = Outputs(out_dir, arg="out_dir", command="eval pose", force=force)
        outputs.claim([f"{n}{suffix}" for n in names for suffix in TRAJECTORY_FILES])
    json_out = json_path and claim_file(json_path, arg="json_path", command="eval pose", force=force,
                                        keep=[pred, gt])
    if pred is not None:
        T_gt, T_pred = _file_poses(pred, gt)
        runs = {Path(pred).stem: (T_gt, P.relative_poses(T_pred))}
        source = {"predictions": str(pred), "gt": str(gt)}
    else:
        _check_data(data)
        run = checkpoint if isinstance(checkpoint, TrainedRun) else TrainedRun.load(checkpoint)
        gather = {"synthetic": _synthetic_poses, "kitti": _kitti_poses}[data]
        runs = gather(run, root=root, sequences=sequences, drives=drives, frames=frames, pairs=pairs,
                      show_progress=show_progress)
        source = ({"data": "synthetic test drives", "drives": drives, "frames": frames} if data == "synthetic"
                  else {"data": "kitti", "root": str(root)})
        source |= {"checkpoint": str(run.checkpoint), "step": run.step, "pairs": pairs}
    results: dict = {"sequences": {}, **source}
    for name, (T_gt, T_rel) in runs.items():
        try:
            r = P.evaluate_pose(T_gt, T_rel)
        except ValueError as e:
            where = "{gt}" if pred is not None else f"{name}'s ground truth"
            raise ArgumentError(f"{where}: {str(e).removeprefix('evaluate_pose: ')}", gt=gt) from None
        aligned = r.pop("trajectory")
        if out_dir:
            out = Path(out_dir)
            r["trajectory_kitti"] = str(trajectory.write_kitti(out / f"{name}_pred.txt", aligned))
            r["trajectory_tum"] = str(trajectory.write_tum(out / f"{name}_pred_tum.txt", aligned))
            trajectory.write_kitti(out / f"{name}_gt.txt", T_gt)
            trajectory.write_tum(out / f"{name}_gt_tum.txt", T_gt)
            r["figure"] = str(trajectory_plot(out / f"{name}_trajectory.png",
                                              {"ground truth": T_gt, "prediction (Sim(3)-aligned)": aligned},
                                              title=f"{name}: ATE {r['ate_rmse']:.2f} m"))
            outputs.record(*(f"{name}{suffix}" for suffix in TRAJECTORY_FILES))
        results["sequences"][name] = r
    results |= pose_headline(results["sequences"])
    results["baselines"] = mean_odom_baselines(runs, _training_motion(run if pred is None else None, data))
    save_json(json_path, results, outputs=json_out or None)
    return results


#: ``eval_pose``'s baselines: each sequence's own mean motion, and the paper's form.
MEAN_ODOM, MEAN_ODOM_PAPER = "Mean Odom.", "Mean Odom. as the paper's"
#: What the paper's form averages on the synthetic world.
TRAINING_MEAN = "the training drives' mean"


def _training_motion(run: TrainedRun | None, data: str):
    """What the paper's Mean Odom. averages for ``eval_pose``'s sequences, and what to call
    it: the run's synthetic training drives (a run trained on the synthetic world, scored
    on it), KITTI 00-08's ground truth (the package's pose files, camera 0: its motion
    differs from camera 2's by the 6 cm lever arm, millimetres a frame) for KITTI's
    sequences; None for a trajectory file or a run scored on a world it did not train on."""
    if run is None:
        return None
    if data == "kitti":
        return "KITTI 00-08's mean", [load_kitti_poses(f"{i:02d}") for i in range(9)]
    if run.config.data.source == "synthetic":
        return TRAINING_MEAN, training_trajectories(run.config)
    return None


def mean_odom_baselines(runs: dict[str, tuple], training=None) -> dict[str, dict]:
    """"Mean Odom." scored on ``runs`` (``name -> (T_gt, pairs)``, as ``eval_pose`` gathers
    them; only ``T_gt`` is read): ``{MEAN_ODOM: ..., MEAN_ODOM_PAPER: ...}``, each
    ``{"over": what the mean is of, "sequences": {name: evaluate_pose's dict}}`` and the
    headline means. The first moves every pair by the sequence's own mean motion, the
    paper's by the mean motion of ``training`` (``(label, trajectories)``; left out where
    None)."""
    forms = {MEAN_ODOM: ("each sequence's own mean", None)}
    if training is not None:
        forms[MEAN_ODOM_PAPER] = training
    out = {}
    for key, (label, over) in forms.items():
        seqs = {}
        for name, (T_gt, _) in runs.items():
            seqs[name] = P.evaluate_pose(T_gt, P.mean_odometry(T_gt, over=over))
            seqs[name].pop("trajectory")
        out[key] = {"over": label, "sequences": seqs} | pose_headline(seqs)
    return out
