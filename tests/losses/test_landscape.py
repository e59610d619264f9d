"""Loss landscapes at the true geometry: every term is lowest at the truth.

A loss is right only if its minimum is the truth. On snippets of the synthetic world
with KITTI-like small flows (64 x 208, 1 m per frame, median flow 4 px; static streets,
label noise 0.5 as in training), with ground-truth depth and pose, each term is evaluated
along a depth-scale sweep (0.05x ... 20x and "everything at 100 m"), at the depth range
compressed and stretched about each frame's median and the depth blurred, and along each of the
six pose axes (the same velocity error on both adjacent pairs, at sizes a pose net really
errs by), averaged over four snippets. The analytic scene of the other loss tests has
large flows and missed what these find (the paper's minimum over sources in ``L_ss``, the
auto-mask's zero fill, ``L_3D`` in metres).

Where a term does not constrain a direction, the test says so and checks the invariance
instead; the term's docstring says why.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import losses as L
from sdjax import semantics as sem
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.losses import landscape as LS
from sdjax.losses.landscape import AXES, CLASS_PUSHES, RANGES, SCALES

H, W = 64, 208


@functools.lru_cache(maxsize=None)
def snippets(noise=0.5):
    """Four static snippets of two drives, depth with the sky at 100 m (the network's
    ceiling), float32."""
    world = dict(semantic_noise=noise, cars_ahead=0, cars_oncoming=0)
    a, b = SyntheticDrive(300_000, 8, H, W, **world), SyntheticDrive(300_001, 8, H, W, **world)
    return LS.true_geometry([a[1], a[3], a[5], b[2]])


@functools.lru_cache(maxsize=None)
def landscape(config=L.ObjectiveConfig(), noise=0.5):
    """``name -> {term: mean over the four snippets}`` for every probe (``sdjax.losses.landscape``)."""
    s = snippets(noise)
    values = LS.landscape(s["images"], s["depths"], s["T_src_tgt"], s["semantics"], s["K"], config=config)
    return {n: {k: float(np.mean(v)) for k, v in terms.items()} for n, terms in values.items()}


def _above_truth(values, term, names):
    """The candidates among ``names`` whose ``term`` is not above the truth's."""
    truth = values["truth"][term]
    return {n: values[n][term] for n in names if not values[n][term] > truth}


def _names(*, depth=True, far=True, shape=True, large=True, small=True, skip=()):
    names = []
    if depth:
        names += [f"depth x{k}" for k in SCALES]
    if far:
        names.append("everything far")
    if shape:
        names += [f"depth range ^{g}" for g in RANGES] + ["depth blurred"]
    for size, on in (("large", large), ("small", small)):
        if on:
            names += [f"{a} {sgn}{size}" for a in AXES for sgn in "+-" if a not in skip]
    return names


@pytest.mark.parametrize("term", ["img", "total"])
def test_photometric_and_total_are_lowest_at_the_truth_everywhere(term):
    values = landscape()
    assert _above_truth(values, term, _names()) == {}


def test_semantic_reconstruction_is_lowest_at_the_truth():
    values = landscape()
    # The trainable surrogate and the exact bracket (reported, not trained), both gated by
    # the auto-mask (the default): every candidate.
    assert _above_truth(values, "ss", _names()) == {}
    assert _above_truth(values, "ss_exact", _names()) == {}


def test_point_loss_is_lowest_at_the_truth_everywhere():
    assert _above_truth(landscape(), "3d", _names()) == {}


def test_point_loss_does_not_reward_shrinking_the_scene():
    s = snippets()
    D, T = jnp.asarray(s["depths"]), jnp.asarray(s["T_src_tgt"])
    for error in ("relative", "metric"):
        cfg = L.ObjectiveConfig(terms=("3d",), point_error=error)
        value = jax.jit(lambda k: jnp.mean(jax.vmap(  # noqa: E731
            lambda im, d, t, sem, K: L.objective(im, d, t, sem, K, config=cfg)[1]["3d"])(
            s["images"], D * k, T.at[..., :3, 3].multiply(k), s["semantics"], s["K"])))
        small, truth = float(value(0.05)), float(value(1.0))
        if error == "relative":
            np.testing.assert_allclose(small, truth, rtol=1e-4)
        else:  # the paper's metric pe: a 20x smaller scene scores 20x lower
            assert small < 0.1 * truth


def test_road_and_smoothness_do_not_depend_on_scale_or_pose():
    values = landscape()
    for term in ("road", "smooth"):
        truth = values["truth"][term]
        for n in _names(far=False, shape=False):
            np.testing.assert_allclose(values[n][term], truth, rtol=1e-4, atol=1e-7, err_msg=f"{term} at {n}")
    # Both are regularisers: a constant depth map satisfies them at least as well, and the
    # smoothness prefers a narrower or blurred depth (its weight keeps it out of the total's way:
    # test_photometric_and_total_are_lowest_at_the_truth_everywhere).
    assert values["everything far"]["smooth"] <= values["truth"]["smooth"]
    assert values["depth range ^0.7"]["smooth"] < values["truth"]["smooth"] < values["depth range ^1.3"]["smooth"]
    assert values["depth blurred"]["smooth"] < values["truth"]["smooth"]
    assert values["truth"]["road_exact"] == 0.0


