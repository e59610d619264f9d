"""One training step: a pure function, jitted with buffer donation.

``train_step(state, batch, *, model, objective, optimizer) -> (state, metrics)`` runs
unchanged on one CPU in the tests and, sharded over a device mesh, on accelerators: the
batch is split along its first axis and the parameters are replicated
(``sdjax.train.distributed.shard``); XLA inserts the gradient all-reduce. The step is
handed what it needs (the networks, the loss's config, the optimizer), never the whole
run's config.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sdjax import geometry as G
from sdjax import losses
from sdjax.models import Model, predict_disparities, predict_poses
from sdjax.losses.objective import ObjectiveConfig
from sdjax.train.state import TrainState


class NonFiniteError(FloatingPointError):
    """A training step produced a non-finite loss or gradient norm."""


def forward(model: Model, params, batch):
    """Depth of all three frames (one batched call) and the two source poses.

    The networks see ``batch["inputs"]`` (colour-jittered) where the batch has it, else
    ``batch["images"]``, which the losses compare (Monodepth2's split). Returns ``(depths, T_src_tgt)``: a list of 4 ``[B, 3, h_s, w_s]`` depth maps (finest
    first) and ``[B, 2, 4, 4]``.
    """
    images = batch.get("inputs", batch["images"])  # [B, 3, H, W, 3]
    B, F, H, W, _ = images.shape
    disps = predict_disparities(model, params, images.reshape(B * F, H, W, 3), batch["semantics"].reshape(B * F, H, W))
    depths = [(1.0 / d).reshape(B, F, *d.shape[1:]) for d in disps]
    return depths, predict_poses(model, params, images)


def diagnostics(depth, T_src_tgt, depth_range: tuple[float, float]) -> dict:
    """What shows a run going wrong early, computed on the device with the step.

    ``depth_floor`` / ``depth_ceiling``: the fraction of target pixels within 2 % of the
    nearest / farthest depth the network can output (a scale trapped at the floor shows
    here first). ``pose_axis_angle``: the mean angle in degrees between the predicted
    translation to the next frame and the camera's optical axis (a forward-driving
    camera moves along it; a pose net in the sideways basin shows ~90).
    ``pose_sideways``: the mean signed angle of that translation towards +x, degrees.

    Args:
      depth: ``[B, H, W]`` predicted target depth (finest scale).
      T_src_tgt: ``[B, 2, 4, 4]`` predicted target-to-source transforms.
      depth_range: ``(nearest, farthest)`` of the disparity mapping.
    """
    lo, hi = depth_range
    t = G.se3_inverse(T_src_tgt[:, 1])[:, :3, 3]  # T_tgt_next: the motion to the next frame
    norm = jnp.linalg.norm(t, axis=-1) + 1e-12
    return {
        "depth_floor": jnp.mean((depth <= lo * 1.02).astype(jnp.float32)),
        "depth_ceiling": jnp.mean((depth >= hi / 1.02).astype(jnp.float32)),
        "pose_axis_angle": jnp.mean(jnp.degrees(jnp.arccos(jnp.clip(jnp.abs(t[:, 2]) / norm, 0.0, 1.0)))),
        "pose_sideways": jnp.mean(jnp.degrees(jnp.arctan2(t[:, 0], jnp.abs(t[:, 2])))),
    }


def _loss(params, model: Model, objective: ObjectiveConfig, ss_impl: str, batch, key, step=None):
    depths, T = forward(model, params, batch)
    B = batch["images"].shape[0]
    keys = jax.random.split(key, B)
    one = functools.partial(losses.objective, config=objective, ss_impl=ss_impl)
    total, terms, _ = jax.vmap(lambda im, d, T_, s, K, k: one(im, d, T_, s, K, key=k, step=step))(
        batch["images"], depths, T, batch["semantics"], batch["K"], keys
    )
    d0 = depths[0][:, 1]
    aux = {name: jnp.mean(v) for name, v in terms.items()}
    aux.update(depth_mean=jnp.mean(d0), depth_min=jnp.min(d0), depth_max=jnp.max(d0),
               pose_translation=jnp.mean(jnp.linalg.norm(T[..., :3, 3], axis=-1)),
               **diagnostics(d0, T, model.depth_config.depth_range()))
    return jnp.mean(total), aux


def train_step(state: TrainState, batch: dict, *, model: Model, objective: ObjectiveConfig,
               optimizer: optax.GradientTransformation, ss_impl: str = "auto") -> tuple[TrainState, dict]:
    """One optimizer step on the paper's objective, Eq. (15). Pure; jit it with
    ``make_train_step``.

    Args:
      state: the parameters, optimizer state, step and key.
      batch: ``images`` ``[B, 3, H, W, 3]`` (and ``inputs``, the networks' view, if
        jittered), ``semantics`` ``[B, 3, H, W]``, ``K`` ``[B, 3, 3]``.
      model: the networks (``sdjax.models.Model``).
      objective: the loss's config.
      optimizer: an Optax transformation (``sdjax.train.make_optimizer``).
      ss_impl: how the smoothed L_ss distance is computed (``losses.objective``).

    A step whose loss or gradient norm is not finite is not applied: the parameters and
    the optimizer state stay as they were (``step`` still counts it) and
    ``metrics["finite"]`` is False, so the loop can stop the run at its next look at the
    metrics without a host sync in every step.
    """
    key = jax.random.fold_in(jax.random.wrap_key_data(state.key), state.step)
    (loss, aux), grads = jax.value_and_grad(_loss, has_aux=True)(state.params, model, objective, ss_impl, batch, key,
                                                                 state.step)
    updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    grad_norm = optax.tree.norm(grads)
    finite = jnp.isfinite(loss) & jnp.isfinite(grad_norm)
    metrics = {"loss": loss, "grad_norm": grad_norm, "finite": finite, **aux}
    applied = state.replace(params=params, opt_state=opt_state, step=state.step + 1)
    skipped = state.replace(step=state.step + 1)
    # A cond, not a where: a select on every parameter changes how XLA fuses the Adam
    # arithmetic (different float rounding); the cond leaves the update's code as it was.
    return jax.lax.cond(finite, lambda: applied, lambda: skipped), metrics


def make_train_step(model: Model, objective: ObjectiveConfig, optimizer: optax.GradientTransformation, *,
                    ss_impl: str = "auto"):
    """``train_step`` bound to its model, loss config and optimizer: ``(state, batch) ->
    (state, metrics)``, jitted, the state's buffers donated.

    The same networks (equal graph definitions and configs), loss config, optimizer object
    and ``ss_impl`` give the same jitted function: a second run in one process (a notebook
    cell run again, a resume, a test) reuses the step traced and compiled for the first
    instead of tracing it again (seconds to tens of seconds)."""
    # A Model compares by identity; what defines it is its graphs and configs.
    key = (model.depth_graph, model.pose_graph, model.depth_config, model.pose_config, objective, optimizer, ss_impl)
    if key not in _STEPS:
        _STEPS[key] = jax.jit(functools.partial(train_step, model=model, objective=objective, optimizer=optimizer,
                                                ss_impl=ss_impl), donate_argnums=0)
    return _STEPS[key]


#: make_train_step's jitted steps, one per program, for the life of the process.
_STEPS: dict = {}


def check_finite(metrics: dict, step: int) -> dict:
    """Fetches one step's metrics to the host as floats; raises ``NonFiniteError`` naming
    the step and the terms if the loss or the gradient norm is not finite."""
    values = {k: float(np.asarray(v)) for k, v in jax.device_get(metrics).items() if k != "finite"}
    if not (np.isfinite(values["loss"]) and np.isfinite(values["grad_norm"])):
        terms = ", ".join(f"{k}={v:.4g}" for k, v in sorted(values.items()))
        raise NonFiniteError(f"non-finite loss or gradient at step {step}: {terms}")
    return values
