"""The KITTI recipes, end to end for a few steps on a synthetic export in KITTI's layouts:
train with the recipe's config, export the ground truth, evaluate depth and pose."""

import json

import numpy as np
import pytest

from sdjax.cli import main
from sdjax.config import load_config
from sdjax.data.io import read_image, read_labels, resize_image, resize_labels
from sdjax.data.kitti import KittiOdometry, KittiRaw, read_split
from sdjax.evaluation import evaluate_depth, evaluate_pose
from sdjax.jobs import load_gt_depths
from sdjax.models import predict_depths, predict_pair_poses
from sdjax.train import load_trained
from tests.train.tiny import TINY, program

#: The program of tests/train/tiny.py's TINY (compiled once per suite).
SMALL = ["steps=2", "batch_size=2", "lr=1e-3", "height=48", "width=160", "depth.width=0.125", "pose.width=0.125",
         "runtime.checkpoint_every=2", "runtime.log_every=1", "runtime.image_every=2"]


@pytest.fixture
def kitti_root(kitti_export):
    """The suite's synthetic export in KITTI's layouts (tests/conftest.py), read only."""
    return kitti_export[0]


def resize_labels_like(raw, line, cfg):
    return resize_labels(read_labels(raw.semantic_path(line.folder, line.frame, line.side)), cfg.height, cfg.width)


def _sets(*items):
    return [a for s in (*SMALL, *items) for a in ("--set", s)]


def test_kitti_eigen_recipe(kitti_root, tmp_path, capsys):
    assert program(load_config("kitti_eigen", SMALL)) == program(TINY)
    run = tmp_path / "eigen"
    assert main(["train", "--config", "kitti_eigen", "--workdir", str(run), "--no-progress",
                 *_sets(f"data.root={kitti_root}", f"data.split={kitti_root / 'splits' / 'synthetic'}")]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["data"]["source"] == "kitti" and config["data"]["split"].endswith("synthetic")
    test_split = kitti_root / "splits" / "synthetic" / "test_files.txt"
    assert main(["kitti", "export-gt", "--root", str(kitti_root), "--split", str(test_split), "--out",
                 str(tmp_path / "gt.npz"), "--no-progress"]) == 0
    assert main(["eval", "depth", "--checkpoint", str(run), "--data", "kitti", "--root", str(kitti_root), "--split",
                 str(test_split), "--gt", str(tmp_path / "gt.npz"), "--json", str(tmp_path / "d.json"),
                 "--no-progress"]) == 0
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["images"] == 5 and d["crop"] == "garg" and d["scaling"] == "median"
    # The command's numbers are the recipe's protocol applied to this checkpoint's own
    # predictions of the split's frames, in the split's order (computed here without it).
    model, params, cfg, _ = load_trained(run)
    raw = KittiRaw(kitti_root)
    images = [resize_image(read_image(raw.image_path(l.folder, l.frame, l.side)), cfg.height, cfg.width)
              for l in read_split(test_split, "test")]
    semantics = [resize_labels_like(raw, l, cfg) for l in read_split(test_split, "test")]
    preds = predict_depths(model, params, np.stack(images), np.stack(semantics))
    want = evaluate_depth(list(preds), load_gt_depths(tmp_path / "gt.npz"), crop="garg", scaling="median")
    for key in ("abs_rel", "sq_rel", "rmse", "a1"):
        assert d[key] == pytest.approx(want[key], rel=1e-6), key


def test_kitti_odom_recipe(kitti_root, tmp_path):
    run = tmp_path / "odom"
    assert main(["train", "--config", "kitti_odom", "--workdir", str(run), "--no-progress",
                 *_sets(f"data.root={kitti_root}", f"data.split={kitti_root / 'splits' / 'synthetic_odom'}")]) == 0
    assert json.loads((run / "config.json").read_text())["data"]["layout"] == "odometry"
    assert main(["eval", "pose", "--checkpoint", str(run), "--data", "kitti", "--root", str(kitti_root),
                 "--sequences", "3", "--json", str(tmp_path / "p.json"), "--out", str(tmp_path / "traj"),
                 "--no-progress"]) == 0
    p = json.loads((tmp_path / "p.json").read_text())
    assert list(p["sequences"]) == ["03"] and p["sequences"]["03"]["frames"] == 7
    # The numbers are the paper's metrics of this checkpoint's pose net on camera 2's frames
    # against camera 2's trajectory (computed here without the command).
    model, params, cfg, _ = load_trained(run)
    odo = KittiOdometry(kitti_root)
    frames = sorted(odo.frames("3", "l"))
    images = np.stack([resize_image(read_image(odo.image_path("3", f, "l")), cfg.height, cfg.width) for f in frames])
    want = evaluate_pose(odo.trajectory("3", "l"), predict_pair_poses(model, params, images))
    for key in ("ate_5_mean", "ate_3_mean", "ate_rmse"):
        assert p[key] == pytest.approx(want[key], rel=1e-6), key
    assert (tmp_path / "traj" / "03_pred.txt").is_file()
    # Mean Odom. beside it: the sequence's own mean motion, and the paper's, KITTI 00-08's
    # (the package's real poses, whatever this export's trajectory is).
    from sdjax.data.synthetic.world import load_kitti_poses
    from sdjax.evaluation import mean_odometry

    T_gt = odo.trajectory("3", "l")
    paper = evaluate_pose(T_gt, mean_odometry(T_gt, over=[load_kitti_poses(f"{i:02d}") for i in range(9)]))
    assert p["baselines"]["Mean Odom. as the paper's"]["over"] == "KITTI 00-08's mean"
    assert p["baselines"]["Mean Odom. as the paper's"]["ate_5_mean"] == pytest.approx(paper["ate_5_mean"], rel=1e-9)
    assert p["baselines"]["Mean Odom."]["ate_5_mean"] == pytest.approx(
        evaluate_pose(T_gt, mean_odometry(T_gt))["ate_5_mean"], rel=1e-9)