def test_poles_and_cars_pushed_back_cost_every_term_but_l_3d_on_the_poles():
    """The trained networks put thin poles 2.0-2.4x too far (15-18 % of their depth error on
    KITTI's motion). Not the objective's preference: pushed back, the poles and the cars
    cost L_img, L_ss and the total. L_3D alone scores the poles pushed back lower (measured
    6.40e-3 against 6.54e-3): at the truth the two frames' depth maps disagree at a thin
    pole's edges (a pixel's sample in the other frame straddles pole and background), and
    pushing the pole towards its background narrows the gap; weighted, a fraction of what
    L_img charges (a 0.1 x 1.5e-4 fall against a 9.5e-4 rise)."""
    values = landscape()
    names = [f"{name} x{factor}" for _, name, factor in CLASS_PUSHES]
    assert names == ["poles x2.3", "cars x1.4"] and set(names) <= set(values)
    for term in ("img", "ss", "ss_exact", "total"):
        assert _above_truth(values, term, names) == {}, term
    truth, poles = values["truth"], values["poles x2.3"]
    assert poles["3d"] < truth["3d"] < values["cars x1.4"]["3d"]
    assert 0.1 * (truth["3d"] - poles["3d"]) < 0.1 * (poles["img"] - truth["img"])


def test_the_papers_minimum_over_sources_in_l_ss_is_not_lowest_at_the_truth():
    # Why sdjax reduces L_ss over the sources by a mean: with the paper's minimum (and the
    # bilinear surrogate with border samples counted) some wrong geometry scores lower.
    paper = L.ObjectiveConfig(ss_reduce="min", ss_surrogate="bilinear", ss_valid_only=False, automask_scope="img")
    values = landscape(paper)
    assert _above_truth(values, "ss", _names()) != {}
    assert _above_truth(values, "ss_exact", _names()) != {}


def test_the_auto_mask_zero_fill_prefers_sideways_motion_at_an_init_like_depth():
    # At a constant depth (a network's start) and the true speed, compare the true forward
    # translation with the same translation turned sideways. With the paper's zero fill a
    # masked pixel costs nothing, and the sideways warp, which explains fewer pixels,
    # scores lower; Monodepth2's identity fill prefers the truth.
    s = snippets()
    D = jnp.full_like(jnp.asarray(s["depths"]), 10.0)
    T_fwd = jnp.asarray(s["T_src_tgt"])
    t = T_fwd[..., :3, 3]
    side = jnp.stack([t[..., 2], t[..., 1], -t[..., 0]], axis=-1)  # turned 90 degrees about y
    T_side = T_fwd.at[..., :3, 3].set(side)

    @functools.partial(jax.jit, static_argnums=0)
    def _img(fill, T):
        cfg = L.ObjectiveConfig(terms=("img",), automask_fill=fill)
        return jnp.mean(jax.vmap(lambda im, d, tt, sem, K: L.objective(im, d, tt, sem, K, config=cfg)[1]["img"])(
            s["images"], D, T, s["semantics"], s["K"]))

    def img(fill, T):
        return float(_img(fill, T))

    assert img("identity", T_fwd) < img("identity", T_side)
    assert img("zero", T_side) < img("zero", T_fwd)


def test_the_smoothed_surrogate_does_not_charge_label_boundaries_at_sub_pixel_warps():
    # Exact labels. Bilinear one-hot interpolation equals the bracket where the warp lands
    # on pixel centres (the identity warp) but charges every boundary pixel at the truth's
    # fractional warp; the smoothed labels separate the truth from the identity warp more
    # sharply.
    # (The auto-mask gate off: the surrogates alone.)
    smoothed = landscape(L.ObjectiveConfig(automask_scope="img"), noise=0.0)
    bilinear = landscape(L.ObjectiveConfig(ss_surrogate="bilinear", automask_scope="img"), noise=0.0)
    identity, truth = bilinear["identity warp"], bilinear["truth"]
    np.testing.assert_allclose(identity["ss"], identity["ss_exact"], rtol=1e-5)
    assert truth["ss"] > 1.1 * truth["ss_exact"]
    ratio = lambda v: v["truth"]["ss"] / v["identity warp"]["ss"]  # noqa: E731
    assert ratio(smoothed) < 0.7 * ratio(bilinear)


