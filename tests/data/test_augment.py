"""sdjax's turn augmentation: the turned snippet is the same scene seen by a yawing camera."""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sdjax import geometry as G, sampling
from sdjax.config import load_config
from sdjax.data.augment import augment
from sdjax.data.pipeline import make_source, turn_snippet
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.data.synthetic.world import heading, yaw_matrix

h, w = 48, 160


@pytest.fixture(scope="module")
def snippet():
    return SyntheticDrive(3, 3, h, w)[0]


def _warp_error(snip, T, source):
    """Mean L1 error of the source warped into the target with the true depth and ``T``, on
    the target's static, non-sky pixels that land inside the source."""
    depth, K = snip["depth"][1].astype(np.float64), np.asarray(snip["K"], np.float64)
    uv, _, valid = G.reproject(jnp.asarray(depth), jnp.asarray(T), jnp.asarray(K))
    values, inside = sampling.bilinear(jnp.asarray(source), uv)
    keep = np.asarray(valid & inside) & ~snip["dynamic"][1] & ~snip["sky"][1]
    return float(np.abs(np.asarray(values) - snip["images"][1])[keep].mean())


@pytest.mark.float64
@pytest.mark.parametrize("degrees", [1.5, -3.0])
def test_the_turned_sources_are_explained_by_the_turned_poses(snippet, degrees):
    """With the true depth, ``R_k @ T_src_tgt`` warps each turned source onto the target
    about as well as the true pose warps the original (only the resampling's blur is
    added), and the un-turned pose does it 2.5 times worse or more."""
    images, labels, R = turn_snippet(snippet["images"], snippet["semantics"], snippet["K"], degrees)
    for s, k in ((0, 0), (1, 2)):
        T = snippet["T_src_tgt"][s].astype(np.float64)
        R_k = np.eye(4)
        R_k[:3, :3] = R[k]
        plain, turned, ignored = (_warp_error(snippet, T, snippet["images"][k]),
                                  _warp_error(snippet, R_k @ T, images[k]), _warp_error(snippet, T, images[k]))
        assert turned < 1.35 * plain and ignored > 2.5 * turned, (k, plain, turned, ignored)
    np.testing.assert_array_equal(images[1], snippet["images"][1])
    np.testing.assert_array_equal(labels[1], snippet["semantics"][1])
    assert set(np.unique(labels)) <= set(np.unique(snippet["semantics"]))  # labels are moved, never blended
    np.testing.assert_allclose(R[1], np.eye(3))
    np.testing.assert_allclose(R[2], yaw_matrix(-np.radians(degrees)))


def test_no_turn_changes_nothing(snippet):
    images, labels, R = turn_snippet(snippet["images"], snippet["semantics"], snippet["K"], 0.0)
    np.testing.assert_allclose(images, snippet["images"], atol=1e-6)
    np.testing.assert_array_equal(labels, snippet["semantics"])
    np.testing.assert_allclose(R, np.broadcast_to(np.eye(3), (3, 3, 3)))


@settings(max_examples=50, deadline=None)
@given(st.floats(-20, 20), st.floats(0.5, 200), st.floats(0, w - 1), st.floats(0, h - 1))
def test_the_homography_is_the_rotation_at_every_depth(degrees, depth, u, v):
    """``K R K^-1`` moves a pixel where the turned camera sees its point, whatever its depth."""
    K = np.array([[0.58 * w, 0, (w - 1) / 2], [0, 1.92 * h, (h - 1) / 2], [0, 0, 1]])
    a = np.radians(degrees)
    R = yaw_matrix(a)
    point = depth * np.linalg.solve(K, [u, v, 1.0])
    seen = K @ (R @ point)
    moved = K @ R @ np.linalg.solve(K, [u, v, 1.0])
    np.testing.assert_allclose(seen[:2] / seen[2], moved[:2] / moved[2], rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(yaw_matrix(a) @ yaw_matrix(-a / 2), yaw_matrix(a / 2), atol=1e-12)
    np.testing.assert_allclose(heading(R), a, atol=1e-12)


def test_a_positive_turn_turns_right(snippet):
    """A camera turned right sees what was straight ahead on its left (x < 0)."""
    _, _, R = turn_snippet(snippet["images"], snippet["semantics"], snippet["K"], 10.0)
    assert (R[2] @ [0.0, 0.0, 1.0])[0] < 0 and (R[0] @ [0.0, 0.0, 1.0])[0] > 0


def test_a_source_with_the_turn_turns_about_half_its_snippets():
    """``data.turn_degrees`` reaches the batches: about half the snippets have turned sources,
    every target frame is the one the plain source gives, and with 0 nothing changes."""
    base = ["data.train_drives=1", "data.frames_per_drive=5", "height=32", "width=96"]
    plain = make_source(load_config("synthetic_small", base)).batch(0, 16)
    turned = make_source(load_config("synthetic_small", base + ["data.turn_degrees=3"])).batch(0, 16)
    off = make_source(load_config("synthetic_small", base + ["data.turn_degrees=0"])).batch(0, 16)
    for key in plain:
        np.testing.assert_array_equal(off[key], plain[key])
    np.testing.assert_array_equal(turned["images"][:, 1], plain["images"][:, 1])
    changed = [not np.array_equal(turned["images"][b], plain["images"][b]) for b in range(16)]
    assert 3 <= sum(changed) <= 13, changed


def test_augment_draws_the_turn_last():
    """The turn's draws come after the flip's and the jitter's, so a run without it gets the
    batches it always did."""
    snip = SyntheticDrive(3, 3, h, w)[0]
    args = (snip["images"], snip["semantics"], np.asarray(snip["K"], np.float32))
    for seed in range(8):
        a = augment(*args, np.random.default_rng(seed), flip=True, jitter=True)
        b = augment(*args, np.random.default_rng(seed), flip=True, jitter=True, turn_degrees=3.0)
        np.testing.assert_array_equal(a["images"][1], b["images"][1])  # the same flip
        np.testing.assert_array_equal(a["K"], b["K"])


@pytest.mark.parametrize("value", ["-1", "nan", "45"])
def test_bad_turn_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"data\.turn_degrees.*\[0, 30\]"):
        load_config("synthetic_small", [f"data.turn_degrees={value}"])


def test_the_ramp_starts_the_turn_at_zero():
    """With ``data.turn_ramp`` the largest turn grows from 0: the first step's batch is the
    plain one, a step past the ramp turns sources as the un-ramped source does."""
    base = ["data.train_drives=1", "data.frames_per_drive=5", "height=32", "width=96", "data.turn_degrees=3"]
    ramped = make_source(load_config("synthetic_small", base + ["data.turn_ramp=100"]))
    full = make_source(load_config("synthetic_small", base))
    plain = make_source(load_config("synthetic_small", base[:-1]))
    first, plain_first = ramped.batch(0, 8), plain.batch(0, 8)
    for key, value in first.items():
        np.testing.assert_array_equal(value, plain_first[key])
    late, full_late = ramped.batch(150, 8), full.batch(150, 8)
    for key, value in late.items():
        np.testing.assert_array_equal(value, full_late[key])
    halfway, past, unturned = (source.batch(50, 8)["images"] for source in (ramped, full, plain))
    turned = [not np.array_equal(halfway[b], unturned[b]) for b in range(8)]
    assert any(turned) and not np.array_equal(halfway[turned], past[turned])  # the same draws, half the turn


@pytest.mark.parametrize("value", ["-1", "2.5"])
def test_bad_ramp_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"data\.turn_ramp"):
        load_config("synthetic_small", [f"data.turn_ramp={value}"])
