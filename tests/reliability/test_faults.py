"""Bad input and faults (issue 17): each case errors clearly, naming the file or field, or
works; none loses data or passes silently with a wrong result."""

import subprocess
import sys
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest

from sdjax.config import override
from sdjax.cli import main
from sdjax.data.errors import DataError
from sdjax.data.io import read_image
from sdjax.data.kitti import convert_labels
from sdjax.data.trajectory import read_poses, write_kitti
from sdjax.errors import ArgumentError
from sdjax.jobs import eval_depth, eval_pose
from sdjax.jobs.evaluate import load_disparities
from sdjax.jobs.predict import _check_unique_names
from sdjax.train import train
from sdjax.train.loop import _rewrite_metrics, _workdir_lock
from tests.train.tiny import TINY

ROOT = Path(__file__).resolve().parents[2]


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "sdjax", *map(str, argv)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)


# --- data lost ----------------------------------------------------------------------------

def test_predict_refuses_two_inputs_that_would_write_the_same_file(tmp_path):
    a, b = Path("d1/0001.png"), Path("d2/0001.png")
    with pytest.raises(ArgumentError, match=r"d1/0001.png and d2/0001.png would both write 0001_depth.npy"):
        _check_unique_names([("0001", a, None), ("0001", b, None)])
    _check_unique_names([("0001", a, None), ("0002", b, None)])  # distinct names are fine


def test_convert_labels_refuses_to_convert_in_place_or_into_its_input(tmp_path):
    src = tmp_path / "labels"
    src.mkdir()
    cv2.imwrite(str(src / "a.png"), np.array([[7, 26]], np.uint8))
    for out in (src, src / "converted"):
        with pytest.raises(ArgumentError, match="is or lies inside"):
            convert_labels(src, out, show_progress=False)
    np.testing.assert_array_equal(cv2.imread(str(src / "a.png"), cv2.IMREAD_UNCHANGED), [[7, 26]])
    convert_labels(src, tmp_path / "train", show_progress=False)
    with pytest.raises(ArgumentError, match="look like trainIds already"):
        convert_labels(tmp_path / "train", tmp_path / "again", show_progress=False)
    assert not (tmp_path / "again").exists()


def test_a_second_training_run_on_the_same_workdir_is_refused(tmp_path):
    with _workdir_lock(tmp_path):
        with pytest.raises(ArgumentError, match=r"is in use by another training run \(pid \d+"):
            train(TINY, tmp_path, show_progress=False)
    assert not (tmp_path / "checkpoints").exists()


# --- silently wrong -----------------------------------------------------------------------

GT = [np.full((20, 60), 10.0, np.float32)] * 2


@pytest.mark.parametrize("name,disps,match", [
    ("zeros", np.zeros((2, 20, 60)), r"2 of 2 maps have values <= 0"),
    ("negative", -np.ones((2, 20, 60)), "<= 0"),
    ("partly negative", np.concatenate([np.ones((1, 20, 60)), -np.ones((1, 20, 60))]), r"1 of 2 .* map 1"),
    ("bool", np.ones((2, 20, 60), bool), "expected real numbers, got dtype bool"),
    ("complex", np.ones((2, 20, 60), complex), "dtype complex"),
    ("2-D", np.ones((2, 20)), r"expected \[N, h, w\] disparities, got shape \(2, 20\)"),
    ("0-d", np.float32(1.0), r"got shape \(\)"),
    ("empty", np.ones((0, 20, 60)), r"got shape \(0, 20, 60\)"),
    ("transposed", np.ones((2, 60, 20)), "transposed"),
    ("inf", np.full((2, 20, 60), np.inf), "nan or inf"),
    ("nan", np.full((2, 20, 60), np.nan), "nan or inf"),
    ("count", np.ones((3, 20, 60)), "holds 3 predictions but .* holds 2"),
])
def test_bad_disparities_are_refused_naming_the_file(tmp_path, name, disps, match):
    path = tmp_path / "pred.npy"
    np.save(path, disps)
    with pytest.raises(ArgumentError, match=match) as e:
        load_disparities(path, GT, gt="gt.npz")
    assert str(path) in str(e.value)


def test_disparity_files_that_are_not_npy_arrays(tmp_path):
    for name, write in (("pickled.npy", lambda p: np.save(p, np.array([{"a": 1}], dtype=object))),
                        ("text.npy", lambda p: p.write_text("1 2 3")),
                        ("png.npy", lambda p: cv2.imwrite(str(p.with_suffix(".png")), np.zeros((4, 4), np.uint8))
                         and p.with_suffix(".png").rename(p))):
        path = tmp_path / name
        write(path)
        with pytest.raises(ArgumentError, match=rf"{name}: not a .npy array of disparities"):
            load_disparities(path, GT)
    good = tmp_path / "good.npy"
    np.save(good, np.full((2, 10, 30), 0.1, np.float32))
    depth = load_disparities(good, GT)
    np.testing.assert_allclose(depth[0], 10.0)


