"""Learning is real: a small seeded run lowers the loss and beats the untrained network.

The run is ``tests.train.tiny.LEARNED``, trained once per suite by the ``trained_tiny``
fixture (the command tests use the same model)."""

import dataclasses
import json

import numpy as np

from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.models import predict_depths
from sdjax.train import create, load_trained
from tests.train.tiny import LEARNED as CONFIG
from tests.train.tiny import TINY, program


def _abs_rel(model, params, frames):
    """Eigen abs-rel with per-image median scaling on held-out frames (sky excluded); with
    ``model`` None, of a constant depth (the trivial baseline)."""
    if model is None:
        pred = [np.ones_like(f["depth"]) for f in frames]
    else:
        images = np.stack([f["rgb"] for f in frames])
        semantics = np.stack([f["semantics"] for f in frames])
        pred = predict_depths(model, params, images, semantics, batch_size=len(images))
    scores = []
    for p, f in zip(pred, frames):
        m = (f["depth"] > 1e-3) & (f["depth"] < 80)
        p = p[m] * np.median(f["depth"][m]) / np.median(p[m])
        scores.append(np.mean(np.abs(p - f["depth"][m]) / f["depth"][m]))
    return float(np.mean(scores))


def test_training_lowers_the_loss_and_the_held_out_depth_error(trained_tiny):
    d = CONFIG.data
    rows = [json.loads(line) for line in (trained_tiny / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == list(range(1, CONFIG.steps + 1))
    losses = [r["loss"] for r in rows]
    assert np.mean(losses[-30:]) < 0.8 * np.mean(losses[:30])
    val = make_split("val", SplitSpec(1, 12, CONFIG.height, CONFIG.width), semantic_noise=d.semantic_noise)[0]
    held_out = [val.frame(i) for i in range(val.length)]
    model, state = create(CONFIG)
    untrained = _abs_rel(model, state.params, held_out)
    constant = _abs_rel(None, None, held_out)
    trained_model, params, _, _ = load_trained(trained_tiny)
    trained = _abs_rel(trained_model, params, held_out)
    print(f"held-out abs_rel: untrained {untrained:.4f}, constant depth {constant:.4f}, trained {trained:.4f}")
    assert trained < 0.8 * min(untrained, constant), (untrained, constant, trained)


def test_the_learned_run_compiles_the_tiny_program():
    """LEARNED differs from TINY in what it trains on and for how long, not in its step:
    the learning test vouches for the step the other training tests run."""
    assert program(CONFIG) == program(TINY)
    assert program(dataclasses.replace(CONFIG, lr=2e-4)) != program(TINY)
