"""Short real KITTI clips: their frames, ground truth and how a model scores on them.

A ``Clip`` is a run of consecutive camera-2 frames of one KITTI drive, in KITTI's raw or
odometry layout, with Velodyne scans for some of its frames and, for an odometry
sequence, the ground-truth poses. Everything is read off the folder: the frames with an
image, the targets of 3-frame snippets (both neighbours on disk), the frames with a scan.

Scoring follows the paper's protocols on what the clip has:

* depth (``score_depth``): the Eigen protocol of SfMLearner and monodepth2 on the clip's
  LiDAR frames: ground truth projected from the scans (``export_gt_depths``), the Garg
  crop, depth in (1e-3, 80) m, per-image median scaling;
* pose (``score_pose``): SfMLearner's 5- and 3-frame snippet ATE and the chained,
  Sim(3)-aligned trajectory against camera 2's ground truth over the clip's frames
  (KITTI's t_err/r_err need 100 m of trajectory: ``nan`` on a 50-frame clip).

``constant_depth`` and ``mean_odometry`` are the two trivial baselines, scored alike;
``row_prior`` a third for depth: each image row's typical LiDAR depth, nothing else.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from sdjax.data.errors import DataError
from sdjax.data.io import read_image
from sdjax.data.kitti import SplitLine, export_gt_depths, open_layout
from sdjax.evaluation import depth as D
from sdjax.evaluation import pose as P
from sdjax.evaluation.figures import lidar_error_strip, trajectory_plot
from sdjax.jobs.evaluate import LazyFrames, load_gt_depths
from sdjax.models import predict_depths, predict_pair_poses


@dataclasses.dataclass(frozen=True)
class Clip:
    """One clip: ``layout`` ("raw" or "odometry") under ``root``, the drive or sequence
    ``folder`` as a split line names it (``2011_09_26/2011_09_26_drive_0009_sync``, ``4``)."""

    name: str
    layout: str
    root: Path
    folder: str

    def open(self):
        """The clip's KITTI layout (one per clip: its folder listings and calibration are read once)."""
        return self._layout

    @functools.cached_property
    def _layout(self):
        return open_layout(self.root, self.layout)

    def frames(self) -> list[int]:
        """Camera-2 frames with an image on disk, in order."""
        frames = sorted(self.open().frames(self.folder, "l"))
        if len(frames) < 3:
            raise DataError(self.open().image_dir(self.folder, "l"), f"clip {self.name}: {len(frames)} camera-2 "
                            "images; a clip needs at least 3 consecutive frames")
        return frames

    def targets(self) -> list[int]:
        """Frames whose both neighbours are on disk: the targets of training snippets."""
        have = set(self.frames())
        return [f for f in sorted(have) if f - 1 in have and f + 1 in have]

    def lidar_frames(self) -> list[int]:
        """Frames with both an image and a Velodyne scan: where depth is scored."""
        layout = self.open()
        return [f for f in self.frames() if layout.velodyne_path(self.folder, f).is_file()]

    def lines(self, frames) -> list[SplitLine]:
        return [SplitLine(self.folder, int(f), "l", source=f"clip {self.name}", line=i + 1)
                for i, f in enumerate(frames)]

    def write_split(self, path) -> Path:
        """A monodepth2-format split file of the clip's snippet targets (``train_files.txt``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(f"{self.folder} {f} l\n" for f in self.targets()))
        return path

    def has_poses(self) -> bool:
        return self.layout == "odometry" and (self.root / "poses" / f"{int(self.folder):02d}.txt").is_file()

    def trajectory(self) -> np.ndarray:
        """Camera 2's ground-truth ``T_w_c [N, 4, 4]`` at ``frames()`` (odometry clips)."""
        if not self.has_poses():
            raise ValueError(f"clip {self.name}: no ground-truth poses (an odometry sequence with poses/NN.txt)")
        frames = self.frames()
        if frames != list(range(frames[0], frames[-1] + 1)):
            raise DataError(self.open().image_dir(self.folder, "l"), f"clip {self.name}: frames are not consecutive")
        T = self.open().trajectory(self.folder, "l")
        if frames[-1] >= len(T):
            raise DataError(self.root / "poses", f"clip {self.name}: frame {frames[-1]} has no pose ({len(T)} poses)")
        return T[frames[0]:frames[-1] + 1]


def real_clips(kitti_real) -> dict[str, Clip]:
    """The two clips of the real-KITTI folder (``shared/data/kitti_real``, see its README):
    raw drive 0009 (city, ~1.1 m/frame by its OXTS records, not the README's ~10 km/h) and
    odometry sequence 04 (a straight road, ~1.35 m/frame)."""
    root = Path(kitti_real)
    if not root.is_dir():
        raise DataError(root, "real KITTI folder not found")
    return {"drive_0009": Clip("drive_0009", "raw", root / "raw", "2011_09_26/2011_09_26_drive_0009_sync"),
            "odometry_04": Clip("odometry_04", "odometry", root / "odometry", "4")}


