"""Trajectory files, read and written: KITTI's poses (12 numbers per line, a row-major
3x4 ``T_w_c``; 13 with a leading frame index, as kitti-odom-eval and DF-VO write them) and
TUM's (``timestamp tx ty tz qx qy qz qw``, as evo and ORB-SLAM write them).

Every reader checks what it reads (counts, finiteness, rotations, unit quaternions,
increasing frames or timestamps) and names the file and line of the first problem.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from sdjax.data.errors import DataError, read_text
from sdjax.errors import ArgumentError
from sdjax.geometry.se3 import _matrix_to_quaternion

__all__ = ["ROTATION_TOLERANCE", "read_matched", "read_poses", "read_trajectory", "read_tum", "trajectory_format",
           "write_kitti", "write_tum"]

#: How far from orthonormal a pose file's rotation may be (KITTI's files print 6 digits).
ROTATION_TOLERANCE = 1e-3


def read_poses(path) -> np.ndarray:
    """A KITTI pose file (one row-major 3x4 matrix per line) -> ``[N, 4, 4]`` float64."""
    frames, T = read_trajectory(path, frame_index=False)
    return T


def read_trajectory(path, *, frame_index: bool | None = None) -> tuple[np.ndarray | None, np.ndarray]:
    """A trajectory in KITTI's format -> ``(frames [N] int or None, T_w_c [N, 4, 4] float64)``.

    Reads KITTI's 12 numbers per line (every frame, in order: ``frames`` is None) and the
    13 of kitti-odom-eval and DF-VO (the frame index, then the 3x4 matrix; possibly a
    subset of the frames, strictly increasing). ``frame_index=None`` accepts either (the
    same count on every line); True or False requires one. Each rotation is checked.
    """
    path = Path(path)
    rows, frames, width = [], [], None
    allowed = {None: (12, 13), False: (12,), True: (13,)}[frame_index]
    expected = " or ".join(f"{n} numbers" for n in allowed)
    for i, text in enumerate(read_text(path, "pose file").splitlines(), start=1):
        if not text.strip():
            continue
        try:
            values = [float(x) for x in text.split()]
        except ValueError:
            raise DataError(path, f"expected {expected}, got {text.strip()[:80]!r}", line=i) from None
        if len(values) not in allowed or (width is not None and len(values) != width):
            n = width or (allowed[0] if len(allowed) == 1 else None)
            what = {12: "12 numbers (a 3x4 matrix)", 13: "13 numbers (a frame index, then a 3x4 matrix)",
                    None: "12 numbers (a 3x4 matrix) or 13 (a frame index first)"}[n]
            raise DataError(path, f"expected {what}, got {len(values)}", line=i)
        width = len(values)
        if width == 13:
            if values[0] != int(values[0]) or values[0] < 0 or (frames and values[0] <= frames[-1]):
                raise DataError(path, f"frame index {values[0]:g}: expected an integer >= 0, above the line "
                                      "before's", line=i)
            frames.append(int(values[0]))
            values = values[1:]
        if not np.all(np.isfinite(values)):
            raise DataError(path, "pose has a non-finite number (nan or inf)", line=i)
        R = np.asarray(values).reshape(3, 4)[:, :3]
        error = np.abs(R.T @ R - np.eye(3)).max()
        if error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
            raise DataError(path, f"the 3x3 part is not a rotation (|R^T R - I| = {error:.2g}, det {np.linalg.det(R):.3g}; "
                                  f"expected orthonormal within {ROTATION_TOLERANCE}, det +1)", line=i)
        rows.append(values)
    if not rows:
        raise DataError(path, "pose file is empty")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3] = np.asarray(rows).reshape(-1, 3, 4)
    return (np.asarray(frames) if width == 13 else None), T


#: How far from 1 a TUM quaternion's norm may be (files print 6-9 digits).
QUATERNION_TOLERANCE = 1e-3


def _quaternion_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """A trajectory in TUM's format (``timestamp tx ty tz qx qy qz qw`` per line, as evo and
    ORB-SLAM write it; ``#`` lines are comments) -> ``(timestamps [N], T_w_c [N, 4, 4])``.

    Timestamps must increase strictly and each quaternion be of unit norm (within
    ``QUATERNION_TOLERANCE``).
    """
    path = Path(path)
    times, poses = [], []
    for i, text in enumerate(read_text(path, "pose file").splitlines(), start=1):
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        try:
            values = np.array([float(x) for x in text.split()])
        except ValueError:
            raise DataError(path, f"expected 8 numbers (timestamp tx ty tz qx qy qz qw), got {text.strip()[:80]!r}",
                            line=i) from None
        if len(values) != 8:
            raise DataError(path, f"expected 8 numbers (timestamp tx ty tz qx qy qz qw), got {len(values)}", line=i)
        if not np.all(np.isfinite(values)):
            raise DataError(path, "pose has a non-finite number (nan or inf)", line=i)
        if times and values[0] <= times[-1]:
            raise DataError(path, f"timestamp {values[0]:.6f}: expected above the line before's ({times[-1]:.6f})",
                            line=i)
        norm = np.linalg.norm(values[4:])
        if abs(norm - 1) > QUATERNION_TOLERANCE:
            raise DataError(path, f"quaternion norm {norm:.4g}: expected 1 within {QUATERNION_TOLERANCE}", line=i)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _quaternion_xyzw_to_matrix(values[4:]), values[1:4]
        times.append(values[0])
        poses.append(T)
    if not poses:
        raise DataError(path, "pose file is empty")
    return np.asarray(times), np.stack(poses)


def trajectory_format(path) -> str:
    """``"tum"`` (8 numbers on the first pose line) or ``"kitti"`` (anything else: the KITTI
    reader then says what it expected)."""
    path = Path(path)
    for text in read_text(path, "pose file").splitlines():
        if text.strip() and not text.lstrip().startswith("#"):
            return "tum" if len(text.split()) == 8 else "kitti"
    return "kitti"


def write_kitti(path, T_w_c: np.ndarray) -> Path:
    """KITTI pose format: one row-major 3x4 matrix per line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(" ".join(f"{v:.9e}" for v in T[:3].ravel()) + "\n" for T in np.asarray(T_w_c)))
    return path


