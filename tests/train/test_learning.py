"""Learning is real: a small seeded run lowers the loss and beats the untrained network."""

import dataclasses

import numpy as np

from sdjax.data.pipeline import SyntheticSource
from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.models import predict_depths
from sdjax.train import create, make_optimizer, make_train_step, shard
from tests.train.tiny import TINY

STEPS = 300
CONFIG = dataclasses.replace(TINY, steps=STEPS, lr=1e-3, data=dataclasses.replace(TINY.data, train_drives=4, frames_per_drive=12))


def _abs_rel(model, params, frames):
    """Eigen abs-rel with per-image median scaling on held-out frames (sky excluded)."""
    images = np.stack([f["rgb"] for f in frames])
    semantics = np.stack([f["semantics"] for f in frames])
    pred = predict_depths(model, params, images, semantics, batch_size=len(images))
    scores = []
    for p, f in zip(pred, frames):
        m = (f["depth"] > 1e-3) & (f["depth"] < 80)
        p = p[m] * np.median(f["depth"][m]) / np.median(p[m])
        scores.append(np.mean(np.abs(p - f["depth"][m]) / f["depth"][m]))
    return float(np.mean(scores))


def test_training_lowers_the_loss_and_the_held_out_depth_error():
    d = CONFIG.data
    source = SyntheticSource(seed=CONFIG.seed, drives=d.train_drives, frames=d.frames_per_drive, height=CONFIG.height,
                             width=CONFIG.width, semantic_noise=d.semantic_noise,
                             flip=False, jitter=False)  # 300 steps: learn the data, not its mirror images too
    val = make_split("val", SplitSpec(1, 12, CONFIG.height, CONFIG.width), semantic_noise=d.semantic_noise)[0]
    held_out = [val.frame(i) for i in range(val.length)]
    model, state = create(CONFIG)
    step = make_train_step(model, CONFIG.loss, make_optimizer(CONFIG))
    untrained = _abs_rel(model, state.params, held_out)
    losses = []
    for k in range(STEPS):
        state, metrics = step(*shard(state, source.batch(k, CONFIG.batch_size)))
        losses.append(float(metrics["loss"]))
    assert np.mean(losses[-30:]) < 0.8 * np.mean(losses[:30])
    trained = _abs_rel(model, state.params, held_out)
    assert trained < untrained - 0.005, (untrained, trained)