def ground_truth(clip: Clip, cache) -> list[np.ndarray]:
    """The LiDAR depth maps of ``clip.lidar_frames()`` (monodepth2's ``generate_depth_map``),
    computed once into the ``.npz`` ``cache`` and read from it after."""
    cache = Path(cache)
    frames = clip.lidar_frames()
    if not frames:
        raise DataError(clip.open().folder_path(clip.folder),
                        f"clip {clip.name}: no frame has both an image and a Velodyne scan; depth cannot be scored")
    if cache.is_file():
        with np.load(cache, allow_pickle=True) as f:
            stored = [int(x.split()[1]) for x in f["files"]]
        if stored == frames:
            return load_gt_depths(cache)
    export_gt_depths(clip.open(), clip.lines(frames), cache, show_progress=False)
    return load_gt_depths(cache)


def _images(clip: Clip, frames, height: int, width: int) -> LazyFrames:
    layout = clip.open()
    return LazyFrames([layout.image_path(clip.folder, f, "l") for f in frames], height, width)


def _check_map_free(model) -> None:
    if model.depth_config.semantic_encoder:
        raise ValueError("real clips have no semantic maps: score a map-free model (data.semantics=none)")


def score_depth(model, params, clip: Clip, gts, *, size: tuple[int, int], figure=None) -> dict:
    """Eigen metrics of ``model`` on the clip's LiDAR frames (``gts`` from ``ground_truth``),
    the frames resized to ``size`` (height, width: the training run's); with ``figure``, a
    picture of up to 3 frames (image, prediction, LiDAR error on the image)."""
    _check_map_free(model)
    frames = clip.lidar_frames()
    images = _images(clip, frames, *size)
    preds = list(predict_depths(model, params, images))
    results = D.evaluate_depth(preds, gts, crop="garg", scaling="median")
    if figure:
        results["figure"] = str(_figure(figure, clip, frames, preds, gts))
    return results


def constant_depth(clip: Clip, gts, *, figure=None) -> dict:
    """The trivial baseline: one depth everywhere, median-scaled like a model."""
    return _score_fixed(clip, [np.ones_like(g) for g in gts], gts, figure)


def row_prior(clip: Clip, gts, profile_gts, *, figure=None) -> dict:
    """The ground plane's profile as a baseline: on every LiDAR frame of ``clip`` (``gts``)
    the depth map whose row is the median LiDAR depth of that band of the image in
    ``profile_gts`` (``sdjax.evaluation.depth.row_prior``), median-scaled like a model.
    ``profile_gts`` the clip's own ``gts``: an oracle for predictors that only know each
    row's depth; another clip's: that clip's road profile carried over."""
    priors = {shape: D.row_prior(profile_gts, shape) for shape in {np.shape(g) for g in gts}}
    return _score_fixed(clip, [priors[np.shape(g)] for g in gts], gts, figure)


def _score_fixed(clip: Clip, preds, gts, figure) -> dict:
    results = D.evaluate_depth(preds, gts, crop="garg", scaling="median")
    if figure:
        results["figure"] = str(_figure(figure, clip, clip.lidar_frames(), preds, gts))
    return results


def _figure(path, clip: Clip, frames, preds, gts) -> Path:
    picks = np.linspace(0, len(frames) - 1, min(3, len(frames))).round().astype(int)
    ratios = D.scale_ratios(preds, gts, crop="garg", scaling="median")
    layout = clip.open()
    rows = [(read_image(layout.image_path(clip.folder, frames[i], "l")),
             D.resize_to(np.asarray(preds[i], np.float64), gts[i].shape) * ratios[i], gts[i]) for i in picks]
    return lidar_error_strip(path, rows)


def score_pose(model, params, clip: Clip, *, size: tuple[int, int], figure=None) -> dict:
    """Snippet and trajectory ATE of ``model``'s pose net over the clip (``evaluate_pose``),
    the frames resized to ``size`` (height, width); with ``figure``, a top view of the
    aligned prediction against the ground truth."""
    T_gt = clip.trajectory()
    pairs = predict_pair_poses(model, params, _images(clip, clip.frames(), *size))
    results = P.evaluate_pose(T_gt, pairs)
    trajectory = results.pop("trajectory")
    if figure:
        results["figure"] = str(trajectory_plot(
            figure, {"ground truth": T_gt, "prediction (Sim(3)-aligned)": trajectory},
            title=f"{clip.name}: 5-frame ATE {results['ate_5_mean']:.3f} m, trajectory ATE {results['ate_rmse']:.2f} m"))
    return results


def mean_odometry(clip: Clip) -> dict:
    """The "Mean Odom." baseline on the clip: every step the clip's own mean true motion
    (``sdjax.evaluation.mean_odometry``'s default)."""
    T_gt = clip.trajectory()
    results = P.evaluate_pose(T_gt, P.mean_odometry(T_gt))
    results.pop("trajectory")
    return results