def _quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """A rotation matrix as a unit quaternion ``(qx, qy, qz, qw)``, ``qw >= 0``."""
    with jax.enable_x64(True):  # the file holds float64 poses
        q = np.asarray(_matrix_to_quaternion(np.asarray(R, np.float64)))
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def write_tum(path, T_w_c: np.ndarray, timestamps=None) -> Path:
    """TUM format: ``timestamp tx ty tz qx qy qz qw`` per line (10 Hz when not given)."""
    T = np.asarray(T_w_c, np.float64)
    times = np.arange(len(T)) * 0.1 if timestamps is None else np.asarray(timestamps)
    q = _quaternion_xyzw(T[:, :3, :3])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{t:.6f} " + " ".join(f"{v:.9f}" for v in (*x[:3, 3], *qq)) + "\n"
                            for t, x, qq in zip(times, T, q)))
    return path


#: The largest time difference at which a TUM pose matches a ground-truth one (evo's default).
TUM_MAX_DIFF_S = 0.01


def read_matched(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    """A predicted trajectory file and its ground truth, in one format (KITTI 12 or 13
    columns against KITTI 12; or TUM against TUM, matched by timestamp as evo does) ->
    ``(T_gt, T_pred)``, the poses ``T_w_c [M, 4, 4]`` of the frames ``pred`` has.

    Mismatches (formats, frame counts, timestamps without a partner) are an
    ``ArgumentError`` naming ``pred`` and ``gt``.
    """
    formats = trajectory_format(pred), trajectory_format(gt)
    if formats[0] != formats[1]:
        raise ArgumentError(f"{{pred}} is in {formats[0].upper()} format but {{gt}} in {formats[1].upper()}; give "
                            "both in one (KITTI poses have no timestamps to match TUM ones by)", pred=pred, gt=gt)
    if formats[0] == "tum":  # match by timestamp, as evo does
        t_pred, T_pred = read_tum(pred)
        t_gt, T_gt = read_tum(gt)
        nearest = np.abs(t_pred[:, None] - t_gt[None, :]).argmin(axis=1)
        far = np.abs(t_gt[nearest] - t_pred) > TUM_MAX_DIFF_S
        if far.any():
            raise ArgumentError(f"{{pred}}: no pose of {{gt}} within {TUM_MAX_DIFF_S} s of timestamp "
                                f"{t_pred[far.argmax()]:.6f} ({int(far.sum())} such)", pred=pred, gt=gt)
        if len(set(nearest)) != len(nearest):
            raise ArgumentError("{pred}: two poses match one pose of {gt} (timestamps closer than the "
                                "ground truth's)", pred=pred, gt=gt)
        frames = nearest
    else:
        frames, T_pred = read_trajectory(pred)
        T_gt = read_poses(gt)
    if frames is not None:  # kitti-odom-eval's 13 columns, or TUM: score against the frames it names
        if frames[-1] >= len(T_gt):
            raise ArgumentError(f"{{pred}} names frame {frames[-1]} but {{gt}} has {len(T_gt)} poses",
                                pred=pred, gt=gt)
        T_gt = T_gt[frames]
    if len(T_pred) != len(T_gt):
        raise ArgumentError(f"{{pred}} has {len(T_pred)} poses but {{gt}} has {len(T_gt)}; one pose per frame "
                            "in both", pred=pred, gt=gt)
    return T_gt, T_pred
