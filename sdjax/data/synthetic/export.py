"""Write synthetic drives in KITTI's raw and odometry layouts, with a simulated LiDAR.

Raw layout (what monodepth2 and SfMLearner read)::

  <out>/<date>/calib_cam_to_cam.txt            K_0x, D_0x, R_0x, T_0x, S_rect_0x, R_rect_0x, P_rect_0x
  <out>/<date>/calib_velo_to_cam.txt           R, T (LiDAR -> camera 0)
  <out>/<date>/<date>_drive_<id>_sync/image_02/data/%010d.png
  <out>/<date>/<date>_drive_<id>_sync/image_02/timestamps.txt
  <out>/<date>/<date>_drive_<id>_sync/velodyne_points/data/%010d.bin   float32 x y z reflectance
  <out>/<date>/<date>_drive_<id>_sync/semantic_02/data/%010d.png       Cityscapes trainIds (uint8)

Odometry layout::

  <out>/sequences/<NN>/image_2/%06d.png, semantic_2/%06d.png, calib.txt (P0..P3, Tr), times.txt
  <out>/poses/<NN>.txt                         camera-0 poses, 3x4 row-major per line

plus split files in monodepth2's line format under ``<out>/splits/``.

The rig is KITTI's: the rendering camera is camera 2, 6 cm left of the rectified
camera 0 (``P_rect_02 = K [I | (fx * 0.06, 0, 0)]``, ``R_rect_00 = I``); the LiDAR is 8 cm
above and 27 cm behind camera 0 with x forward, y left, z up.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from sdjax.data.synthetic import renderer as R
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.outputs import Outputs

DATE = "2000_01_01"  # a date no real KITTI drive has
CAM2_BASELINE = 0.06  # camera 2 sits this far left of camera 0 (metres): p_c2 = p_c0 + (0.06, 0, 0)
#: LiDAR -> camera 0: axes (x fwd, y left, z up) -> (x right, y down, z fwd), then offset.
R_CAM_VELO = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM_VELO = np.array([0.0, -0.08, -0.27])
#: HDL-64E-like beam elevations (degrees): 32 upper beams 1/3 deg apart, 32 lower 1/2 deg.
ELEVATIONS = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)])
LIDAR_RANGE = 120.0


def drive_name(drive_id: int, date: str = DATE) -> str:
    return f"{date}_drive_{drive_id:04d}_sync"


def _fmt(values) -> str:
    return " ".join(f"{v:.12e}" for v in np.ravel(values))


def rig(K: np.ndarray) -> dict:
    """The four rectified projections, R_rect_00 and T_cam0_velo of the synthetic rig."""
    fx = K[0, 0]
    P = {}
    for cam, baseline in (("00", 0.0), ("01", -0.54), ("02", CAM2_BASELINE), ("03", CAM2_BASELINE - 0.54)):
        P[cam] = np.concatenate([K, np.array([[fx * baseline], [0.0], [0.0]])], axis=1)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_CAM_VELO, T_CAM_VELO
    return {"P_rect": P, "R_rect_00": np.eye(3), "T_cam0_velo": T}


def T_cam2_cam0() -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = CAM2_BASELINE
    return T


def write_calib_cam_to_cam(path: Path, K: np.ndarray, height: int, width: int) -> None:
    r = rig(K)
    lines = ["calib_time: 01-Jan-2000 00:00:00", "corner_dist: 9.950000e-02"]
    for cam in ("00", "01", "02", "03"):
        lines += [
            f"S_{cam}: {_fmt([width, height])}",
            f"K_{cam}: {_fmt(K)}",
            f"D_{cam}: {_fmt(np.zeros(5))}",
            f"R_{cam}: {_fmt(np.eye(3))}",
            f"T_{cam}: {_fmt(r['P_rect'][cam][:, 3] / K[0, 0])}",
            f"S_rect_{cam}: {_fmt([width, height])}",
            f"R_rect_{cam}: {_fmt(r['R_rect_00'])}",
            f"P_rect_{cam}: {_fmt(r['P_rect'][cam])}",
        ]
    path.write_text("\n".join(lines) + "\n")


def write_calib_velo_to_cam(path: Path) -> None:
    path.write_text(
        "calib_time: 01-Jan-2000 00:00:00\n"
        f"R: {_fmt(R_CAM_VELO)}\nT: {_fmt(T_CAM_VELO)}\n"
        "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n"
    )


def lidar_scan(drive: SyntheticDrive, frame: int, *, azimuth_steps: int = 2000) -> np.ndarray:
    """One 360-degree scan: ``[N, 4]`` float32 points ``x y z reflectance`` in the LiDAR
    frame (x forward), every beam that hits a surface within ``LIDAR_RANGE``."""
    T_w_c2 = drive.world.T_w_c[frame].astype(np.float64)
    T_c0_velo = rig(drive.K)["T_cam0_velo"]
    T_w_velo = T_w_c2 @ T_cam2_cam0() @ T_c0_velo
    el = np.deg2rad(ELEVATIONS)[:, None]
    az = np.linspace(-np.pi, np.pi, azimuth_steps, endpoint=False)[None]
    d_velo = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.broadcast_to(np.sin(el), (len(ELEVATIONS), azimuth_steps))], -1)
    d_velo = d_velo.reshape(-1, 3)
    d_world = d_velo @ T_w_velo[:3, :3].T
    origin = np.broadcast_to(T_w_velo[:3, 3], d_world.shape)
    prims = R.gather_prims(drive.world, frame, position=T_w_velo[:3, 3], cull_behind=False)
    hit = R.cast_jit(jnp.asarray(origin, jnp.float32), jnp.asarray(d_world, jnp.float32), prims, drive.world.ground_y)
    t = np.asarray(hit["t"])
    keep = np.isfinite(t) & (t < LIDAR_RANGE)
    points = d_velo[keep] * t[keep, None]
    reflectance = np.asarray(hit["albedo"]).mean(-1)[keep]
    return np.concatenate([points, reflectance[:, None]], axis=1).astype(np.float32)


def _write_png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if image.ndim == 3:
        image = cv2.cvtColor(np.round(np.clip(image, 0, 1) * 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def export_raw(drive: SyntheticDrive, out: Path, drive_id: int, *, lidar: bool = True, progress=None) -> Path:
    """Writes one drive in the raw layout; returns the drive folder."""
    day = out / DATE
    day.mkdir(parents=True, exist_ok=True)
    write_calib_cam_to_cam(day / "calib_cam_to_cam.txt", drive.K, drive.height, drive.width)
    write_calib_velo_to_cam(day / "calib_velo_to_cam.txt")
    folder = day / drive_name(drive_id)
    for i in range(drive.length):
        f = drive.frame(i)
        _write_png(folder / "image_02" / "data" / f"{i:010d}.png", f["rgb"])
        _write_png(folder / "semantic_02" / "data" / f"{i:010d}.png", f["semantics"].astype(np.uint8))
        if lidar:
            velo = folder / "velodyne_points" / "data" / f"{i:010d}.bin"
            velo.parent.mkdir(parents=True, exist_ok=True)
            lidar_scan(drive, i).tofile(velo)
        if progress is not None:
            progress.update(1)
    stamps = [f"2000-01-01 00:00:{i / 10:012.9f}" for i in range(drive.length)]
    (folder / "image_02" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    return folder


def export_odometry(drive: SyntheticDrive, out: Path, sequence: int, *, progress=None) -> Path:
    """Writes one drive as an odometry sequence; returns the sequence folder."""
    seq = out / "sequences" / f"{sequence:02d}"
    r = rig(drive.K)
    lines = [f"P{k}: {_fmt(r['P_rect'][cam])}" for k, cam in enumerate(("00", "01", "02", "03"))]
    lines.append(f"Tr: {_fmt(r['T_cam0_velo'][:3])}")
    seq.mkdir(parents=True, exist_ok=True)
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    (seq / "times.txt").write_text("\n".join(f"{i / 10:.6e}" for i in range(drive.length)) + "\n")
    T_w_c0 = drive.world.T_w_c.astype(np.float64) @ T_cam2_cam0()
    T_w_c0 = np.linalg.inv(T_w_c0[0]) @ T_w_c0  # KITTI's poses start at the identity
    poses = out / "poses" / f"{sequence:02d}.txt"
    poses.parent.mkdir(parents=True, exist_ok=True)
    poses.write_text("\n".join(" ".join(f"{v:.6e}" for v in T[:3].ravel()) for T in T_w_c0) + "\n")
    for i in range(drive.length):
        f = drive.frame(i)
        _write_png(seq / "image_2" / f"{i:06d}.png", f["rgb"])
        _write_png(seq / "semantic_2" / f"{i:06d}.png", f["semantics"].astype(np.uint8))
        if progress is not None:
            progress.update(1)
    return seq


def write_splits(out: Path, drive_ids: list[int], length: int) -> dict[str, Path]:
    """monodepth2-format split files for the exported drives (frames with both neighbours).

    The last drive is the test drive, the one before it (with three or more) the
    validation drive, the rest train; a single drive serves every split.
    """
    n = len(drive_ids)
    test = drive_ids[-1:]
    val = drive_ids[-2:-1] if n >= 3 else test
    train = drive_ids[: -2 if n >= 3 else -1] or drive_ids
    frames = range(1, length - 1)
    raw = lambda ids: [f"{DATE}/{drive_name(d)} {i} l" for d in ids for i in frames]  # noqa: E731
    odom = lambda ids: [f"{d} {i} l" for d in ids for i in frames]  # noqa: E731
    files = {
        "synthetic/train_files.txt": raw(train), "synthetic/val_files.txt": raw(val),
        "synthetic/test_files.txt": [f"{DATE}/{drive_name(d)} {i:010d} l" for d in test for i in frames],
        "synthetic_odom/train_files.txt": odom(train), "synthetic_odom/val_files.txt": odom(val),
    }
    for d in test:
        files[f"synthetic_odom/test_files_{d:02d}.txt"] = [f"{d} {i} l" for i in range(length)]
    written = {}
    for name, lines in files.items():
        path = out / "splits" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(lines) + "\n")
        written[name] = path
    return written


def export(out, *, drives: int, frames: int, height: int, width: int, seed: int, lidar: bool = True,
           odometry: bool = True, show_progress: bool = True, force: bool = False, **drive_kwargs) -> dict:
    """Exports ``drives`` drives of ``frames`` frames (seeds ``seed, seed + 1, ...``).

    ``out`` follows ``sdjax.outputs``' rule, checked before anything is rendered: its
    ``2000_01_01/``, ``splits/``, ``sequences/`` and ``poses/`` are replaced only where sdjax
    wrote them (or with ``force``).

    Returns a summary: the drive folders, the sequence folders, and the split files.
    """
    out = Path(out)
    folders = (DATE, "splits") + (("sequences", "poses") if odometry else ())
    outputs = Outputs(out, arg="out", command="synth export", force=force)
    outputs.claim(folders=folders)
    outputs.record(*folders)
    total = drives * frames * (2 if odometry else 1)
    summary = {"raw": [], "odometry": [], "splits": {}}
    with tqdm(total=total, desc="synth export", unit="frame", disable=not show_progress) as bar:
        ids = []
        for k in range(drives):
            drive = SyntheticDrive(seed + k, frames, height, width, **drive_kwargs)
            ids.append(k + 1)
            summary["raw"].append(str(export_raw(drive, out, k + 1, lidar=lidar, progress=bar)))
            if odometry:
                summary["odometry"].append(str(export_odometry(drive, out, k + 1, progress=bar)))
    summary["splits"] = {k: str(v) for k, v in write_splits(out, ids, frames).items()}
    return summary
