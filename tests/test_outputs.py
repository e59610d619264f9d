"""The output rule: only files sdjax wrote are replaced, never an input, kinds checked."""

import json
import os

import pytest

from sdjax.errors import ArgumentError
from sdjax.outputs import MANIFEST, Outputs, claim_file


def test_a_file_sdjax_did_not_write_is_refused_unless_forced(tmp_path):
    (tmp_path / "a_depth.png").write_text("the user's")
    out = Outputs(tmp_path, arg="out", command="predict")
    with pytest.raises(ArgumentError, match=r"out=.*: holds 1 file\(s\) that sdjax did not write .*a_depth.png.*--force"):
        out.claim(["a_depth.png", "a_depth.npy"])
    assert (tmp_path / "a_depth.png").read_text() == "the user's"
    Outputs(tmp_path, arg="out", command="predict", force=True).claim(["a_depth.png"])  # forced: allowed


def test_what_sdjax_wrote_it_may_replace_and_the_manifest_says_so(tmp_path):
    out = Outputs(tmp_path / "o", arg="out", command="predict")
    out.claim(["x.npy"], folders=["figures"])
    (tmp_path / "o" / "x.npy").write_text("1")
    (tmp_path / "o" / "figures").mkdir()
    out.record("x.npy", "figures")
    assert json.loads((tmp_path / "o" / MANIFEST).read_text())["files"] == {"x.npy": "predict", "figures": "predict"}
    again = Outputs(tmp_path / "o", arg="out", command="predict")
    again.claim(["x.npy", "figures/loss.png"])  # the second run: its own files
    # A file inside a folder sdjax owns, claimed from that folder (a manifest above vouches).
    (tmp_path / "o" / "figures" / "depth.png").write_text("old")
    claim_file(tmp_path / "o" / "figures" / "depth.png", arg="figure", command="eval")


def test_inputs_are_never_written_into_or_over(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    (images / "a.png").write_text("x")
    for out in (images, images / "depth"):
        with pytest.raises(ArgumentError, match="input folder"):
            Outputs(out, arg="out", command="predict", inputs=[images], force=True)
    with pytest.raises(ArgumentError, match="the folder of the input a.png"):
        Outputs(images, arg="out", command="predict", inputs=[images / "a.png"], force=True)
    with pytest.raises(ArgumentError, match="is an input of this command"):
        claim_file(images / "a.png", arg="json_path", command="eval", force=True, keep=[images / "a.png"])


def test_paths_of_the_wrong_kind_are_named(tmp_path):
    (tmp_path / "metrics.jsonl").mkdir()
    (tmp_path / "checkpoints").write_text("x")
    with pytest.raises(ArgumentError, match=r"metrics.jsonl is a folder, where this command writes a file.*"
                                            r"checkpoints is a file, where this command writes a folder"):
        Outputs(tmp_path, arg="workdir", command="train", force=True).claim(["metrics.jsonl"], folders=["checkpoints"])
    (tmp_path / "f").write_text("x")
    with pytest.raises(ArgumentError, match="exists and is not a folder"):
        Outputs(tmp_path / "f", arg="out", command="x")
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    with pytest.raises(ArgumentError, match="is a symbolic link to .*nowhere, which does not exist"):
        Outputs(tmp_path / "dangling", arg="workdir", command="train")


def test_a_run_written_without_a_manifest_is_adopted(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"depth": {}, "loss": {}, "steps": 4}))
    (tmp_path / "metrics.jsonl").write_text("")
    Outputs(tmp_path, arg="workdir", command="train").claim(["config.json", "metrics.jsonl"])
    (tmp_path / MANIFEST).write_text("not json")
    with pytest.raises(ArgumentError, match="not an sdjax output manifest"):
        Outputs(tmp_path, arg="workdir", command="train")
