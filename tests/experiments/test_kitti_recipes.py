"""The KITTI recipes, end to end for a few steps on a synthetic export in KITTI's layouts:
train with the recipe's config, export the ground truth, evaluate depth and pose."""

import json

import pytest

from sdjax.cli import main
from sdjax.data.synthetic.export import export

SMALL = ["steps=2", "batch_size=2", "height=48", "width=160", "depth.width=0.125", "pose.width=0.125",
         "runtime.checkpoint_every=2", "runtime.log_every=1", "runtime.image_every=2"]


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti_recipes")
    export(root, drives=3, frames=7, height=64, width=208, seed=11, show_progress=False)
    return root


def _sets(*items):
    return [a for s in (*SMALL, *items) for a in ("--set", s)]


def test_kitti_eigen_recipe(kitti_root, tmp_path, capsys):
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
    assert d["images"] == 5 and d["crop"] == "garg" and 0 < d["abs_rel"] < 1


def test_kitti_odom_recipe(kitti_root, tmp_path):
    run = tmp_path / "odom"
    assert main(["train", "--config", "kitti_odom", "--workdir", str(run), "--no-progress",
                 *_sets(f"data.root={kitti_root}", f"data.split={kitti_root / 'splits' / 'synthetic_odom'}")]) == 0
    assert json.loads((run / "config.json").read_text())["data"]["layout"] == "odometry"
    assert main(["eval", "pose", "--checkpoint", str(run), "--data", "kitti", "--root", str(kitti_root),
                 "--sequences", "3", "--json", str(tmp_path / "p.json"), "--out", str(tmp_path / "traj"),
                 "--no-progress"]) == 0
    p = json.loads((tmp_path / "p.json").read_text())
    assert list(p["sequences"]) == ["03"] and p["sequences"]["03"]["frames"] == 7 and p["ate_5_mean"] > 0
    assert (tmp_path / "traj" / "03_pred.txt").is_file()
