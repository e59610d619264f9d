"""``sdjax predict`` and ``sdjax eval`` on a small model trained here, and their bad inputs."""

import dataclasses
import json
import shutil

import cv2
import numpy as np
import pytest

from sdjax.cli import main
from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.data.trajectory import write_kitti
from sdjax.train import Checkpoints, create, load_trained
from tests.train.tiny import LEARNED as CONFIG
from tests.train.tiny import TINY


@pytest.fixture(scope="module")
def trained(trained_tiny):
    return trained_tiny


@pytest.fixture(scope="module")
def test_frames(tmp_path_factory):
    """Three held-out frames at twice the training size, as PNG files, with their labels."""
    folder = tmp_path_factory.mktemp("frames")
    drive = make_split("test", SplitSpec(1, 5, 2 * CONFIG.height, 2 * CONFIG.width))[0]
    (folder / "images").mkdir()
    (folder / "semantics").mkdir()
    frames = [drive.frame(i) for i in (0, 2, 4)]
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / "images" / f"f{i}.png"),
                    cv2.cvtColor((f["rgb"] * 255).round().astype(np.uint8), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "semantics" / f"f{i}.png"), f["semantics"].astype(np.uint8))
    return folder, frames


def _rank_correlation(a, b):
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def test_predict_writes_depth_that_follows_the_ground_truth(trained, test_frames, tmp_path, capsys):
    folder, frames = test_frames
    out = tmp_path / "pred"
    assert main(["predict", str(folder / "images"), "--checkpoint", str(trained), "--semantics",
                 str(folder / "semantics"), "--out", str(out), "--no-progress"]) == 0
    assert "wrote 3 depth maps" in capsys.readouterr().out
    scores = []
    for i, f in enumerate(frames):
        depth = np.load(out / f"f{i}_depth.npy")
        assert depth.shape == f["depth"].shape and depth.dtype == np.float32
        png = cv2.imread(str(out / f"f{i}_depth.png"))
        assert png.shape == (*f["depth"].shape, 3)
        valid = f["depth"] > 0
        scores.append(_rank_correlation(depth[valid], f["depth"][valid]))
    # The same frames through the untrained network, as a floor (it scores about 0).
    from sdjax.models import predict_depths

    model, untrained = create(CONFIG)
    small = [cv2.resize(f[k], (CONFIG.width, CONFIG.height), interpolation=cv2.INTER_NEAREST)
             for f in frames for k in ("rgb", "semantics", "depth")]
    base = predict_depths(model, untrained.params, np.stack(small[0::3]), np.stack(small[1::3]).astype(np.int32))
    floor = [_rank_correlation(b[g > 0], g[g > 0]) for b, g in zip(base, small[2::3])]
    assert min(scores) > 0.2 and min(scores) > max(floor) + 0.15, (scores, floor)


def test_predict_video(trained, test_frames, tmp_path):
    folder, frames = test_frames
    video = tmp_path / "drive.avi"
    H, W = frames[0]["depth"].shape
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for f in frames:
        writer.write(cv2.cvtColor((f["rgb"] * 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
    writer.release()
    sem = tmp_path / "sem"
    sem.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(sem / f"{i:06d}.png"), f["semantics"].astype(np.uint8))
    out = tmp_path / "out"
    assert main(["predict", str(video), "--checkpoint", str(trained), "--semantics", str(sem), "--out", str(out),
                 "--no-progress"]) == 0
    assert sorted(p.name for p in out.glob("*.npy")) == [f"drive_{i:06d}_depth.npy" for i in range(3)]
    # The side-by-side video: each frame beside its depth PNG, at the input's rate.
    _check_side_by_side(out / "drive_depth.mp4", [video_frame for video_frame in _read_video(video)],
                        [out / f"drive_{i:06d}_depth.png" for i in range(3)], fps=10)


def test_predict_video_out_of_an_image_sequence(trained, test_frames, tmp_path, capsys):
    folder, frames = test_frames
    out = tmp_path / "out"
    assert main(["predict", str(folder / "images"), "--checkpoint", str(trained), "--semantics",
                 str(folder / "semantics"), "--out", str(out), "--video-out", "--no-progress"]) == 0
    assert f"wrote {out / 'depth.mp4'} (each frame beside its depth)" in capsys.readouterr().out
    images = [cv2.cvtColor(cv2.imread(str(folder / "images" / f"f{i}.png")), cv2.COLOR_BGR2RGB) for i in range(3)]
    _check_side_by_side(out / "depth.mp4", images, [out / f"f{i}_depth.png" for i in range(3)], fps=10)


def _read_video(path):
    cap, frames = cv2.VideoCapture(str(path)), []
    while True:
        ok, frame = cap.read()
        if not ok:
            cap.release()
            return frames
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))


