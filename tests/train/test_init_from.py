"""``train(..., init_from=...)`` / ``sdjax train --init-from``: a new run from another's weights."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from sdjax.config import override
from sdjax.cli import main
from sdjax.train import build_model, load_trained, train
from tests.train.tiny import TINY

SOURCE = override(TINY, ["steps=2", "runtime.checkpoint_every=2"])
#: One step of a new run: the same program as SOURCE's (compiled once, then cached).
ONE = dataclasses.replace(SOURCE, steps=1, seed=7)
MAP_FREE = dataclasses.replace(ONE, data=dataclasses.replace(ONE.data, semantics="none"))
#: Adam's first step moves each weight by at most lr (m / sqrt(v) = g / |g|).
MOVED = TINY.lr + 1e-6  # (+ float32 rounding of ~0.3-sized weights)


def _leaves(tree):
    return {jax.tree_util.keystr(k): np.asarray(v) for k, v in jax.tree_util.tree_flatten_with_path(tree)[0]}


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("source")
    train(SOURCE, workdir, show_progress=False)
    return workdir


@pytest.fixture(scope="module")
def warm_run(source_run, tmp_path_factory):
    workdir = tmp_path_factory.mktemp("warm") / "run"
    last = train(ONE, workdir, show_progress=False, init_from=source_run)
    return workdir, last


def test_a_new_run_starts_from_the_checkpoints_weights_not_its_step(source_run, warm_run):
    workdir, last = warm_run
    assert last["step"] == 1  # step 0 of a new run, not the checkpoint's step 2
    _, source, _, _ = load_trained(source_run)
    _, got, _, _ = load_trained(workdir)
    src, new = _leaves(source), _leaves(got)
    assert src.keys() == new.keys()
    for k in src:
        np.testing.assert_allclose(new[k], src[k], rtol=0, atol=MOVED, err_msg=k)
    record = json.loads((workdir / "init_from.json").read_text())
    assert record["step"] == 2 and record["notes"] == [] and record["source_config"]["steps"] == 2
    # The seed-7 run's own initialisation is far from the checkpoint: the test above can fail.
    _, fresh = build_model(ONE)
    assert sum(np.abs(v - src[k]).max() > 10 * MOVED for k, v in _leaves(fresh).items()) > len(src) // 3


def test_a_map_free_run_from_a_dual_encoder_checkpoint(source_run, tmp_path, capsys):
    _, source, _, _ = load_trained(source_run)
    train(MAP_FREE, tmp_path / "run", show_progress=False, init_from=source_run)
    out = capsys.readouterr().out
    assert "semantic encoder is not used" in out and "RGB encoder, decoder and pose net taken" in out
    _, got, config, _ = load_trained(tmp_path / "run")
    assert not config.depth.semantic_encoder and "sem" not in got["depth"]
    src, new = _leaves(source), _leaves(got)
    assert all(k in src for k in new)
    for k in new:
        if src[k].shape == new[k].shape:
            np.testing.assert_allclose(new[k], src[k], rtol=0, atol=MOVED, err_msg=k)
    # The 7 decoder layers that read both encoders lost the semantic rows (tested row by
    # row in tests/models/test_warm_start.py).
    assert sum(src[k].shape != new[k].shape for k in new) == 7


def test_resuming_ignores_init_from_and_says_so(source_run, warm_run, capsys):
    workdir, _ = warm_run
    last = train(dataclasses.replace(ONE, steps=2), workdir, show_progress=False, init_from=source_run)
    assert last["step"] == 2 and "applies only to a new run" in capsys.readouterr().out


def test_cli_errors_name_the_flag(source_run, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "--config", "synthetic_small", "--workdir", str(tmp_path / "a"), "--init-from",
              str(tmp_path / "missing")])
    assert e.value.code == 2 and f"--init-from {tmp_path / 'missing'}: no such directory" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit) as e:
        main(["train", "--config", "synthetic_small", "--workdir", str(tmp_path / "b"), "--init-from", str(empty)])
    assert e.value.code == 2 and "--init-from" in (err := capsys.readouterr().err) and "holds no checkpoint" in err
    # A width that differs: the layer and both shapes, and nothing trained.
    config = tmp_path / "wide.py"
    config.write_text("import dataclasses\nfrom tests.train.tiny import TINY\n"
                      "config = dataclasses.replace(TINY, depth=dataclasses.replace(TINY.depth, width=0.25))\n")
    with pytest.raises(SystemExit) as e:
        main(["train", "--config", str(config), "--workdir", str(tmp_path / "c"), "--no-progress", "--init-from",
              str(source_run)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--init-from" in err and "cannot start this run from it: layer depth/" in err
    assert not (tmp_path / "c" / "checkpoints").exists() or not any((tmp_path / "c" / "checkpoints").iterdir())
