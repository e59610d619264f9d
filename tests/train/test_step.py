"""The pure train step: it runs, it changes the parameters, the NaN guard, one jitted step per program.

One device against two: ``tests/train/test_distributed.py``."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.data.pipeline import SyntheticSource
from sdjax.train import NonFiniteError, check_finite, create, make_optimizer, make_train_step, shard
from tests.train.tiny import TINY


@functools.lru_cache(maxsize=None)
def _setup():
    model, state = create(TINY)
    d = TINY.data
    source = SyntheticSource(seed=0, drives=d.train_drives, frames=d.frames_per_drive, height=TINY.height,
                             width=TINY.width, semantic_noise=d.semantic_noise)
    return model, make_train_step(model, TINY.loss, make_optimizer(TINY)), source


def test_one_step_runs_changes_params_and_reports_finite_metrics():
    model, step, source = _setup()
    _, state = create(TINY)
    before = jax.tree.map(np.array, state.params)
    state, metrics = step(*shard(state, source.batch(0, TINY.batch_size)))
    assert bool(metrics["finite"])
    values = check_finite(metrics, 1)
    assert int(state.step) == 1 and "finite" not in values
    for name in ("loss", "img", "ss", "ss_exact", "3d", "road", "road_exact", "smooth", "grad_norm", "depth_mean",
                 "depth_floor", "depth_ceiling", "pose_axis_angle", "pose_sideways", "automask"):
        assert np.isfinite(values[name]), name
    assert values["grad_norm"] > 0
    # The pose head starts at zero: step 1 moves it and the depth net; step 2 the pose trunk too.
    changed = jax.tree.map(lambda a, b: not np.array_equal(a, np.asarray(b)), before, state.params)
    assert all(jax.tree.leaves(changed["depth"])) and all(jax.tree.leaves(changed["pose"]["head"]))
    state, _ = step(*shard(state, source.batch(1, TINY.batch_size)))
    changed = jax.tree.map(lambda a, b: not np.array_equal(a, np.asarray(b)), before, state.params)
    assert all(jax.tree.leaves(changed))


def test_diagnostics_see_the_floor_and_the_sideways_basin():
    from sdjax.train.step import diagnostics

    depth = np.full((2, 4, 5), 10.0, np.float32)
    depth[0, 0] = 0.1  # one row of one image at the floor
    forward = np.tile(np.eye(4, dtype=np.float32), (2, 2, 1, 1))
    forward[:, 1, 2, 3] = -1.0  # T_tgt_next = inverse: the camera moves 1 m along +z
    d = jax.device_get(diagnostics(depth, forward, (0.0999, 100.0)))
    np.testing.assert_allclose(d["depth_floor"], 5 / 40)
    assert float(d["depth_ceiling"]) == 0.0
    np.testing.assert_allclose(d["pose_axis_angle"], 0.0, atol=1e-3)
    sideways = forward.copy()
    sideways[:, 1, :3, 3] = [-1.0, 0.0, 0.0]
    d = jax.device_get(diagnostics(depth, sideways, (0.0999, 100.0)))
    np.testing.assert_allclose(d["pose_axis_angle"], 90.0, atol=1e-3)
    np.testing.assert_allclose(d["pose_sideways"], 90.0, atol=1e-3)


def test_nan_guard_fires_on_a_poisoned_batch():
    model, step, source = _setup()
    _, state = create(TINY)
    batch = source.batch(0, TINY.batch_size)
    batch["images"] = batch["images"].copy()
    batch["images"][0, 1, 5, 5] = np.nan
    before = jax.tree.map(np.array, (state.params, state.opt_state))
    state, metrics = step(*shard(state, batch))
    # Caught on the device: the update is not applied, the flag says so.
    assert not bool(metrics["finite"]) and int(state.step) == 1
    kept = jax.tree.map(lambda a, b: np.array_equal(a, np.asarray(b)), before, (state.params, state.opt_state))
    assert all(jax.tree.leaves(kept))
    with pytest.raises(NonFiniteError, match=r"at step 7: .*loss=nan"):
        check_finite(metrics, 7)


def test_batch_is_a_pure_function_of_the_step():
    _, _, source = _setup()
    a, b = source.batch(5, 2), source.batch(5, 2)
    np.testing.assert_array_equal(a["images"], b["images"])
    assert not np.array_equal(source.batch(6, 2)["images"], a["images"])


def test_the_same_program_gives_the_same_jitted_step_and_another_does_not():
    """A second run in one process reuses the traced step; a changed kernel, loss setting
    or learning rate gets its own."""
    from sdjax.config import override
    from sdjax.train import build_model

    model, step, _ = _setup()
    again, _ = build_model(override(TINY, ["seed=3", "steps=99"]))  # neither changes the program
    assert again is not model and make_train_step(again, TINY.loss, make_optimizer(override(TINY, ["steps=99"]))) is step
    fast, _ = build_model(override(TINY, ["runtime.conv_impl=fast"]))
    assert make_train_step(fast, TINY.loss, make_optimizer(TINY)) is not step
    no_mask = override(TINY, ["loss.automask=false"])
    assert make_train_step(model, no_mask.loss, make_optimizer(TINY)) is not step
    assert make_train_step(model, TINY.loss, make_optimizer(override(TINY, ["lr=2e-3"]))) is not step
    assert make_train_step(model, TINY.loss, make_optimizer(TINY), ss_impl="xla") is not step
    assert make_train_step(model, TINY.loss, make_optimizer(override(TINY, ["eps=1e-6"]))) is not step
    cosine = override(TINY, ["lr_schedule=cosine"])
    assert make_optimizer(override(cosine, ["steps=20"])) is not make_optimizer(cosine)  # the schedule's length


def test_adams_epsilon_is_the_configs():
    # Adam's first update is -lr g / (|g| + eps): epsilon decides how far a weight whose
    # gradient is near it moves.
    from sdjax.config import override

    params = {"w": jnp.zeros(3)}
    g = jnp.asarray([1e-8, 1e-6, 1e-3])
    for eps in (1e-8, 1e-6):
        opt = make_optimizer(override(TINY, [f"eps={eps}", "lr=1.0"]))
        update, _ = opt.update({"w": g}, opt.init(params), params)
        np.testing.assert_allclose(-update["w"], g / (g + eps), rtol=1e-5)


def test_pose_lr_factor_scales_only_the_pose_networks_steps():
    # Adam's first step moves every weight by lr (sign of its gradient): with the factor,
    # the pose network's by factor x lr and the depth network's still by lr.
    from sdjax.config import override

    params = {"depth": {"w": jnp.zeros(3)}, "pose": {"head": {"w": jnp.zeros(2)}}}
    grads = {"depth": {"w": jnp.asarray([1.0, -2.0, 3.0])}, "pose": {"head": {"w": jnp.asarray([-1.0, 0.5])}}}
    for factor in (1.0, 3.0):
        opt = make_optimizer(override(TINY, [f"pose_lr_factor={factor}", "lr=0.01"]))
        update, _ = opt.update(grads, opt.init(params), params)
        np.testing.assert_allclose(update["depth"]["w"], -0.01 * np.sign(grads["depth"]["w"]), rtol=1e-5)
        np.testing.assert_allclose(update["pose"]["head"]["w"], -0.01 * factor * np.sign(grads["pose"]["head"]["w"]),
                                   rtol=1e-5)
    with pytest.raises(ValueError, match="pose_lr_factor"):
        override(TINY, ["pose_lr_factor=0"])
