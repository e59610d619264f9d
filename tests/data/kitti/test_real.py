"""The KITTI code on real KITTI files (``../shared/data/kitti_real``; skipped without it).

Real files differ from our synthetic export: calibration files with every camera's
``S/K/D/R/T`` and ``calib_time``/``corner_dist`` lines, 120k-point scans with
reflectance, per-date image sizes (1242x375 raw, 1226x370 odometry 04), odometry
``calib.txt`` with ``P0..P3`` and ``Tr``. KITTI files: CC BY-NC-SA 3.0, Geiger et al.,
IJRR 2013.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from sdjax.config import load_config, override
from sdjax.data.kitti import KittiOdometry, KittiRaw, generate_depth_map, load_velodyne_points
from sdjax.data.pipeline import KittiSource
from sdjax.geometry import scale_intrinsics
from sdjax.jobs import predict_files
from tests.data.conftest import read_calib_independently
from tests.train.tiny import TINY, program

#: The map-free tiny program, which the real runs share (compiled once per suite).
MAP_FREE = program(override(TINY, ["data.semantics=none"]))

REAL = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "kitti_real"
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real KITTI files at {REAL} (../shared is absent)")
DRIVE = "2011_09_26/2011_09_26_drive_0009_sync"


def _split(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "train_files.txt"
    path.write_text("".join(line + "\n" for line in lines))
    return path


def test_raw_calibration_images_and_scans():
    raw = KittiRaw(REAL / "raw")
    cam = read_calib_independently(REAL / "raw" / "2011_09_26" / "calib_cam_to_cam.txt")
    for side, folder in (("l", "image_02"), ("r", "image_03")):
        on_disk = sorted(int(p.stem) for p in (REAL / "raw" / DRIVE / folder / "data").glob("*.png"))
        assert sorted(raw.frames(DRIVE, side)) == on_disk and len(on_disk) >= 11
    assert set(range(1, 12)) <= set(raw.frames(DRIVE, "l")) & set(raw.frames(DRIVE, "r"))
    for side, c in (("l", "02"), ("r", "03")):
        calib = raw.calibration(DRIVE, side)
        np.testing.assert_allclose(calib.K, cam[f"P_rect_{c}"].reshape(3, 4)[:, :3])
        image = cv2.imread(str(raw.image_path(DRIVE, 5, side)))
        assert calib.image_size == image.shape[:2] == (375, 1242)
    points = load_velodyne_points(raw.velodyne_path(DRIVE, 1))
    assert points.shape[1] == 4 and len(points) > 100_000 and 0 <= points[:, 3].min() and points[:, 3].max() <= 1


def test_lidar_ground_truth_matches_an_independent_projection():
    """monodepth2's ``generate_depth_map``, written here from the calibration files."""
    raw = KittiRaw(REAL / "raw")
    cam = read_calib_independently(REAL / "raw" / "2011_09_26" / "calib_cam_to_cam.txt")
    velo2cam = read_calib_independently(REAL / "raw" / "2011_09_26" / "calib_velo_to_cam.txt")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = velo2cam["R"].reshape(3, 3), velo2cam["T"]
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    P = cam["P_rect_02"].reshape(3, 4) @ R_rect @ T
    for frame in (1, 6, 11):
        velo = np.fromfile(raw.velodyne_path(DRIVE, frame), np.float32).reshape(-1, 4).astype(np.float64)
        velo = velo[velo[:, 0] >= 0]
        velo[:, 3] = 1.0
        im = velo @ P.T
        im[:, :2] /= im[:, 2:3]
        im[:, 2] = velo[:, 0]
        u, v = np.round(im[:, 0]).astype(int) - 1, np.round(im[:, 1]).astype(int) - 1
        ok = (u >= 0) & (v >= 0) & (u < 1242) & (v < 375)
        expected = np.zeros((375, 1242))
        order = np.argsort(-im[ok, 2])  # nearest last: it wins the pixel, as monodepth2's duplicate pass
        expected[v[ok][order], u[ok][order]] = im[ok, 2][order]
        got = generate_depth_map(raw.calibration(DRIVE, "l"), load_velodyne_points(raw.velodyne_path(DRIVE, frame)))
        assert got.shape == (375, 1242) and (got > 0).sum() > 10_000
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-5)


def test_raw_and_odometry_snippets_with_k_scaled_to_the_training_size(tmp_path):
    h, w = 96, 320
    raw = KittiSource(REAL / "raw", split=_split(tmp_path, [f"{DRIVE} {f} l" for f in range(2, 11)]), height=h,
                      width=w, semantics=False, flip=False, jitter=False, workers=1)
    images, labels, K = raw.snippet(0)
    assert images.shape == (3, h, w, 3) and (labels == 255).all()
    K0 = KittiRaw(REAL / "raw").calibration(DRIVE, "l").K
    np.testing.assert_allclose(K, scale_intrinsics(K0, w / 1242, h / 375), rtol=1e-6)
    np.testing.assert_allclose(K[0, 2], w / 1242 * (K0[0, 2] + 0.5) - 0.5, rtol=1e-6)  # centres at integers
    odo_root = REAL / "odometry"
    odo = KittiOdometry(odo_root)
    calib = read_calib_independently(odo_root / "sequences" / "04" / "calib.txt")
    np.testing.assert_allclose(odo.calibration("4", "l").K, calib["P2"].reshape(3, 4)[:, :3])
    assert cv2.imread(str(odo.image_path("4", 0, "l"))).shape[:2] == (370, 1226)
    src = KittiSource(odo_root, layout="odometry", split=_split(tmp_path, [f"4 {f} l" for f in range(1, 10)]),
                      height=h, width=w, semantics=False, flip=False, jitter=False, workers=1)
    _, _, K = src.snippet(3)
    np.testing.assert_allclose(K, scale_intrinsics(odo.calibration("4", "l").K, w / 1226, h / 370), rtol=1e-6)


