"""Checkpoints across versions and runtimes: an old run's checkpoint loads, inference reads
parameters only, a resume may change how the run executes but not what
it is."""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from sdjax.config import override
from sdjax.errors import ArgumentError
from sdjax.models import predict_depths, predict_pair_poses
from sdjax.train import load_trained, train
from tests.train.tiny import SMOOTH, TINY

FIXTURES = Path(__file__).resolve().parent / "fixtures"
#: A workdir written by sdjax before the pose and runtime fields moved (1 step, 32 x 32).
OLD_RUN = FIXTURES / "old_run"
#: Its predictions on fixed inputs, made by the sdjax that wrote it.
OLD_REFERENCE = FIXTURES / "old_run_reference.npz"


def test_an_old_checkpoint_loads_and_predicts_what_it_did():
    model, params, config, step = load_trained(OLD_RUN)
    assert step == 1 and config.pose.width == 0.0625
    assert set(params) == {"depth", "pose"}  # parameters only: no optimizer state is read
    ref = np.load(OLD_REFERENCE)
    depth = predict_depths(model, params, ref["images"], ref["semantics"])
    np.testing.assert_allclose(depth, ref["depth"], rtol=1e-5)
    np.testing.assert_allclose(predict_pair_poses(model, params, ref["images"]), ref["poses"], rtol=1e-5, atol=1e-9)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same 4 steps uninterrupted, and 2 steps resumed to 4 with other kernels, of the
    smooth TINY (``tests.train.tiny.SMOOTH``: the kernels' float32 rounding would otherwise
    flip near-tie pixels of the masks and move Adam's updates of near-zero gradients;
    measured at lr 1e-3 with the masks on: 1.3e-4 of the movement; smooth, 5e-12)."""
    base = override(TINY, [*SMOOTH, "steps=4", "runtime.checkpoint_every=2"])
    root = tmp_path_factory.mktemp("resume")
    train(base, root / "straight", show_progress=False)
    train(override(base, ["steps=2"]), root / "resumed", show_progress=False)
    other = override(base, ["runtime.conv_impl=fast", "runtime.ss_impl=xla", "runtime.workers=1",
                            "runtime.log_every=2"])
    last = train(other, root / "resumed", show_progress=False)
    return base, root, last


def _params(workdir, step=None):
    return jax.tree.map(np.asarray, load_trained(workdir, step=step)[1])


def test_a_resume_with_other_kernels_continues_the_same_training(runs):
    _, root, last = runs
    assert last["step"] == 4
    straight, resumed, at_2 = _params(root / "straight"), _params(root / "resumed"), _params(root / "straight", 2)
    moved = differ = 0.0
    for a, b, c in zip(jax.tree.leaves(straight), jax.tree.leaves(resumed), jax.tree.leaves(at_2)):
        differ += float(np.sum((a - b) ** 2))
        moved += float(np.sum((a - c) ** 2))
    # Steps 3-4 moved the weights; the two ways of taking them agree to float rounding
    # (Adam's step is ~lr wherever a gradient is near zero, so a rounding difference there
    # moves a weight by a part of lr).
    assert moved > 0 and differ < 1e-5 * moved, (differ, moved, differ / moved)
    assert json.loads((root / "resumed" / "config.json").read_text())["runtime"]["conv_impl"] == "fast"


@pytest.mark.parametrize("change, field", [("lr=0.002", "lr"), ("pose.width=0.25", "pose.width"),
                                           ("loss.w_3d=0.5", "loss.w_3d"), ("data.flip=false", "data.flip")])
def test_a_resume_that_changes_what_the_run_is_is_refused_naming_the_field(runs, change, field):
    base, root, _ = runs
    with pytest.raises(ArgumentError, match=rf"holds a run with {field}=.*; this config has {field}="):
        train(override(base, ["steps=6", change]), root / "straight", show_progress=False)