def test_eval_depth_names_a_damaged_ground_truth(tmp_path):
    np.save(tmp_path / "pred.npy", np.ones((1, 20, 60), np.float32))
    np.savez(tmp_path / "gt.npz", data=np.full((1, 20, 60), -1.0, np.float32))
    with pytest.raises(ArgumentError, match=r"gt.npz: map 0 has 1200 pixels that are negative"):
        eval_depth(pred_disps=tmp_path / "pred.npy", gt=tmp_path / "gt.npz")


def _trajectory(tmp_path, n=130):
    gt = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:n]
    write_kitti(tmp_path / "gt.txt", gt)
    return gt


@pytest.mark.parametrize("damage,match", [
    (lambda T: T[:, :3, :3].__imul__(2), "is not a rotation"),
    (lambda T: T.__setitem__((slice(None), slice(0, 3), slice(0, 3)), np.random.default_rng(0).normal(size=(3, 3))),
     "is not a rotation"),
    (lambda T: T.__setitem__((5, 0, 3), np.nan), "non-finite"),
    (lambda T: T.__setitem__((5, slice(0, 3), slice(0, 3)), 0.0), "is not a rotation"),
])
def test_pose_files_that_are_not_rigid_motions_are_refused(tmp_path, damage, match):
    T = _trajectory(tmp_path).copy()
    damage(T)
    path = tmp_path / "pred.txt"
    path.write_text("".join(" ".join(f"{v:.9e}" for v in t[:3].ravel()) + "\n" for t in T))
    with pytest.raises(DataError, match=rf"pred.txt:\d+: .*{match}"):
        eval_pose(pred=path, gt=tmp_path / "gt.txt")


def test_truncated_jpeg_and_empty_files_name_the_file(tmp_path):
    ok, jpeg = cv2.imencode(".jpg", np.full((32, 48, 3), 128, np.uint8))
    good = tmp_path / "good.jpg"
    good.write_bytes(jpeg.tobytes())
    assert read_image(good).shape == (32, 48, 3)
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(jpeg.tobytes()[: len(jpeg) // 2])
    with pytest.raises(DataError, match=r"cut.jpg: truncated JPEG"):
        read_image(cut)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(DataError, match=r"empty.png: not a readable image \(0 bytes"):
        read_image(tmp_path / "empty.png")


# --- tracebacks and unclear errors ----------------------------------------------------------

def test_cli_reports_os_errors_with_the_path(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _trajectory(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "pose", "--pred", str(tmp_path / "gt.txt"), "--gt", str(tmp_path / "gt.txt"), "--json",
              str(blocker / "pose.json"), "--no-progress"])
    out, err = capsys.readouterr()
    # Refused before anything is computed: the JSON's folder is a file.
    assert exit_.value.code == 2 and f"--json {blocker}: exists and is not a folder" in err and "Traceback" not in err
    assert "ATE 5-frame" not in out
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--config", "synthetic_small", "--workdir", str(blocker), "--no-progress"])
    assert exit_.value.code == 2 and "exists and is not a folder" in capsys.readouterr().err


def test_a_torn_metrics_line_is_dropped_with_a_warning(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"step": 1, "loss": 0.5}\n{"step": 2, "loss": 0.4}\n{"step": 3, "lo')
    with pytest.warns(UserWarning, match=r"metrics.jsonl: dropped 1 unreadable line\(s\) \(line 3"):
        rows = _rewrite_metrics(path, 2)
    assert [r["step"] for r in rows] == [1, 2] and path.read_text().count("\n") == 2


def test_rerunning_a_finished_run_reports_its_last_metrics(tmp_path):
    config = override(TINY, ["steps=2", "runtime.checkpoint_every=2"])
    first = train(config, tmp_path, show_progress=False)
    again = train(config, tmp_path, show_progress=False)
    assert again["already_done"] and again["step"] == 2 and again["loss"] == first["loss"]


def test_short_trajectories_explain_their_nan_kitti_errors(tmp_path):
    _trajectory(tmp_path, n=40)  # about 40 m: KITTI's segments start at 100 m
    run = _cli("eval", "pose", "--pred", tmp_path / "gt.txt", "--gt", tmp_path / "gt.txt", "--no-progress")
    assert run.returncode == 0, run.stderr
    assert "need a trajectory of at least 100 m" in run.stdout


def test_help_texts_have_no_literal_percent_escapes():
    run = _cli("eval", "pose", "--help")
    assert run.returncode == 0 and "%%" not in run.stdout and "t_err %" in run.stdout