def test_odometry_poses_are_the_whole_sequence():
    T = KittiOdometry(REAL / "odometry").poses("4")
    assert T.shape == (271, 4, 4)  # sequence 04 has 271 frames; times.txt lists them
    assert len((REAL / "odometry" / "sequences" / "04" / "times.txt").read_text().split()) == 271
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-6)
    # Sequence 04 drives straight ahead: about 1 m per frame along +z.
    steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert 0.5 < np.median(steps) < 2.0 and T[-1, 2, 3] > 200



def test_odometry_trajectory_is_camera_2_with_the_lever_arm_of_calib_txt():
    # KITTI's poses are camera 0's; the network sees camera 2. Independently: camera 2's
    # centre in camera 0's frame is -inv(K2) P2[:, 3], camera 2's axes are camera 0's.
    odo = KittiOdometry(REAL / "odometry")
    T_c0 = odo.poses("4")
    T_c2 = odo.trajectory("4", "l")
    P2 = read_calib_independently(REAL / "odometry" / "sequences" / "04" / "calib.txt")["P2"].reshape(3, 4)
    centre = -np.linalg.inv(P2[:, :3]) @ P2[:, 3]
    # About 6 cm to the left; the rectification leaves a few mm in y and z (6 mm here).
    assert -0.07 < centre[0] < -0.05 and np.abs(centre[1:]).max() < 0.01
    np.testing.assert_allclose(T_c2[:, :3, :3], T_c0[:, :3, :3])
    np.testing.assert_allclose(T_c2[:, :3, 3], T_c0[:, :3, 3] + T_c0[:, :3, :3] @ centre, atol=1e-9)

def test_map_free_config_turns_every_semantic_part_off():
    config = load_config("kitti_eigen", ["data.semantics=none"])
    assert not config.depth.semantic_encoder and not config.loss.semantic_mask
    assert "ss" not in config.loss.terms and "road" not in config.loss.terms and "img" in config.loss.terms
    assert "no semantic encoder" in config.map_free_changes()


def _real_config(name: str, tmp_path: Path, root: Path, lines: list[str], *extra: str):
    """A map-free recipe on the real frames with the map-free TINY program: 48 x 160 (KITTI's
    aspect), TINY's widths, batch and learning rate."""
    return load_config(name, ["data.semantics=none", f"data.root={root}", f"data.split={_split(tmp_path, lines)}",
                              "height=48", "width=160", "batch_size=2", "lr=1e-3", "depth.width=0.125", "pose.width=0.125",
                              "runtime.workers=1", "runtime.log_every=1", "runtime.checkpoint_every=1000", "runtime.image_every=1000", *extra])


def test_map_free_training_runs_on_both_real_layouts(tmp_path, capsys):
    from sdjax.train import train

    small = ("steps=2",)
    raw = _real_config("kitti_eigen", tmp_path, REAL / "raw", [f"{DRIVE} {f} l" for f in range(2, 11)], *small)
    assert program(raw) == MAP_FREE
    last = train(raw, tmp_path / "raw_run", show_progress=False)
    assert last["step"] == 2 and np.isfinite(last["loss"]) and "ss" not in last
    # A map-free checkpoint predicts real full-size frames without semantic maps.
    written = predict_files(tmp_path / "raw_run", [KittiRaw(REAL / "raw").image_path(DRIVE, f, "l") for f in (1, 2)],
                            tmp_path / "pred", show_progress=False)
    depth = np.load(written[0])
    assert depth.shape == (375, 1242) and np.all(np.isfinite(depth)) and np.all(depth > 0)
    assert cv2.imread(str(tmp_path / "pred" / "0000000001_depth.png")).shape == (375, 1242, 3)
    odo = _real_config("kitti_odom", tmp_path, REAL / "odometry", [f"4 {f} l" for f in range(1, 10)], *small)
    last = train(odo, tmp_path / "odo_run", show_progress=False)
    assert last["step"] == 2 and np.isfinite(last["loss"])
    assert "data.semantics=none: no semantic encoder" in capsys.readouterr().out


def test_overfitting_the_real_raw_frames_lowers_the_photometric_loss(tmp_path):
    from sdjax.train import train

    config = _real_config("kitti_eigen", tmp_path, REAL / "raw", [f"{DRIVE} {f} l" for f in range(2, 11)],
                          "steps=60", "data.flip=false", "data.color_jitter=false", "seed=0")
    assert program(config) == MAP_FREE
    train(config, tmp_path / "run", show_progress=False)
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    first, last = np.mean([r["img"] for r in rows[:5]]), np.mean([r["img"] for r in rows[-5:]])
    print(f"L_img: first 5 steps {first:.4f}, last 5 {last:.4f}, {100 * (1 - last / first):.0f} % lower")
    assert last < 0.7 * first  # measured: 50 % lower (0.158 -> 0.079) at seed 0; 33 % at 50 steps


def test_lidar_overlay_picture(tmp_path):
    from sdjax.data.kitti import lidar_overlay

    out = lidar_overlay(KittiRaw(REAL / "raw"), DRIVE, 6, tmp_path / "overlay.png")
    picture = cv2.imread(str(out))
    image = cv2.imread(str(KittiRaw(REAL / "raw").image_path(DRIVE, 6, "l")))
    assert picture.shape == image.shape == (375, 1242, 3)
    changed = np.abs(picture.astype(int) - (image * 0.6).astype(int)).sum(-1) > 30
    assert 0.1 < changed[200:].mean() < 0.9 and changed[:100].mean() < 0.02  # points below the horizon, not in the sky
