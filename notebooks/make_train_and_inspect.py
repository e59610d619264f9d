"""Writes notebooks/train_and_inspect.ipynb (run it, then execute the notebook to fill outputs).

    .venv/bin/python notebooks/make_train_and_inspect.py
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

cells = [
    new_markdown_cell("""# Train a tiny model and look inside

A minute of training on the built-in synthetic world, then the predictions, the masks
and the loss maps of the paper's objective on a held-out snippet. (`SDJAX_FAST=1`, as in
the test suite, shrinks everything to a few seconds.)"""),
    new_code_cell("""import dataclasses
import os
import time

import jax
import matplotlib.pyplot as plt
import numpy as np

from sdjax import losses
from sdjax.config import load_config
from sdjax.data.pipeline import SyntheticSource
from sdjax.semantics import colorize
from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.visual import depth_colour
from sdjax.evaluation import evaluate_depth
from sdjax.train import create, forward, make_optimizer, make_train_step, shard

plt.rcParams["figure.dpi"] = 70
FAST = os.environ.get("SDJAX_FAST") == "1"
base = load_config("synthetic_small")
config = dataclasses.replace(
    base, steps=4 if FAST else 150, batch_size=2 if FAST else 4, height=48 if FAST else 64, width=160 if FAST else 208,
    depth=dataclasses.replace(base.depth, width=0.125 if FAST else 0.25),
    pose=dataclasses.replace(base.pose, width=0.125 if FAST else 0.5),
    data=dataclasses.replace(base.data, train_drives=1 if FAST else 4, frames_per_drive=5 if FAST else 16),
)
print(config.height, "x", config.width, "|", config.steps, "steps | loss terms:", config.loss.terms)"""),
    new_markdown_cell("## Train\n\nThe same jitted `train_step` as `sdjax train`, driven by hand."),
    new_code_cell("""d = config.data
source = SyntheticSource(seed=config.seed, drives=d.train_drives, frames=d.frames_per_drive, height=config.height,
                         width=config.width, semantic_noise=d.semantic_noise)
model, state = create(config)
step = make_train_step(model, config.loss, make_optimizer(config))
history = []
t0 = time.perf_counter()
for k in range(config.steps):
    state, metrics = step(*shard(state, source.batch(k, config.batch_size)))
    history.append(jax.device_get(metrics))
print(f"{config.steps} steps in {time.perf_counter() - t0:.0f} s (the first one compiles)")

fig, ax = plt.subplots(1, 2, figsize=(10, 3))
ax[0].plot([float(h["loss"]) for h in history]); ax[0].set_title("total loss"); ax[0].set_xlabel("step")
for name in ("img", "ss", "3d", "road"):
    ax[1].plot([float(h[name]) for h in history], label=name)
ax[1].set_yscale("log"); ax[1].legend(); ax[1].set_title("terms"); ax[1].set_xlabel("step")
plt.show()"""),
    new_markdown_cell("## Predictions on a held-out snippet\n\nDepth of frame t (median-scaled to the ground truth for the picture) and the score on the whole drive."),
    new_code_cell("""drive = make_split("test", SplitSpec(1, 8, config.height, config.width), semantic_noise=d.semantic_noise)[0]
snippet = drive[2]
batch = {"images": snippet["images"][None], "semantics": snippet["semantics"][None].astype(np.int32),
         "K": np.asarray(snippet["K"], np.float32)[None]}
# Jitted (the model is static): run eagerly, every operation of the networks and the
# losses would be compiled on its own, about a minute on a laptop CPU.
depths, T_src_tgt = jax.jit(forward, static_argnums=0)(model, state.params, batch)
pred = np.asarray(depths[0][0, 1])
gt = snippet["depth"][1]
valid = gt > 0
scaled = pred * np.median(gt[valid]) / np.median(pred[valid])

frames = [drive.frame(i) for i in range(drive.length)]
from sdjax.models import predict_depths
preds = predict_depths(model, state.params, np.stack([f["rgb"] for f in frames]), np.stack([f["semantics"] for f in frames]))
score = evaluate_depth(list(preds), [f["depth"] for f in frames], crop="none")
print("held-out abs_rel", round(score["abs_rel"], 3), "| a1", round(score["a1"], 3))

fig, ax = plt.subplots(1, 4, figsize=(16, 2.6))
for a, (title, img) in zip(ax, [("frame t", snippet["images"][1]), ("predicted depth", depth_colour(scaled)),
                                ("true depth", depth_colour(gt)), ("input semantics (noisy)", colorize(snippet["semantics"][1]))]):
    a.imshow(img); a.set_title(title); a.axis("off")
plt.show()"""),
    new_markdown_cell("""## Masks and loss maps

The paper's objective on this snippet with the predicted depth and poses: the semantic
mismatch mask M (Eq. 8, per source), the auto-mask, which source each pixel's minimum
reprojection came from, and the per-pixel L_img and L_ss."""),
    new_code_cell("""objective = jax.jit(lambda *args: losses.objective(*args, key=jax.random.key(0), config=config.loss))
total, terms, maps = objective(batch["images"][0], [x[0] for x in depths], T_src_tgt[0], batch["semantics"][0],
                               batch["K"][0])
print({k: round(float(v), 4) for k, v in terms.items()})
panels = [("M, source t-1", maps["mismatch"][0]), ("M, source t+1", maps["mismatch"][1]),
          ("auto-mask (1 = kept)", maps["img_automask"]), ("selected source", maps["img_selected_source"]),
          ("L_img per pixel", maps["img_loss"]), ("L_ss per pixel", maps["ss"])]
fig, ax = plt.subplots(2, 3, figsize=(15, 4))
for a, (title, m) in zip(ax.ravel(), panels):
    a.imshow(np.asarray(m), cmap="viridis"); a.set_title(title); a.axis("off")
plt.show()"""),
]
nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
out = Path(__file__).with_name("train_and_inspect.ipynb")
nbformat.write(nb, out)
print("wrote", out)
