"""KITTI calibration files: ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` (raw) and
``calib.txt`` (odometry), parsed into the matrices the pipeline and the LiDAR projection need."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sdjax.data.errors import DataError, missing

#: Camera numbers of the split files' sides: ``l`` is the left colour camera, ``r`` the right.
SIDE_CAMERA = {"l": 2, "r": 3}


def read_calib_file(path) -> dict[str, np.ndarray]:
    """``key: v1 v2 ...`` lines -> ``{key: float64 array}``.

    Non-numeric values (``calib_time``) are skipped, as in the KITTI devkit; a line without
    a ``:`` or with a value that is neither all numbers nor a date is an error naming the line.
    """
    path = Path(path)
    if not path.is_file():
        raise missing(path, "calibration file")
    out: dict[str, np.ndarray] = {}
    for i, raw in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        if not raw.strip():
            continue
        key, sep, value = raw.partition(":")
        if not sep or not key.strip():
            raise DataError(path, f"expected 'key: numbers', got {raw.strip()[:60]!r}", line=i)
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()], dtype=np.float64)
        except ValueError:
            if key.strip() != "calib_time":
                raise DataError(path, f"`{key.strip()}`: expected numbers, got {value.strip()[:60]!r}", line=i) from None
    return out


def _field(calib: dict, path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in calib:
        raise DataError(path, f"missing `{key}` (expected {int(np.prod(shape))} numbers)")
    value = calib[key]
    if value.size != int(np.prod(shape)):
        raise DataError(path, f"`{key}`: expected {int(np.prod(shape))} numbers, got {value.size}")
    return value.reshape(shape)


@dataclasses.dataclass(frozen=True)
class Calibration:
    """One camera of a KITTI recording, in the rectified frame of camera 0.

    ``K`` and ``P_rect`` belong to the native image size ``image_size = (height, width)``;
    ``R_rect_00`` and ``T_cam0_velo`` are identity-padded to ``[4, 4]``; the odometry
    benchmark has no LiDAR-to-camera rectification (its ``Tr`` already maps to the
    rectified camera 0) so there ``R_rect_00`` is the identity.
    """

    camera: int  # 2 or 3
    K: np.ndarray  # [3, 3]
    P_rect: np.ndarray  # [3, 4]
    R_rect_00: np.ndarray  # [4, 4]
    T_cam0_velo: np.ndarray  # [4, 4]
    image_size: tuple[int, int] | None  # (height, width); None when the file does not say

    @property
    def P_velo_to_image(self) -> np.ndarray:
        """``P_rect @ R_rect_00 @ T_cam0_velo``: LiDAR points to homogeneous pixels."""
        return self.P_rect @ self.R_rect_00 @ self.T_cam0_velo

    @property
    def T_cam_cam0(self) -> np.ndarray:
        """``[4, 4]``: rectified camera 0 -> this camera, ``[I | K^-1 P_rect[:, 3]]``.

        The rectified cameras share camera 0's orientation; ``P_rect = K [I | t]`` holds the
        offset (camera 2 sits about 6 cm left of camera 0: ``t_x = P_rect[0, 3] / fx``).
        """
        T = np.eye(4)
        T[:3, 3] = np.linalg.solve(self.K, self.P_rect[:, 3])
        return T


def _pad(R: np.ndarray, t=None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def raw_calibration(date_dir, camera: int) -> Calibration:
    """The calibration of ``camera`` (2 or 3) of one recording day of KITTI raw."""
    date_dir = Path(date_dir)
    cam_path, velo_path = date_dir / "calib_cam_to_cam.txt", date_dir / "calib_velo_to_cam.txt"
    cam = read_calib_file(cam_path)
    c = f"{camera:02d}"
    P = _field(cam, cam_path, f"P_rect_{c}", (3, 4))
    R_rect = _pad(_field(cam, cam_path, "R_rect_00", (3, 3)))
    size = _field(cam, cam_path, f"S_rect_{c}", (2,))
    velo = read_calib_file(velo_path)
    T = _pad(_field(velo, velo_path, "R", (3, 3)), _field(velo, velo_path, "T", (3,)))
    return Calibration(camera=camera, K=P[:, :3].copy(), P_rect=P, R_rect_00=R_rect, T_cam0_velo=T,
                       image_size=(int(round(size[1])), int(round(size[0]))))


def odometry_calibration(sequence_dir, camera: int) -> Calibration:
    """The calibration of ``camera`` (2 or 3) of one odometry sequence (``calib.txt``)."""
    path = Path(sequence_dir) / "calib.txt"
    calib = read_calib_file(path)
    P = _field(calib, path, f"P{camera}", (3, 4))
    T = np.eye(4)
    if "Tr" in calib:
        T[:3] = _field(calib, path, "Tr", (3, 4))
    return Calibration(camera=camera, K=P[:, :3].copy(), P_rect=P, R_rect_00=np.eye(4), T_cam0_velo=T,
                       image_size=None)


def camera_matrix(path, camera: int = 2) -> np.ndarray:
    """``[3, 3]`` intrinsics of ``camera`` (2 or 3) from one KITTI calibration file: a raw
    recording's ``calib_cam_to_cam.txt`` (``P_rect_0N``) or an odometry sequence's
    ``calib.txt`` (``PN``), whichever ``path`` is, for the native rectified image."""
    path = Path(path)
    calib = read_calib_file(path)
    key = f"P_rect_{camera:02d}" if f"P_rect_{camera:02d}" in calib else f"P{camera}"
    if key not in calib:
        raise DataError(path, f"neither `P_rect_{camera:02d}` (KITTI raw) nor `P{camera}` (odometry): not a KITTI "
                              f"calibration file of camera {camera}")
    return _field(calib, path, key, (3, 4))[:, :3].copy()