def test_without_the_auto_mask_gate_every_term_but_l_ss_stays_lowest_at_the_truth():
    # automask_scope="img" (the paper: only L_img auto-masked). The default gate makes
    # auto-masked pixels cost their identity value in L_ss and drop out of L_3D; without it
    # L_ss is within label noise of the truth along the forward speed (semantic_loss).
    values = landscape(L.ObjectiveConfig(automask_scope="img"))
    for term in ("3d", "img", "total"):
        assert _above_truth(values, term, _names()) == {}, term
    assert _above_truth(values, "ss", _names(small=False)) == {}
    assert min(values[f"tz {s}small"]["ss"] for s in "+-") > 0.99 * values["truth"]["ss"]


def test_the_shape_probes_keep_each_frames_median_and_change_its_range():
    rng = np.random.default_rng(0)
    D = rng.uniform(2.0, 60.0, (2, 3, 16, 20)).astype(np.float32)
    D[1, 2] = 7.0  # a constant frame
    named = LS.probes(D, np.broadcast_to(np.eye(4, dtype=np.float32), (2, 2, 4, 4)))
    spread = lambda d: np.percentile(d, 95, axis=(-2, -1)) / np.percentile(d, 5, axis=(-2, -1))  # noqa: E731
    for g in RANGES:
        R = np.asarray(named[f"depth range ^{g}"][0])
        np.testing.assert_allclose(np.median(R, axis=(-2, -1)), np.median(D, axis=(-2, -1)), rtol=1e-5)
        np.testing.assert_allclose(spread(R), spread(D) ** g, rtol=0.05)
    blurred = np.asarray(named["depth blurred"][0])
    np.testing.assert_allclose(blurred[1, 2], 7.0, rtol=1e-5)
    assert np.all(spread(blurred)[spread(D) > 1.01] < spread(D)[spread(D) > 1.01])


def test_the_class_probes_push_only_their_class_and_only_where_it_is():
    rng = np.random.default_rng(1)
    D = rng.uniform(2.0, 60.0, (2, 3, 16, 20)).astype(np.float32)
    labels = np.full(D.shape, 2, np.int32)  # building
    labels[0, 1, 4:9, 5] = 5  # a pole in one frame
    T = np.broadcast_to(np.eye(4, dtype=np.float32), (2, 2, 4, 4))
    named = LS.probes(D, T, semantics=labels)
    assert "poles x2.3" in named and "cars x1.4" not in named  # no car pixel: no car probe
    P = np.asarray(named["poles x2.3"][0])
    pole = labels == 5
    np.testing.assert_allclose(P[pole], np.minimum(2.3 * D[pole], LS.FAR_M), rtol=1e-6)
    np.testing.assert_array_equal(P[~pole], D[~pole])
    assert "poles x2.3" not in LS.probes(D, T)  # without labels, no class probes
    with pytest.raises(ValueError, match="semantics must have the depths' shape"):
        LS.probes(D, T, semantics=labels[:, :2])


@pytest.mark.float64
def test_class_pull_is_the_derivative_in_log_depth_of_each_weighted_term():
    # Against central differences of each term with every pole pixel's depth scaled by
    # exp(+-eps), in float64. The auto-mask gates L_3D and L_ss by stop_gradient (the pull
    # is the training gradient, not the slope of the value): off here, so the two agree.
    # At the truth L_3D's L1 point error sits at its kink on consistent pixels: not there.
    s = {k: np.asarray(v, np.float64) if np.asarray(v).dtype.kind == "f" else v for k, v in snippets().items()}
    cfg = L.ObjectiveConfig(automask_scope="img")
    pull = LS.class_pull(**s, label=sem.POLE, factors=(1.0, 2.3), config=cfg)
    assert set(pull) == {1.0, 2.3} and set(pull[2.3]) == set(LS.PULL_TERMS)
    pole = np.asarray(s["semantics"]) == sem.POLE
    f = jax.jit(jax.vmap(lambda im, d, t, lab, k: L.objective(im, d, t, lab, k, key=None, config=cfg)[1]))
    eps = 1e-6
    for factor in (1.0, 2.3):
        pushed = np.where(pole, np.minimum(s["depths"] * factor, LS.FAR_M), s["depths"])
        up, down = (f(s["images"], np.where(pole, pushed * np.exp(e), pushed), s["T_src_tgt"], s["semantics"], s["K"])
                    for e in (eps, -eps))
        for term in ("img", "ss", "3d") if factor != 1.0 else ("img", "ss"):
            slope = cfg.weight(term) * (np.asarray(up[term]) - np.asarray(down[term])) / (2 * eps)
            np.testing.assert_allclose(pull[factor][term], slope, rtol=1e-3, atol=1e-9, err_msg=f"{term} x{factor}")
    # Pushed back, the poles are pulled in by L_img on every snippet.
    assert np.all(pull[2.3]["img"] > 0)


def test_class_pull_names_a_bad_argument():
    s = snippets()
    with pytest.raises(ValueError, match="class_pull: argument `depths`"):
        LS.class_pull(s["images"], s["depths"][:, :2], s["T_src_tgt"], s["semantics"], s["K"], label=sem.POLE,
                      factors=(1.0,))
