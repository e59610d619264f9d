"""One training step: a pure function, jitted with buffer donation.

``train_step(state, batch) -> (state, metrics)`` runs unchanged on one CPU in the tests
and, sharded over a device mesh, on accelerators: the batch is split along its first axis
and the parameters are replicated (``shard``); XLA inserts the gradient all-reduce.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import NamedSharding, PartitionSpec
from orbax.checkpoint import multihost

from sdjax import geometry as G
from sdjax import losses
from sdjax.models import Model, predict_disparities, predict_poses
from sdjax.train.state import TrainState, make_optimizer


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


def _loss(params, model: Model, batch, key, step=None):
    depths, T = forward(model, params, batch)
    B = batch["images"].shape[0]
    keys = jax.random.split(key, B)
    objective = functools.partial(losses.objective, config=model.config.loss)
    total, terms, _ = jax.vmap(lambda im, d, T_, s, K, k: objective(im, d, T_, s, K, key=k, step=step))(
        batch["images"], depths, T, batch["semantics"], batch["K"], keys
    )
    d0 = depths[0][:, 1]
    aux = {name: jnp.mean(v) for name, v in terms.items()}
    aux.update(depth_mean=jnp.mean(d0), depth_min=jnp.min(d0), depth_max=jnp.max(d0),
               pose_translation=jnp.mean(jnp.linalg.norm(T[..., :3, 3], axis=-1)),
               **diagnostics(d0, T, model.config.depth.depth_range()))
    return jnp.mean(total), aux


def train_step(model: Model, optimizer: optax.GradientTransformation, state: TrainState,
               batch: dict) -> tuple[TrainState, dict]:
    """One Adam step on the paper's objective. Pure; jit it with ``make_train_step``.

    A step whose loss or gradient norm is not finite is not applied: the parameters and
    the optimizer state stay as they were (``step`` still counts it) and
    ``metrics["finite"]`` is False, so the loop can stop the run at its next look at the
    metrics without a host sync in every step.
    """
    key = jax.random.fold_in(jax.random.wrap_key_data(state.key), state.step)
    (loss, aux), grads = jax.value_and_grad(_loss, has_aux=True)(state.params, model, batch, key, state.step)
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


def make_train_step(model: Model, optimizer: optax.GradientTransformation | None = None):
    """``train_step`` bound to ``model`` and ``optimizer`` (default: the config's,
    ``make_optimizer(model.config)``), jitted, the state's buffers donated."""
    optimizer = make_optimizer(model.config) if optimizer is None else optimizer
    return jax.jit(functools.partial(train_step, model, optimizer), donate_argnums=0)


def mesh():
    """A 1-D data-parallel mesh over every device (of every process).

    Auto axis type: XLA propagates the shardings (batch split, parameters replicated) and
    inserts the gradient all-reduce, so the step's code has no sharding in it.
    """
    return jax.make_mesh((jax.device_count(),), ("data",), axis_types=(jax.sharding.AxisType.Auto,))


def process_rows(batch_size: int) -> tuple[int, int]:
    """The rows ``(lo, hi)`` of a global batch that this process loads and feeds."""
    per = batch_size // jax.process_count()
    return jax.process_index() * per, (jax.process_index() + 1) * per


#: How long a process waits at a barrier for the others (building the model, compiling).
BARRIER_TIMEOUT_S = 900
_barriers = itertools.count()


def barrier(name: str, *, timeout: float = BARRIER_TIMEOUT_S) -> None:
    """Waits until every process reaches ``name`` (a no-op with one process).

    A barrier of the coordination service, not a collective: on CPU, gloo gives each
    process only 30 s to join the first collective, less than building or compiling the
    model may differ by between processes; after that first one, a collective waits.
    """
    if jax.process_count() > 1:  # a barrier's key may be used once: number them
        key = f"sdjax {next(_barriers)}: {name}"
        multihost.get_barrier_sync_fn()(key=key, timeout_ms=int(timeout * 1000))


def replicate(state: TrainState, m=None) -> TrainState:
    """Places the state replicated over ``m`` (once per run: the step keeps it there).

    With several processes, each holds the same host copy (same seed, or the same
    checkpoint) and JAX checks that they agree; the processes meet at a ``barrier`` first.
    """
    barrier("replicate the state")
    return jax.device_put(state, NamedSharding(m or mesh(), PartitionSpec()))


def shard_batch(batch: dict, m=None) -> dict:
    """Places the batch split along its first axis over ``m``.

    With one process ``batch`` is the global batch. With several (multi-host, after
    ``jax.distributed.initialize()``), ``batch`` is this process's rows of it
    (``process_rows``), assembled into the global array without any process holding all
    of it.
    """
    m = m or mesh()
    data = NamedSharding(m, PartitionSpec("data"))
    n = m.devices.size
    B = batch["images"].shape[0] * jax.process_count()
    if B % n:
        raise ValueError(f"batch_size {B} must be divisible by the number of devices ({n})")
    if jax.process_count() > 1:
        return {k: jax.make_array_from_process_local_data(data, np.asarray(v)) for k, v in batch.items()}
    return jax.device_put(batch, data)


def shard(state: TrainState, batch: dict, m=None) -> tuple[TrainState, dict]:
    """``(replicate(state, m), shard_batch(batch, m))``: both placed for the step."""
    m = m or mesh()
    return replicate(state, m), shard_batch(batch, m)


def check_finite(metrics: dict, step: int) -> dict:
    """Fetches one step's metrics to the host as floats; raises ``NonFiniteError`` naming
    the step and the terms if the loss or the gradient norm is not finite."""
    values = {k: float(np.asarray(v)) for k, v in jax.device_get(metrics).items() if k != "finite"}
    if not (np.isfinite(values["loss"]) and np.isfinite(values["grad_norm"])):
        terms = ", ".join(f"{k}={v:.4g}" for k, v in sorted(values.items()))
        raise NonFiniteError(f"non-finite loss or gradient at step {step}: {terms}")
    return values
