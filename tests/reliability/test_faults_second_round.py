"""Bad input and faults, second round (issue 33): nothing lost, nothing silently wrong, no
traceback, every message naming its file, line or flag."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from sdjax.cli import main
from sdjax.config import load_config, override
from sdjax.data.errors import DataError
from sdjax.data.trajectory import read_poses, write_kitti
from sdjax.errors import ArgumentError
from sdjax.jobs import eval_depth, eval_pose, predict_files
from sdjax.train import Checkpoints, create, train
from tests.train.tiny import TINY


def _usage_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "Traceback" not in err, err
    return err


def _poses(path, T):
    write_kitti(path, T)
    return path


GT = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:40]


# --- lost -------------------------------------------------------------------------------------

def test_resuming_with_another_network_is_refused_and_nothing_is_moved(tmp_path):
    run = override(TINY, ["steps=2", "runtime.checkpoint_every=1"])
    train(run, tmp_path, show_progress=False)
    metrics = (tmp_path / "metrics.jsonl").read_text()
    wider = dataclasses.replace(run, steps=4, depth=dataclasses.replace(run.depth, width=0.25))
    with pytest.raises(ArgumentError, match=r"holds a run with depth.width=0.125; this config has depth.width=0.25"):
        train(wider, tmp_path, show_progress=False)
    ckpt = Checkpoints(tmp_path / "checkpoints", run)
    assert ckpt.steps() == [1, 2]
    ckpt.close()
    assert not (tmp_path / "checkpoints.damaged").exists()
    assert (tmp_path / "metrics.jsonl").read_text() == metrics


def test_training_refuses_a_workdir_whose_paths_are_taken(tmp_path):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "metrics.jsonl").write_text("the user's log\n")
    with pytest.raises(ArgumentError, match=r"did not write .*\(metrics.jsonl\).*--force"):
        train(TINY, user, show_progress=False)
    assert (user / "metrics.jsonl").read_text() == "the user's log\n"
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "checkpoints").write_text("x")
    with pytest.raises(ArgumentError, match="checkpoints is a file, where this command writes a folder"):
        train(TINY, taken, show_progress=False, force=True)
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    with pytest.raises(ArgumentError, match="symbolic link to .*nowhere, which does not exist"):
        train(TINY, tmp_path / "dangling", show_progress=False)


def test_demo_refuses_to_overwrite_files_it_did_not_write(tmp_path, capsys):
    (tmp_path / "report.md").write_text("my notes")
    (tmp_path / "figures").mkdir()
    err = _usage_error(["demo", "--workdir", str(tmp_path), "--no-progress"], capsys)
    assert "report.md" in err and "--force" in err
    assert (tmp_path / "report.md").read_text() == "my notes" and not (tmp_path / "checkpoints").exists()


def test_predict_never_writes_into_its_input_folder(tmp_path, capsys):
    (tmp_path / "a.png").write_bytes(b"")
    for inputs in ([str(tmp_path)], [str(tmp_path / "a.png")]):
        err = _usage_error(["predict", *inputs, "--checkpoint", str(tmp_path / "none"), "--out", str(tmp_path),
                            "--force"], capsys)
        assert f"--out {tmp_path}: is " in err and "of this command" in err


# --- silently wrong ----------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 4])
def test_eval_pose_refuses_too_few_poses(tmp_path, n):
    _poses(tmp_path / "gt.txt", GT[:n])
    with pytest.raises(ArgumentError, match=rf"pred=.*pred.txt: {n} poses; at least 5"):
        eval_pose(pred=_poses(tmp_path / "pred.txt", GT[:n]), gt=tmp_path / "gt.txt", show_progress=False)


def test_eval_pose_refuses_a_ground_truth_that_does_not_move(tmp_path):
    still = np.repeat(np.eye(4)[None], 20, axis=0)
    _poses(tmp_path / "gt.txt", still)
    with pytest.raises(ArgumentError, match=r"gt=.*gt.txt: the ground truth does not move"):
        eval_pose(pred=_poses(tmp_path / "pred.txt", GT[:20]), gt=tmp_path / "gt.txt", show_progress=False)


def test_results_json_is_strict_with_null_for_undefined(tmp_path):
    _poses(tmp_path / "gt.txt", GT)  # 40 m: KITTI's t_err is undefined
    assert main(["eval", "pose", "--pred", str(tmp_path / "gt.txt"), "--gt", str(tmp_path / "gt.txt"), "--json",
                 str(tmp_path / "r.json"), "--no-progress"]) == 0

    def refuse(token):
        raise AssertionError(f"{token} in the JSON")

    r = json.loads((tmp_path / "r.json").read_text(), parse_constant=refuse)
    assert r["t_err"] is None and r["ate_5_mean"] == pytest.approx(0, abs=1e-9)


def test_a_figure_that_cannot_be_drawn_is_refused(tmp_path):
    np.savez(tmp_path / "gt.npz", data=np.full((2, 32, 96), 10.0, np.float32))
    np.save(tmp_path / "pred.npy", np.full((2, 32, 96), 0.1))
    with pytest.raises(ArgumentError, match="`figure` draws the images .* `pred_disps` has no images"):
        eval_depth(pred_disps=tmp_path / "pred.npy", gt=tmp_path / "gt.npz", figure=tmp_path / "fig.png")


@pytest.mark.parametrize("argv, flag", [
    (["eval", "depth", "--pred-disps", "p.npy", "--gt", "g.npz", "--drives", "3"], "--drives"),
    (["eval", "depth", "--checkpoint", "w", "--root", "/kitti"], "--root"),
    (["eval", "depth", "--checkpoint", "w", "--data", "kitti", "--frames", "3"], "--frames"),
    (["eval", "pose", "--pred", "p.txt", "--gt", "g.txt", "--sequences", "9"], "--sequences"),
    (["eval", "pose", "--pred", "p.txt", "--gt", "g.txt", "--pairs", "mean"], "--pairs"),
    (["eval", "pose", "--checkpoint", "w", "--gt", "g.txt"], "--gt"),
    (["kitti", "export-gt", "--annotated", "a", "--split", "eigen_benchmark", "--out", "g.npz", "--pixel=centre"],
     "--pixel"),
])
def test_every_flag_acts_or_is_refused(tmp_path, capsys, monkeypatch, argv, flag):
    monkeypatch.chdir(tmp_path)
    err = _usage_error(argv, capsys)
    assert f"argument {flag}: has no effect" in err and not list(tmp_path.iterdir())


# --- tracebacks and unclear messages --------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("from sdjax.config import TrainConfig\nconfig = TrainConfig(\n", r"bad.py, line 2: syntax error"),
    ("x = 1\nconfig = Foo()\n", r"bad.py, line 2: NameError: name 'Foo' is not defined"),
    ("from sdjax.config import TrainConfig\nconfig = TrainConfig(stepz=3)\n",
     r"bad.py, line 2: TypeError: .*unexpected keyword argument 'stepz'"),
])
def test_config_file_errors_name_the_file_and_line(tmp_path, capsys, text, match):
    (tmp_path / "bad.py").write_text(text)
    with pytest.raises(ValueError, match=match):
        load_config(str(tmp_path / "bad.py"))
    err = _usage_error(["train", "--config", str(tmp_path / "bad.py"), "--workdir", str(tmp_path / "w")], capsys)
    assert "bad.py, line 2" in err


def test_pose_files_that_are_not_text_or_not_files_are_named(tmp_path):
    (tmp_path / "gt.bin").write_bytes(b"1 0 0 0 \xff\xfe 0 1")
    with pytest.raises(DataError, match=r"gt.bin: not a text pose file: byte 8 \(0xff\) is not UTF-8"):
        read_poses(tmp_path / "gt.bin")
    (tmp_path / "folder").mkdir()
    with pytest.raises(DataError, match=r"folder: is a folder; expected a pose file"):
        read_poses(tmp_path / "folder")


def test_ground_truth_without_a_valid_pixel_names_the_file(tmp_path):
    gt = np.full((2, 32, 96), 10.0, np.float32)
    gt[1] = 0.0
    np.savez(tmp_path / "gt.npz", data=gt)
    np.save(tmp_path / "pred.npy", np.full((2, 32, 96), 0.1))
    with pytest.raises(ArgumentError, match=r"gt=.*gt.npz: image 1 has no ground truth"):
        eval_depth(pred_disps=tmp_path / "pred.npy", gt=tmp_path / "gt.npz")


def test_a_class_count_other_than_the_maps_is_refused():
    with pytest.raises(ValueError, match=r"depth.num_classes: the semantic maps hold Cityscapes trainIds 0..18 .* got 3"):
        load_config("synthetic_small", ["depth.num_classes=3"])
    load_config("synthetic_small", ["data.semantics=none", "depth.num_classes=3"])  # no maps: no encoder


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_command_starts_ends_it_with_a_line_and_the_shells_code(tmp_path, sig):
    proc = subprocess.Popen([sys.executable, "-m", "sdjax", "eval", "pose", "--checkpoint", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    time.sleep(0.5)  # importing JAX
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and signal.Signals(sig).name in err


def test_semantic_maps_for_a_model_without_a_semantic_encoder_are_refused(tmp_path):
    rgb_only = dataclasses.replace(TINY, depth=dataclasses.replace(TINY.depth, semantic_encoder=False))
    _, state = create(rgb_only)
    ckpt = Checkpoints(tmp_path / "run" / "checkpoints", rgb_only)
    ckpt.save(state, force=True)
    ckpt.close()
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "a.png").write_bytes(b"")
    with pytest.raises(ArgumentError, match="`semantics`: this model has no semantic encoder"):
        predict_files(tmp_path / "run", [tmp_path / "in"], tmp_path / "out", semantics=tmp_path / "in",
                      show_progress=False)
