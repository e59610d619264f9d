"""KITTI's annotated depth maps (Uhrig et al., 3DV 2017: ``data_depth_annotated``), the
ground truth of monodepth2's ``eigen_benchmark`` split.

KITTI ships them by drive, split into its own train and val folders::

  <annotated>/train/<date>_drive_<id>_sync/proj_depth/groundtruth/image_02/%010d.png
  <annotated>/val/<date>_drive_<id>_sync/proj_depth/groundtruth/image_02/%010d.png

monodepth2 instead reads them from inside the raw drive folders (the zip's drive folders
moved there)::

  <raw>/<date>/<date>_drive_<id>_sync/proj_depth/groundtruth/image_02/%010d.png

Each map is a 16-bit PNG the size of its image: depth in metres = value / 256, 0 where no
measurement (about a fifth of the pixels). The first and last five frames of a drive have
none (KITTI accumulates 11 scans per map).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from sdjax.data.errors import DataError
from sdjax.data.kitti.calib import SIDE_CAMERA
from sdjax.data.kitti.splits import SplitLine
from sdjax.data.kitti.velodyne import gt_output, save_gt_depths

#: Below the drive folder.
SUBDIR = Path("proj_depth") / "groundtruth"


def annotated_path(line: SplitLine, *, annotated=None, raw=None) -> Path:
    """Where the annotated map of a split line is: under ``annotated`` (KITTI's layout: the
    ``train/`` or ``val/`` folder that holds the drive) or under ``raw`` (monodepth2's)."""
    name = f"image_{SIDE_CAMERA[line.side]:02d}"
    frame = f"{line.frame:010d}.png"
    if annotated is not None:
        drive = line.folder.split("/")[-1]
        candidates = [Path(annotated) / part / drive / SUBDIR / name / frame for part in ("train", "val")]
        return next((p for p in candidates if p.is_file()), candidates[0])
    if raw is None:
        raise ValueError("annotated_path: give `annotated` (data_depth_annotated) or `raw` (the KITTI raw folder)")
    return Path(raw) / line.folder / SUBDIR / name / frame


def read_annotated_depth(path) -> np.ndarray:
    """A 16-bit annotated depth PNG -> ``[H, W]`` float32 metres (0 = no measurement)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "annotated depth map not found (data_depth_annotated, see docs/kitti.md)")
    data = np.frombuffer(path.read_bytes(), np.uint8)
    png = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if png is None:
        raise DataError(path, f"not a readable PNG ({data.size} bytes)")
    if png.dtype != np.uint16 or png.ndim != 2:
        raise DataError(path, f"expected a single-channel 16-bit PNG (depth x 256), got {png.dtype} with shape "
                              f"{png.shape}")
    if not png.any():
        raise DataError(path, "annotated depth map has no measurement (every pixel 0)")
    return png.astype(np.float32) / 256.0


def export_annotated_depths(lines, out, *, annotated=None, raw=None, show_progress: bool = True,
                            force: bool = False) -> Path:
    """``export_gt_depths`` for the annotated maps: every line's map, in order, saved by
    ``save_gt_depths`` with ``kind="annotated"`` (``out`` checked first, as there)."""
    out, outputs = gt_output(out, force=force)
    maps = [read_annotated_depth(annotated_path(line, annotated=annotated, raw=raw))
            for line in tqdm(lines, desc="export gt", unit="frame", disable=not show_progress)]
    return save_gt_depths(out, maps, lines, kind="annotated", outputs=outputs)
