"""Where KITTI keeps what: the raw layout and the odometry layout behind one interface.

Raw (``KittiRaw``)::

  <root>/<date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt
  <root>/<date>/<date>_drive_<id>_sync/image_02/data/%010d.png   (or .jpg, as monodepth2 users convert)
  <root>/<date>/<date>_drive_<id>_sync/velodyne_points/data/%010d.bin
  <root>/<date>/<date>_drive_<id>_sync/semantic_02/data/%010d.png  (ours: precomputed trainIds)

Odometry (``KittiOdometry``)::

  <root>/sequences/<NN>/image_2/%06d.png, calib.txt (P0..P3, Tr), semantic_2/%06d.png (ours)
  <root>/sequences/<NN>/velodyne/%06d.bin
  <root>/poses/<NN>.txt

Both answer ``image_path``, ``semantic_path``, ``frames`` and ``calibration`` for a split
line's ``(folder, frame, side)``. The semantic maps' location is a pattern relative to the
drive (or sequence) folder, with fields ``{camera}`` (2 or 3) and ``{frame}``.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from sdjax.data.kitti.calib import SIDE_CAMERA, Calibration, odometry_calibration, raw_calibration
from sdjax.data.errors import DataError
from sdjax.data.trajectory import read_poses

IMAGE_EXTENSIONS = (".png", ".jpg")


def _check_pattern(pattern: str) -> str:
    try:
        pattern.format(camera=2, frame=0)
    except (KeyError, IndexError, ValueError) as e:
        raise ValueError(f"semantic pattern {pattern!r}: only the fields {{camera}} and {{frame}} may appear ({e})") from None
    return pattern


class _Layout:
    semantic_pattern: str
    frame_digits: int

    def __init__(self, root, *, semantic_pattern: str | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(self.root, "KITTI root folder not found")
        self.semantic_pattern = _check_pattern(semantic_pattern or self.semantic_pattern)

    def folder_path(self, folder: str) -> Path:
        raise NotImplementedError

    def image_dir(self, folder: str, side: str) -> Path:
        raise NotImplementedError

    @functools.lru_cache(maxsize=None)
    def _listing(self, folder: str, side: str) -> tuple[dict[int, str], str]:
        d = self.image_dir(folder, side)
        if not d.is_dir():
            return {}, ".png"
        found = {}
        for p in d.iterdir():
            if p.suffix.lower() in IMAGE_EXTENSIONS and p.stem.isdigit():
                found.setdefault(int(p.stem), p.name)
        exts = {Path(n).suffix for n in found.values()}
        return found, (exts.pop() if len(exts) == 1 else ".png")

    def frames(self, folder: str, side: str) -> set[int]:
        """The frame numbers with an image on disk."""
        return set(self._listing(folder, side)[0])

    def image_path(self, folder: str, frame: int, side: str) -> Path:
        """The image of a frame; ``.png`` or ``.jpg``, whichever is on disk."""
        names, ext = self._listing(folder, side)
        if frame in names:
            return self.image_dir(folder, side) / names[frame]
        return self.image_dir(folder, side) / f"{frame:0{self.frame_digits}d}{ext}"

    def semantic_path(self, folder: str, frame: int, side: str) -> Path:
        return self.folder_path(folder) / self.semantic_pattern.format(camera=SIDE_CAMERA[side], frame=frame)

    def calibration(self, folder: str, side: str) -> Calibration:
        raise NotImplementedError


class KittiRaw(_Layout):
    """KITTI raw data (``<root>/<date>/<date>_drive_<id>_sync``)."""

    semantic_pattern = "semantic_{camera:02d}/data/{frame:010d}.png"
    frame_digits = 10

    def folder_path(self, folder: str) -> Path:
        return self.root / folder

    def image_dir(self, folder: str, side: str) -> Path:
        return self.root / folder / f"image_{SIDE_CAMERA[side]:02d}" / "data"

    def velodyne_path(self, folder: str, frame: int) -> Path:
        return self.root / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"

    @functools.lru_cache(maxsize=None)
    def calibration(self, folder: str, side: str) -> Calibration:
        """From the calibration files of the drive's day, ``<root>/<date>/``."""
        return raw_calibration(self.root / folder.split("/")[0], SIDE_CAMERA[side])


class KittiOdometry(_Layout):
    """The KITTI odometry benchmark (``<root>/sequences/<NN>``, ``<root>/poses``)."""

    semantic_pattern = "semantic_{camera}/{frame:06d}.png"
    frame_digits = 6

    def folder_path(self, folder: str) -> Path:
        return self.root / "sequences" / f"{int(folder):02d}"

    def image_dir(self, folder: str, side: str) -> Path:
        return self.folder_path(folder) / f"image_{SIDE_CAMERA[side]}"

    def velodyne_path(self, folder: str, frame: int) -> Path:
        """The scan of a frame (``sequences/NN/velodyne/%06d.bin``, KITTI's odometry Velodyne download)."""
        return self.folder_path(folder) / "velodyne" / f"{frame:06d}.bin"

    @functools.lru_cache(maxsize=None)
    def calibration(self, folder: str, side: str) -> Calibration:
        return odometry_calibration(self.folder_path(folder), SIDE_CAMERA[side])

    def poses(self, folder: str) -> np.ndarray:
        """The ground-truth poses ``T_w_c0 [N, 4, 4]`` of a sequence (``poses/NN.txt``), as the
        file has them: KITTI's poses are those of the left grey camera 0."""
        return read_poses(self.root / "poses" / f"{int(folder):02d}.txt")

    def trajectory(self, folder: str, side: str) -> np.ndarray:
        """The ground-truth trajectory ``T_w_c [N, 4, 4]`` of the colour camera of ``side``
        (camera 2 for ``"l"``), in the pose file's world (camera 0 at frame 0).

        The pose network sees camera 2's images, so this is what its motion is scored
        against: ``T_w_c2 = T_w_c0 @ inv(T_c2_c0)``, the lever arm read from ``calib.txt``.
        A camera-0 trajectory differs by about 1 % of the paper's 5-frame ATE on 09 and 10.
        """
        T_c_c0 = self.calibration(folder, side).T_cam_cam0
        return self.poses(folder) @ np.linalg.inv(T_c_c0)


def open_layout(root, layout: str, *, semantic_pattern: str | None = None) -> _Layout:
    """``layout`` is ``"raw"`` or ``"odometry"``."""
    if layout == "raw":
        return KittiRaw(root, semantic_pattern=semantic_pattern)
    if layout == "odometry":
        return KittiOdometry(root, semantic_pattern=semantic_pattern)
    raise ValueError(f"KITTI layout: expected 'raw' or 'odometry', got {layout!r}")
