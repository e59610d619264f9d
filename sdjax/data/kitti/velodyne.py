"""LiDAR ground truth: velodyne scans projected into camera 2 or 3, as monodepth2 does.

``generate_depth_map`` follows monodepth2's ``kitti_utils.generate_depth_map`` (itself
SfMLearner's): points are mapped to pixels with ``P_rect @ R_rect_00 @ T_cam0_velo``;
points behind the LiDAR (``x < 0``) are dropped, and so (here) are the few in front of
the LiDAR but behind the camera; pixel coordinates are rounded and then shifted by one
(``round(u) - 1``, a relic of the KITTI devkit's 1-based MATLAB indexing that every
published Eigen-split number includes, so it is the default; ``pixel="centre"`` puts a
point on the pixel whose centre is nearest, our convention elsewhere); where several
points land on one pixel the nearest is kept.

Which depth: ``depth="lidar_x"`` (the default, what monodepth2's ``export_gt_depth.py``
and SfMLearner's evaluation store, ``vel_depth=True``) is the point's forward distance in
the LiDAR frame; ``depth="camera_z"`` is its depth along the camera's optical axis, what
the networks predict. On KITTI the two differ by the LiDAR's 27 cm offset behind the
camera (a bias of 1-3 % at 10-30 m that median scaling mostly absorbs). We default to
``lidar_x`` so our numbers compare with the paper's Table 1 and its peers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from sdjax.data.kitti.calib import Calibration
from sdjax.data.io import read_image
from sdjax.visual import depth_overlay, write_rgb
from sdjax.data.errors import DataError, missing
from sdjax.outputs import Outputs, claim_file

DEPTHS = ("lidar_x", "camera_z")
PIXELS = ("kitti", "centre")


def load_velodyne_points(path) -> np.ndarray:
    """A KITTI ``.bin`` scan -> ``[N, 4]`` float32 ``x y z reflectance`` (LiDAR frame)."""
    path = Path(path)
    if not path.is_file():
        raise missing(path, "velodyne scan")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size == 0:
        raise DataError(path, "empty velodyne scan (0 points): a scan always has points; truncated copy?")
    if raw.size % 4:
        raise DataError(path, f"expected float32 quadruples (x, y, z, reflectance), got {raw.size} floats")
    return raw.reshape(-1, 4)


def generate_depth_map(calib: Calibration, points: np.ndarray, *, image_size: tuple[int, int] | None = None,
                       depth: str = "lidar_x", pixel: str = "kitti") -> np.ndarray:
    """A sparse ``[H, W]`` float32 depth map (0 where no point lands) from one scan.

    Args:
      calib: the camera's calibration (``P_rect``, ``R_rect_00``, ``T_cam0_velo``).
      points: ``[N, 3+]`` LiDAR points (x forward, y left, z up).
      image_size: ``(H, W)``; default ``calib.image_size`` (``S_rect`` of the raw calibration).
      depth: ``"lidar_x"`` or ``"camera_z"`` (see the module docstring).
      pixel: ``"kitti"`` (``round(u) - 1``, monodepth2) or ``"centre"`` (``round(u)``).
    """
    if depth not in DEPTHS:
        raise ValueError(f"generate_depth_map: depth must be one of {DEPTHS}, got {depth!r}")
    if pixel not in PIXELS:
        raise ValueError(f"generate_depth_map: pixel must be one of {PIXELS}, got {pixel!r}")
    size = image_size or calib.image_size
    if size is None:
        raise ValueError("generate_depth_map: image_size is needed (this calibration does not give one)")
    H, W = size
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"generate_depth_map: points must have shape [N, 3+], got {points.shape}")
    velo = points[points[:, 0] >= 0, :3]
    homo = np.concatenate([velo, np.ones((len(velo), 1))], axis=1)
    im = homo @ calib.P_velo_to_image.T
    front = im[:, 2] > 0  # the third row of P_rect is (0, 0, 1, t_z): im[:, 2] is the camera's z
    im, velo = im[front], velo[front]
    uv = im[:, :2] / im[:, 2:3]
    value = velo[:, 0] if depth == "lidar_x" else im[:, 2]
    shift = 1 if pixel == "kitti" else 0
    u = np.round(uv[:, 0]).astype(np.int64) - shift
    v = np.round(uv[:, 1]).astype(np.int64) - shift
    ok = (u >= 0) & (v >= 0) & (u < W) & (v < H)
    out = np.full((H, W), np.inf)
    np.minimum.at(out, (v[ok], u[ok]), value[ok])
    out[~np.isfinite(out) | (out < 0)] = 0.0
    return out.astype(np.float32)


def lidar_overlay(layout, folder: str, frame: int, out, *, side: str = "l", force: bool = False) -> Path:
    """Writes the LiDAR scan of one frame (raw or odometry layout) drawn over its image (``round(u)``, the
    camera's z: where each point really falls) as ``out`` (PNG); returns the path."""
    if not hasattr(layout, "velodyne_path"):
        raise ValueError("overlay: the LiDAR picture needs a KITTI layout with Velodyne scans (raw or odometry)")
    outputs = claim_file(out, arg="out", command="kitti overlay", force=force)
    image = read_image(layout.image_path(folder, frame, side))
    calib = layout.calibration(folder, side)
    depth = generate_depth_map(calib, load_velodyne_points(layout.velodyne_path(folder, frame)),
                               image_size=image.shape[:2], depth="camera_z", pixel="centre")
    written = write_rgb(out, depth_overlay(image, depth))
    outputs.record(Path(out).name)
    return written


def export_gt_depths(layout, lines, out, *, depth: str = "lidar_x", pixel: str = "kitti",
                     show_progress: bool = True, force: bool = False) -> Path:
    """Ground truth for every line of a split, in order, saved like monodepth2's
    ``export_gt_depth.py``: ``np.savez_compressed(out, data=...)`` (an object array when the
    sizes differ), plus ``files`` (the split lines) for provenance.

    Uses camera 2 for every line, as monodepth2 does for the Eigen split. ``layout`` is
    ``KittiRaw`` or ``KittiOdometry`` (whose ``calib.txt`` gives no image size: the size
    of the line's image is used). ``out`` follows ``sdjax.outputs``' rule (checked first):
    a file there that sdjax did not write is replaced only with ``force``.
    """
    if not hasattr(layout, "velodyne_path"):
        raise ValueError("export-gt: LiDAR ground truth needs a KITTI layout with Velodyne scans (raw or odometry)")
    out, outputs = gt_output(out, force=force)
    maps = []
    for line in tqdm(lines, desc="export gt", unit="frame", disable=not show_progress):
        velo = layout.velodyne_path(line.folder, line.frame)
        if not velo.is_file():
            raise DataError(velo, f"velodyne scan of split line {line.where} not found")
        calib = layout.calibration(line.folder, "l")
        size = calib.image_size or read_image(layout.image_path(line.folder, line.frame, "l")).shape[:2]
        maps.append(generate_depth_map(calib, load_velodyne_points(velo), image_size=size, depth=depth, pixel=pixel))
    return save_gt_depths(out, maps, lines, kind="lidar", outputs=outputs)


def _npz(out) -> Path:
    """``out`` as numpy will name it: ``.npz`` appended when missing (said, not left implicit)."""
    out = Path(out)
    return out if out.suffix == ".npz" else out.with_name(out.name + ".npz")


def gt_output(out, *, force: bool = False) -> tuple[Path, Outputs]:
    """The ``.npz`` path a ground-truth export writes (the suffix added, as numpy would),
    claimed before anything is computed (``sdjax.outputs.claim_file``)."""
    out = _npz(out)
    return out, claim_file(out, arg="out", command="kitti export-gt", force=force)


#: What a ground-truth file holds (its ``kind``): projected LiDAR scans, or KITTI's
#: annotated maps (``sdjax.data.kitti.annotated``), which are scored without the Garg crop.
GT_KINDS = ("lidar", "annotated")


def save_gt_depths(out, maps, lines, *, kind: str, outputs: Outputs | None = None) -> Path:
    """``np.savez_compressed(out, data=..., files=..., kind=...)``: the maps in the split's
    order (an object array when their sizes differ, as monodepth2's), the split lines for
    provenance, and ``kind`` (``GT_KINDS``). Returns the path written (``.npz`` added),
    recorded in ``outputs`` (``gt_output``'s) when given."""
    if kind not in GT_KINDS:
        raise ValueError(f"save_gt_depths: kind must be one of {GT_KINDS}, got {kind!r}")
    if len({m.shape for m in maps}) == 1:
        data = np.stack(maps)
    else:
        data = np.empty(len(maps), dtype=object)
        data[:] = maps
    out = _npz(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, data=data, files=np.array([f"{l.folder} {l.frame} {l.side}" for l in lines]),
                        kind=np.array(kind))
    if outputs is not None:
        outputs.record(out.name)
    return out
