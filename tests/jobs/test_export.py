"""``sdjax export``: the learned run's networks written as StableHLO, loaded back with jax
alone and compared with the model; its argument and output errors."""

import json

import jax
import numpy as np
import pytest

from sdjax.train import load_trained
from tests.train.tiny import LEARNED


@pytest.fixture(scope="module")
def exported(trained_tiny, tmp_path_factory):
    from sdjax.cli import main

    out = tmp_path_factory.mktemp("export")
    assert main(["export", "--checkpoint", str(trained_tiny), "--out", str(out), "--batch", "2"]) == 0
    return trained_tiny, out


def test_the_files_run_what_the_model_predicts(exported, capsys):
    run, out = exported
    summary = json.loads((out / "export.json").read_text())
    assert summary["platforms"] == ["cpu"] and summary["step"] == LEARNED.steps
    h, w = LEARNED.height, LEARNED.width
    assert summary["depth"]["inputs"] == [{"shape": [2, h, w, 3], "dtype": "float32"},
                                          {"shape": [2, h, w], "dtype": "int32"}]
    assert summary["pose"]["outputs"] == [{"shape": [2, 2, 4, 4], "dtype": "float32"}]
    depth = jax.export.deserialize((out / "depth.stablehlo").read_bytes())
    pose = jax.export.deserialize((out / "pose.stablehlo").read_bytes())
    model, params, _, _ = load_trained(run, conv_impl="fast")  # the convolutions the export took
    rng = np.random.default_rng(1)
    images, labels = rng.random((2, h, w, 3), np.float32), rng.integers(0, 19, (2, h, w)).astype(np.int32)
    snippets = rng.random((2, 3, h, w, 3), np.float32)
    np.testing.assert_allclose(depth.call(images, labels), model.jitted_depth(params, images, labels), rtol=1e-5)
    np.testing.assert_allclose(pose.call(snippets), model.jitted_pose(params, snippets), rtol=1e-5, atol=1e-6)


def test_errors_name_the_flag_and_nothing_foreign_is_replaced(exported, sdjax_cli, tmp_path):
    run, _ = exported
    status, _, err = sdjax_cli("export", "--checkpoint", tmp_path / "none", "--out", tmp_path / "o")
    assert status == 2 and "--checkpoint" in err and "no such directory" in err
    (tmp_path / "file").write_text("x")
    status, _, err = sdjax_cli("export", "--checkpoint", run, "--out", tmp_path / "file")
    assert status == 2 and "--out" in err and "exists and is not a folder" in err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "depth.stablehlo").write_text("someone else's")
    status, _, err = sdjax_cli("export", "--checkpoint", run, "--out", mine)
    assert status == 2 and "sdjax did not write" in err and "--force" in err
    assert (mine / "depth.stablehlo").read_text() == "someone else's"
    status, _, err = sdjax_cli("export", "--checkpoint", run, "--out", tmp_path / "o", "--platforms", "gpu")
    assert status == 2 and "invalid choice: 'gpu'" in err
    for fmt in ("stablehlo", "onnx"):  # a shape no program can take
        status, _, err = sdjax_cli("export", "--checkpoint", run, "--out", tmp_path / "o", "--format", fmt,
                                   "--height", "0")
        assert status == 2 and "--height" in err and "0" in err
    assert not (tmp_path / "o").exists()


def test_the_onnx_files_run_what_the_model_predicts(exported, sdjax_cli, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("jax2onnx")
    run, _ = exported
    out = tmp_path / "onnx"
    status, said, err = sdjax_cli("export", "--checkpoint", run, "--out", out, "--format", "onnx")
    assert status == 0, err
    assert f"wrote {out}/depth.onnx" in said and "for cpu" not in said
    summary = json.loads((out / "export.json").read_text())
    assert summary["format"] == "onnx" and summary["platforms"] is None and summary["convolutions"] == "xla"
    model, params, _, _ = load_trained(run, conv_impl="xla")
    h, w = LEARNED.height, LEARNED.width
    rng = np.random.default_rng(3)
    images, labels = rng.random((1, h, w, 3), np.float32), rng.integers(0, 19, (1, h, w)).astype(np.int32)
    snippets = rng.random((1, 3, h, w, 3), np.float32)
    (depth,) = ort.InferenceSession(str(out / "depth.onnx")).run(None, {"images": images, "semantics": labels})
    (T,) = ort.InferenceSession(str(out / "pose.onnx")).run(None, {"snippets": snippets})
    np.testing.assert_allclose(depth, model.jitted_depth(params, images, labels), rtol=1e-4)
    np.testing.assert_allclose(T, model.jitted_pose(params, snippets), rtol=1e-4, atol=1e-6)
