"""experiments/ablation.py: a finished run is reused only at the steps asked for (the
ablation itself trains 18 runs; tests/train covers training)."""

import json

import pytest

from tests.experiments.scripts import load_script


class _Trained(Exception):
    """What the stand-in for training raises: the run was not reused."""


def test_a_finished_run_is_reused_only_at_its_steps(tmp_path, monkeypatch):
    ablation = load_script("ablation")
    out = tmp_path / "L_img_seed0"
    out.mkdir()
    (out / "results.json").write_text(json.dumps({"variant": "L_img", "seed": 0, "steps": 250, "abs_rel": 0.4}))

    def train(config, workdir, **kwargs):
        raise _Trained(config.steps)

    monkeypatch.setattr(ablation, "train", train)
    kwargs = dict(height=32, width=96, depth_drives=1, pose_frames=20)
    assert ablation.run_one(tmp_path, "L_img", 0, 250, **kwargs)["abs_rel"] == 0.4
    with pytest.raises(_Trained, match="500"):  # --steps 500 over a 250-step workdir trains on
        ablation.run_one(tmp_path, "L_img", 0, 500, **kwargs)
