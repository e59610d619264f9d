"""sdjax.jobs.clips: clips read off their folders, their ground truth, and the scoring, on a
synthetic drive exported in KITTI's layouts and on the real clips in ``../shared``."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sdjax.data.errors import DataError
from sdjax.data.synthetic.export import export
from sdjax.evaluation import depth as D
from sdjax.jobs import clips as C
from sdjax.train import build_model
from tests.train.tiny import TINY

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "kitti_real"
MAP_FREE = dataclasses.replace(TINY, data=dataclasses.replace(TINY.data, semantics="none"))
SIZE = (TINY.height, TINY.width)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("kitti")
    summary = export(out, drives=1, frames=7, height=48, width=160, seed=3, show_progress=False)
    raw_folder = Path(summary["raw"][0]).relative_to(out).as_posix()
    sequence = str(int(Path(summary["odometry"][0]).name))
    return {"raw": C.Clip("raw", "raw", out, raw_folder), "odo": C.Clip("odo", "odometry", out, sequence), "out": out}


def test_frames_targets_and_split_follow_the_folder(world, tmp_path):
    clip = world["raw"]
    assert clip.frames() == list(range(7)) and clip.targets() == list(range(1, 6))
    assert clip.lidar_frames() == list(range(7))
    text = clip.write_split(tmp_path / "split" / "train_files.txt").read_text().splitlines()
    assert text == [f"{clip.folder} {f} l" for f in range(1, 6)]
    assert not clip.has_poses() and world["odo"].has_poses()
    with pytest.raises(ValueError, match="no ground-truth poses"):
        clip.trajectory()


def test_ground_truth_is_cached_and_follows_the_scans(world, tmp_path):
    clip = world["raw"]
    cache = tmp_path / "gt.npz"
    gts = C.ground_truth(clip, cache)
    assert len(gts) == 7 and all((g > 0).mean() > 0.01 for g in gts)
    stamp = cache.stat().st_mtime_ns
    assert len(C.ground_truth(clip, cache)) == 7 and cache.stat().st_mtime_ns == stamp  # read, not redone
    # A clip with one scan fewer gets its ground truth again (a stale cache is never used).
    scan = world["out"] / clip.folder / "velodyne_points" / "data" / "0000000003.bin"
    moved = scan.with_suffix(".aside")
    scan.rename(moved)
    try:
        assert len(C.ground_truth(clip, cache)) == 6 and clip.lidar_frames() == [0, 1, 2, 4, 5, 6]
    finally:
        moved.rename(scan)
    with pytest.raises(DataError, match="no frame has both an image and a Velodyne scan"):
        C.ground_truth(world["odo"], tmp_path / "odo.npz")  # the synthetic odometry export has no scans


def test_scores_of_a_model_and_of_the_baselines(world, tmp_path):
    clip = world["raw"]
    gts = C.ground_truth(clip, tmp_path / "gt.npz")
    constant = C.constant_depth(clip, gts, figure=tmp_path / "constant.png")
    want = D.evaluate_depth([np.ones_like(g) for g in gts], gts, crop="garg", scaling="median")
    assert constant["abs_rel"] == pytest.approx(want["abs_rel"]) and 0.1 < constant["abs_rel"] < 1
    assert Path(constant["figure"]).is_file()
    # The row prior of the clip's own LiDAR: the synthetic drive's road and facades vary
    # with the row, so it beats the constant depth; scored as evaluate_depth scores it.
    prior = C.row_prior(clip, gts, gts)
    want = D.evaluate_depth([D.row_prior(gts, g.shape) for g in gts], gts, crop="garg", scaling="median")
    assert prior["abs_rel"] == pytest.approx(want["abs_rel"]) and prior["abs_rel"] < constant["abs_rel"]
    model, params = build_model(MAP_FREE)
    r = C.score_depth(model, params, clip, gts, size=SIZE, figure=tmp_path / "model.png")
    assert r["images"] == 7 and np.isfinite(r["abs_rel"]) and Path(r["figure"]).is_file()
    dual, dual_params = build_model(TINY)
    with pytest.raises(ValueError, match="map-free"):
        C.score_depth(dual, dual_params, clip, gts, size=SIZE)
    odo = world["odo"]
    T = odo.trajectory()
    assert T.shape == (7, 4, 4)
    base = C.mean_odometry(odo)
    assert base["ate_5_mean"] >= 0 and "trajectory" not in base
    pose = C.score_pose(model, params, odo, size=SIZE, figure=tmp_path / "trajectory.png")
    # The untrained pose net (a zero head: no motion) is worse than mean odometry.
    assert pose["ate_5_mean"] > base["ate_5_mean"] and Path(pose["figure"]).is_file()


@pytest.mark.skipif(not REAL.is_dir(), reason=f"no real KITTI clips at {REAL} (../shared is absent)")
def test_the_real_clips(tmp_path):
    clips = C.real_clips(REAL)
    raw, odo = clips["drive_0009"], clips["odometry_04"]
    assert raw.frames() == list(range(51)) == odo.frames() and raw.targets() == list(range(1, 50))
    assert raw.lidar_frames() == [*range(1, 12), 20, 24, 28, 36, 40, 44]  # the folder's README
    assert odo.lidar_frames() == [0, 1, 2, 6, 16, 27, 38, 49]
    T = odo.trajectory()
    steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert T.shape == (51, 4, 4) and 0.5 < np.median(steps) < 2.0  # ~1 m per frame, straight ahead
    gts = C.ground_truth(odo, tmp_path / "odo.npz")
    assert all(g.shape == (370, 1226) and (g > 0).mean() > 0.01 for g in gts)
    # The LiDAR of the odometry layout lies on the road below the horizon, nearer at the bottom.
    g = gts[0]
    bottom, middle = g[330:][g[330:] > 0], g[200:260][g[200:260] > 0]
    assert np.median(bottom) < np.median(middle)
    real = {clip.name: C.ground_truth(clip, tmp_path / f"{clip.name}.npz") for clip in (raw, odo)}
    for clip, other in ((raw, odo), (odo, raw)):
        constant = C.constant_depth(clip, real[clip.name])
        assert 0.25 < constant["abs_rel"] < 0.7
        # Each row's LiDAR depth alone beats one depth everywhere, from the clip's own LiDAR
        # (an oracle of such predictors) and from the other clip's.
        own = C.row_prior(clip, real[clip.name], real[clip.name])
        carried = C.row_prior(clip, real[clip.name], real[other.name])
        assert own["abs_rel"] < 0.8 * constant["abs_rel"] and carried["abs_rel"] < 0.85 * constant["abs_rel"]


@pytest.mark.skipif(not REAL.is_dir(), reason=f"no real KITTI clips at {REAL} (../shared is absent)")
def test_eval_pose_scores_the_real_cut_of_04_as_the_clip_benchmark_does():
    from sdjax.jobs.evaluate import TrainedRun, eval_pose

    model, params = build_model(MAP_FREE)
    run = TrainedRun(Path("untrained"), model, params, MAP_FREE, 0)
    # 51 images of sequence 04's 271 posed frames: scored on their own poses.
    r = eval_pose(run, data="kitti", root=REAL / "odometry", sequences=[4], show_progress=False)
    want = C.score_pose(model, params, C.real_clips(REAL)["odometry_04"], size=SIZE)
    assert r["sequences"]["04"]["frames"] == 51
    assert r["sequences"]["04"]["ate_5_mean"] == pytest.approx(want["ate_5_mean"], rel=1e-9)
    own = r["baselines"]["Mean Odom."]["sequences"]["04"]["ate_5_mean"]
    assert own == pytest.approx(C.mean_odometry(C.real_clips(REAL)["odometry_04"])["ate_5_mean"], rel=1e-9)


def test_eval_pose_refuses_a_sequence_with_a_gap_in_its_images(world, tmp_path):
    import shutil

    from sdjax.errors import ArgumentError
    from sdjax.jobs.evaluate import TrainedRun, eval_pose

    root = tmp_path / "kitti"
    shutil.copytree(world["out"], root)
    seq = world["odo"].folder
    (root / "sequences" / f"{int(seq):02d}" / "image_2" / "000003.png").unlink()
    model, params = build_model(MAP_FREE)
    run = TrainedRun(Path("untrained"), model, params, MAP_FREE, 0)
    with pytest.raises(ArgumentError, match=r"6 images \(frames 0-6\) for 7 poses \(frame 3 missing\); scoring needs "
                                            r"the images of consecutive frames that all have a pose"):
        eval_pose(run, data="kitti", root=root, sequences=[int(seq)], show_progress=False)
    # Images past the last pose: the frames without one are named.
    poses = root / "poses" / f"{int(seq):02d}.txt"
    poses.write_text("\n".join(poses.read_text().splitlines()[:4]) + "\n")
    (root / "sequences" / f"{int(seq):02d}" / "image_2" / "000003.png").write_bytes(
        (root / "sequences" / f"{int(seq):02d}" / "image_2" / "000002.png").read_bytes())
    with pytest.raises(ArgumentError, match=r"7 images \(frames 0-6\) for 4 poses \(frames 4-6 have no pose\)"):
        eval_pose(run, data="kitti", root=root, sequences=[int(seq)], show_progress=False)