def _check_side_by_side(path, images, depth_pngs, *, fps):
    cap = cv2.VideoCapture(str(path))
    assert cap.get(cv2.CAP_PROP_FPS) == fps
    cap.release()
    got = _read_video(path)
    assert len(got) == len(images)
    for frame, image, png in zip(got, images, depth_pngs):
        h, w = image.shape[:2]
        assert frame.shape == (h, 2 * w, 3)
        colour = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
        # mp4v is lossy: each half within a few grey levels of what it shows, on average
        # (the other half, or another frame's depth, is tens of levels away).
        assert np.abs(frame[:, :w].astype(float) - image).mean() < 8
        assert np.abs(frame[:, w:].astype(float) - colour).mean() < 8
        assert np.abs(frame[:, w:].astype(float) - image).mean() > 20


def _usage_error(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


def test_predict_bad_inputs(trained, test_frames, tmp_path, capsys):
    folder, _ = test_frames
    images = str(folder / "images")
    err = _usage_error(["predict", images, "--checkpoint", str(trained), "--out", str(tmp_path)], capsys)
    assert "this model has a semantic encoder and needs a semantic map per image: pass --semantics DIR" in err
    err = _usage_error(["predict", images, "--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path)], capsys)
    assert f"--checkpoint {tmp_path / 'nope'}: no such directory" in err
    (tmp_path / "empty").mkdir()
    err = _usage_error(["predict", images, "--checkpoint", str(tmp_path / "empty"), "--out", str(tmp_path)], capsys)
    assert "holds no checkpoint" in err
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"no image here")
    err = _usage_error(["predict", str(bad), "--checkpoint", str(trained), "--semantics", str(folder / "semantics"),
                        "--out", str(tmp_path / "out")], capsys)
    assert f"{bad}: not a readable image" in err
    # Two folders with the same file names: refused before anything is written.
    twin = tmp_path / "twin"
    shutil.copytree(folder / "images", twin)
    err = _usage_error(["predict", images, str(twin), "--checkpoint", str(trained), "--semantics",
                        str(folder / "semantics"), "--out", str(tmp_path / "clash")], capsys)
    assert "would both write f0_depth.npy" in err and not list((tmp_path / "clash").glob("*.npy"))


def test_predict_refuses_images_too_large_to_handle(trained, test_frames, tmp_path, capsys, monkeypatch):
    from sdjax.jobs import predict

    folder, _ = test_frames
    monkeypatch.setattr(predict, "MAX_PIXELS", 100)
    err = _usage_error(["predict", str(folder / "images" / "f0.png"), "--checkpoint", str(trained), "--semantics",
                        str(folder / "semantics"), "--out", str(tmp_path)], capsys)
    assert "f0.png" in err and "more than sdjax predict handles" in err


def test_checkpoint_of_another_model(tmp_path, capsys):
    # The state of one architecture saved with the config of another.
    _, state = create(TINY)
    other = dataclasses.replace(TINY, depth=dataclasses.replace(TINY.depth, semantic_encoder=False))
    ckpt = Checkpoints(tmp_path / "checkpoints", other)
    ckpt.save(state, force=True)
    ckpt.close()
    err = _usage_error(["eval", "depth", "--checkpoint", str(tmp_path), "--no-progress"], capsys)
    assert "does not hold the model its config describes" in err


def test_eval_depth_and_pose_on_synthetic(trained, tmp_path, capsys):
    depth_json, pose_json = tmp_path / "depth.json", tmp_path / "pose.json"
    assert main(["eval", "depth", "--checkpoint", str(trained), "--drives", "1", "--frames", "6", "--json",
                 str(depth_json), "--figure", str(tmp_path / "depth.png"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "| abs_rel |" in out.replace(" abs_rel ", " abs_rel ") and "moving-object pixels" in out
    d = json.loads(depth_json.read_text())
    assert {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "per_class"} <= set(d)
    assert 0 < d["abs_rel"] < 0.5 and d["images"] == 6 and "road" in d["per_class"]
    assert cv2.imread(str(tmp_path / "depth.png")).shape[1] == 4 * CONFIG.width
    assert main(["eval", "pose", "--checkpoint", str(trained), "--frames", "20", "--json", str(pose_json),
                 "--out", str(tmp_path / "traj"), "--no-progress"]) == 0
    p = json.loads(pose_json.read_text())
    assert {"ate_5_mean", "ate_5_std", "ate_3_mean", "ate_3_std", "ate_rmse", "t_err", "r_err"} <= set(p)
    assert np.isfinite(p["ate_5_mean"]) and p["ate_5_mean"] > 0
    assert (tmp_path / "traj" / "synthetic_1_trajectory.png").is_file()
    assert len((tmp_path / "traj" / "synthetic_1_pred.txt").read_text().splitlines()) == 20
    # Beside it, Mean Odom. in both forms: the drive's own mean motion, and the paper's (the
    # run's training drives' mean), as the main job's baselines score them.
    from sdjax.jobs.demo import baselines

    base = baselines(load_trained(trained)[2], depth_drives=1, depth_frames=3, pose_drives=1, pose_frames=20)
    own, paper = p["baselines"]["Mean Odom."], p["baselines"]["Mean Odom. as the paper's"]
    assert own["ate_5_mean"] == pytest.approx(base["pose"]["ate_5_mean"])
    assert paper["ate_5_mean"] == pytest.approx(base["pose_paper"]["ate_5_mean"])
    assert paper["over"] == "the training drives' mean"
    out = capsys.readouterr().out
    assert "Beside the Mean Odom. baselines:" in out
    assert f"| Mean Odom. as the paper's (the training drives' mean) | {paper['ate_5_mean']:.4f}" in out
    # Each pair read as the mean of its two stacks' estimates: recorded, and a different
    # number from the same network (the two readings of an untrained-ish net disagree).
    assert p["pairs"] == "first"
    assert main(["eval", "pose", "--checkpoint", str(trained), "--frames", "20", "--pairs", "mean", "--json",
                 str(tmp_path / "pose_mean.json"), "--no-progress"]) == 0
    m = json.loads((tmp_path / "pose_mean.json").read_text())
    assert m["pairs"] == "mean" and np.isfinite(m["ate_5_mean"]) and m["ate_5_mean"] != p["ate_5_mean"]
    assert m["baselines"]["Mean Odom."]["ate_5_mean"] == pytest.approx(own["ate_5_mean"])


def test_eval_precomputed_predictions(tmp_path, capsys):
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 60, (3, 20, 60)).astype(np.float32)
    np.savez(tmp_path / "gt.npz", data=gt)
    np.save(tmp_path / "disp.npy", 0.5 / gt)  # a perfect prediction up to scale
    out = tmp_path / "d.json"
    assert main(["eval", "depth", "--pred-disps", str(tmp_path / "disp.npy"), "--gt", str(tmp_path / "gt.npz"),
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["abs_rel"] == pytest.approx(0, abs=1e-6)
    np.save(tmp_path / "disp2.npy", 0.5 / gt[:2])
    err = _usage_error(["eval", "depth", "--pred-disps", str(tmp_path / "disp2.npy"), "--gt", str(tmp_path / "gt.npz")],
                       capsys)
    assert "holds 2 predictions but --gt" in err and "holds 3 ground-truth maps" in err
    from sdjax.data.synthetic.world import load_kitti_poses

    T = load_kitti_poses("10")[:120]
    write_kitti(tmp_path / "gt.txt", T)
    pred = T.copy()
    pred[:, :3, 3] *= 0.5
    write_kitti(tmp_path / "pred.txt", pred)
    assert main(["eval", "pose", "--pred", str(tmp_path / "pred.txt"), "--gt", str(tmp_path / "gt.txt"), "--json",
                 str(tmp_path / "p.json")]) == 0
    p = json.loads((tmp_path / "p.json").read_text())
    assert p["ate_5_mean"] == pytest.approx(0, abs=1e-6) and p["ate_rmse"] == pytest.approx(0, abs=1e-5)
    # A trajectory file has no training set: only the sequence's own Mean Odom.
    assert list(p["baselines"]) == ["Mean Odom."] and p["baselines"]["Mean Odom."]["ate_5_mean"] > 0.001
    write_kitti(tmp_path / "short.txt", T[:100])
    err = _usage_error(["eval", "pose", "--pred", str(tmp_path / "short.txt"), "--gt", str(tmp_path / "gt.txt")], capsys)
    assert "has 100 poses but --gt" in err and "has 120" in err


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """Twelve consecutive held-out frames at the training size, as PNG files, with their
    labels and the drive's true trajectory in KITTI's and TUM's formats."""
    from sdjax.data.trajectory import write_tum

    folder = tmp_path_factory.mktemp("sequence")
    drive = make_split("test", SplitSpec(1, 12, CONFIG.height, CONFIG.width))[0]
    (folder / "images").mkdir()
    (folder / "semantics").mkdir()
    for i in range(12):
        f = drive.frame(i)
        cv2.imwrite(str(folder / "images" / f"{i:04d}.png"),
                    cv2.cvtColor((f["rgb"] * 255).round().astype(np.uint8), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "semantics" / f"{i:04d}.png"), f["semantics"].astype(np.uint8))
    T_gt = drive.world.T_w_c[:12].astype(np.float64)
    write_kitti(folder / "gt.txt", T_gt)
    write_tum(folder / "gt_tum.txt", T_gt)
    return folder, T_gt


def test_predict_poses_writes_the_trajectory_that_eval_pose_scores(trained, sequence, tmp_path, capsys):
    from sdjax.data.io import read_image
    from sdjax.evaluation import evaluate_pose
    from sdjax.models import predict_pair_poses

    folder, T_gt = sequence
    out = tmp_path / "pred"
    assert main(["predict", str(folder / "images"), "--poses", "--checkpoint", str(trained), "--semantics",
                 str(folder / "semantics"), "--out", str(out), "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert "wrote 12 depth maps" in said and "trajectory of 12 frames" in said
    T = np.loadtxt(out / "trajectory.txt").reshape(-1, 3, 4)
    assert T.shape == (12, 3, 4) and np.allclose(T[0], np.eye(4)[:3])
    assert (out / "trajectory.png").stat().st_size > 0 and len((out / "trajectory_tum.txt").read_text().splitlines()) == 12
    # The same numbers as the pose network on the same frames, scored directly.
    model, params, _, _ = load_trained(trained)
    images = np.stack([read_image(p) for p in sorted((folder / "images").glob("*.png"))])
    direct = evaluate_pose(T_gt, predict_pair_poses(model, params, images))
    for pred, gt in (("trajectory.txt", "gt.txt"), ("trajectory_tum.txt", "gt_tum.txt")):
        assert main(["eval", "pose", "--pred", str(out / pred), "--gt", str(folder / gt), "--json",
                     str(tmp_path / f"{pred}.json")]) == 0
        scored = json.loads((tmp_path / f"{pred}.json").read_text())
        np.testing.assert_allclose(scored["ate_5_mean"], direct["ate_5_mean"], rtol=1e-5)
        np.testing.assert_allclose(scored["ate_3_mean"], direct["ate_3_mean"], rtol=1e-5)
    capsys.readouterr()


def test_predict_poses_needs_one_sequence_of_three_frames(trained, sequence, test_frames, tmp_path, capsys):
    folder, _ = sequence
    images = sorted((folder / "images").glob("*.png"))
    args = ["--poses", "--checkpoint", str(trained), "--semantics", str(folder / "semantics"), "--no-progress"]
    err = _usage_error(["predict", *map(str, images[:2]), *args, "--out", str(tmp_path / "a")], capsys)
    assert "--poses needs a sequence of at least 3 frames (the pose network sees three at a time); got 2" in err
    err = _usage_error(["predict", str(folder / "images"), str(test_frames[0] / "images"), *args, "--out",
                        str(tmp_path / "b")], capsys)
    assert "--poses chains one sequence" in err and "got 2 inputs" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_predict_pointcloud_through_a_kitti_calibration(trained, test_frames, tmp_path, capsys):
    from sdjax.data.pointcloud import read_ply

    folder, frames = test_frames
    H, W = frames[0]["depth"].shape
    calib = tmp_path / "calib.txt"  # an odometry sequence's calib.txt: P0..P3, 3 x 4 each
    P2 = [0.9 * W, 0, W / 2, 44.0, 0, 0.9 * W, H / 2, 0.2, 0, 0, 1, 0.003]
    calib.write_text("".join(f"P{i}: " + " ".join(map(str, P2)) + "\n" for i in range(4)))
    out = tmp_path / "pc"
    assert main(["predict", str(folder / "images" / "f1.png"), "--checkpoint", str(trained), "--semantics",
                 str(folder / "semantics"), "--out", str(out), "--pointcloud", "--calib", str(calib),
                 "--no-progress"]) == 0
    assert "and point clouds (.ply)" in capsys.readouterr().out
    points, colours, comments = read_ply(out / "f1_points.ply")
    assert f"intrinsics: {calib} (camera 2): fx {0.9 * W:.6g}" in comments[-1]
    assert "the network's own" in comments[1]
    K = np.array(P2).reshape(3, 4)[:, :3]
    uv = points @ K.T
    grid = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
    np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], grid, atol=1e-3)
    np.testing.assert_allclose(points[:, 2].reshape(H, W), np.load(out / "f1_depth.npy"), rtol=1e-6)
    assert colours.shape == (H * W, 3)
    base = ["predict", str(folder / "images"), "--checkpoint", str(trained), "--semantics", str(folder / "semantics"),
            "--out", str(tmp_path / "x")]
    assert "--calib: used only for point clouds" in _usage_error([*base, "--calib", str(calib)], capsys)
    assert "--calib and --fx: give the intrinsics one way" in _usage_error(
        [*base, "--pointcloud", "--calib", str(calib), "--fx", "10"], capsys)
    assert "missing --fy, --cx" in _usage_error([*base, "--pointcloud", "--fx", "10", "--cy", "3"], capsys)
    calib.write_text("K: 1 2 3\n")
    assert "neither `P_rect_02` (KITTI raw) nor `P2` (odometry)" in _usage_error([*base, "--pointcloud", "--calib",
                                                                                  str(calib)], capsys)
    assert not (tmp_path / "x").exists()
