"""The config: what a run is (``identity``) apart from how it runs (``runtime``), and old
configs read into the current fields."""

import dataclasses
import json
from pathlib import Path

import pytest

from sdjax.config import MOVED, RuntimeConfig, TrainConfig, from_dict, identity, load_config, override, to_dict

OLD = Path(__file__).resolve().parent / "train" / "fixtures" / "old_run" / "config.json"


def test_an_old_config_reads_into_the_moved_fields():
    old = json.loads(OLD.read_text())
    assert "pose_width" in old and "conv_impl" in old["depth"] and "workers" in old["data"]  # the old layout
    config = from_dict(old)
    assert config.pose.width == old["pose_width"] == 0.0625
    assert config.runtime.checkpoint_every == old["checkpoint_every"] == 1
    assert config.runtime.conv_impl == old["depth"]["conv_impl"]
    assert config.runtime.ss_impl == old["loss"]["ss_impl"]
    assert config.runtime.workers == old["data"]["workers"] == 1
    assert config.depth.width == old["depth"]["width"]
    assert from_dict(to_dict(config)) == config


def test_every_moved_key_is_named_by_an_override():
    for old, new in MOVED.items():
        with pytest.raises(ValueError, match=f"this field is now {new}"):
            override(TrainConfig(), [f"{old}=1"])
        value = getattr(getattr(TrainConfig(), new.split(".")[0]), new.split(".")[1])
        assert override(TrainConfig(), [f"{new}={value}"]) == TrainConfig()  # the new key takes a value


def test_identity_leaves_out_how_a_run_executes_and_how_far_it_goes():
    base = load_config("synthetic_small")
    runtime = override(base, ["runtime.conv_impl=xla", "runtime.ss_impl=xla", "runtime.workers=1",
                              "runtime.log_every=7", "runtime.keep_checkpoints=9", "steps=5000"])
    assert identity(runtime) == identity(base) and runtime != base
    for change in ("lr=0.5", "seed=3", "depth.width=0.5", "pose.width=0.25", "loss.w_ss=0.2", "data.flip=false",
                   "batch_size=2", "height=96", "eps=1e-6"):
        assert identity(override(base, [change])) != identity(base), change
    cosine = override(base, ["lr_schedule=cosine"])
    assert identity(override(cosine, ["steps=5000"])) != identity(cosine)  # the schedule depends on steps


def test_every_field_is_identity_or_runtime():
    """No third kind: every top-level field but ``runtime`` and ``steps`` is in the identity."""
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    assert set(identity(TrainConfig())) == names - {"runtime", "steps"}
    assert {f.name for f in dataclasses.fields(RuntimeConfig)} >= {"conv_impl", "ss_impl", "workers", "prefetch"}
