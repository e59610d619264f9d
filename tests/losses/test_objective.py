"""The total objective: truth vs errors, symmetry, finite gradients, batching, config."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import losses as L
from tests.losses import scenes

CFG = L.ObjectiveConfig()


@functools.lru_cache(maxsize=None)
def _jitted(config=CFG):
    return jax.jit(lambda im, d, T, sem, K, key: L.objective(im, d, T, sem, K, key=key, config=config))


def _run(scene, depths=None, T=None, config=CFG, key=0):
    depths = scene.depths if depths is None else depths
    T = scenes.poses(scene) if T is None else T
    return _jitted(config)(scene.images, depths, T, scene.semantics, scene.K, jax.random.key(key))


def test_truth_gives_small_terms_that_grow_with_wrong_depth_or_pose():
    s = scenes.static_scene()
    _, truth, maps = _run(s)
    # L_img away from the image borders: near zero on most pixels (what remains is the far,
    # grazing road, which resamples differently between frames even anti-aliased, and the
    # car's occlusion edges).
    interior = np.asarray(maps["img_loss"])[3:-3, 3:-3]
    assert float(np.median(interior)) < 0.01
    # ss_exact, a mean over the sources: the pixels occluded in one of them (large flows).
    assert float(truth["ss_exact"]) < 0.08 and float(truth["road_exact"]) == 0.0
    for depths, T in [(s.depths * 0.5, None), (s.depths * 2.0, None), (None, scenes.perturb(scenes.poses(s), [0.3, 0.0, 0.0, 0.0, 0.03, 0.0]))]:
        _, wrong, wmaps = _run(s, depths, T)
        assert float(np.asarray(wmaps["img_loss"])[3:-3, 3:-3].mean()) > 3 * float(interior.mean())
        assert float(wrong["img"]) > 3 * float(truth["img"])
        # L_3D's mean at the truth is held up by pixels beside depth edges (the poles),
        # where bilinear sampling blends near and far source depth; its median is ~0. (Relative
        # to depth, the error of a 2x too far scene grows less than in metres.)
        assert float(wrong["3d"]) > 1.5 * float(truth["3d"])
        assert float(np.median(wmaps["3d_loss"])) > 100 * float(np.median(maps["3d_loss"])) + 1e-3
    _, wrong, _ = _run(s, s.depths * 0.5)
    assert float(wrong["ss_exact"]) > 1.5 * float(truth["ss_exact"])


def test_swapping_the_sources_leaves_the_objective_unchanged():
    s = scenes.moving_car_scene()
    T = scenes.poses(s)
    a_total, a, _ = _run(s)
    flip = [2, 1, 0]
    b_total, b, _ = _jitted()(s.images[flip], s.depths[flip], T[[1, 0]], s.semantics[flip], s.K, jax.random.key(0))
    for name in a:
        np.testing.assert_allclose(b[name], a[name], rtol=1e-6, err_msg=name)


def test_terms_are_switchable_and_weighted():
    s = scenes.static_scene()
    cfg = L.ObjectiveConfig(terms=("img", "smooth"))
    total, terms, _ = _run(s, config=cfg)
    assert set(terms) == {"img", "smooth", "automask", "mismatch", "total"}
    np.testing.assert_allclose(total, terms["img"] + 1e-3 * terms["smooth"], rtol=1e-6)
    total_all, all_terms, _ = _run(s)
    expected = sum(w * all_terms[t] for t, w in zip(L.TERMS, (1.0, 0.1, 0.1, 0.1, 1e-3)))
    np.testing.assert_allclose(total_all, expected, rtol=1e-6)


def test_multiscale_depths_are_upsampled_and_averaged():
    s = scenes.static_scene()
    pyramid = [s.depths[:, :: 2**k, :: 2**k] for k in range(4)]
    T = scenes.poses(s)
    total, terms, maps = jax.jit(lambda d: L.objective(s.images, d, T, s.semantics, s.K))(pyramid)
    assert maps["depth"].shape == (48, 160)
    single = [jax.jit(lambda d: L.objective(s.images, d, T, s.semantics, s.K))(p)[1] for p in pyramid]
    # Coarse scales are upsampled to full resolution, so a mean over scales of single-scale runs:
    for name in ("img", "3d", "ss"):
        np.testing.assert_allclose(terms[name], np.mean([t[name] for t in single]), rtol=1e-5)
    # ... except smoothness, computed at each scale's own size and weighted by 1/2^s.
    np.testing.assert_allclose(terms["smooth"], np.mean([t["smooth"] / 2**k for k, t in enumerate(single)]), rtol=1e-5)
    # config.scales keeps the finest few: the same as handing those alone.
    for n in (1, 2):
        kept = jax.jit(lambda d: L.objective(s.images, d, T, s.semantics, s.K, config=L.ObjectiveConfig(scales=n)))
        first = jax.jit(lambda d: L.objective(s.images, d, T, s.semantics, s.K))(pyramid[:n])[1]
        for name, value in kept(pyramid)[1].items():
            np.testing.assert_allclose(value, first[name], rtol=1e-6, err_msg=f"{name}, {n} scales")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="ObjectiveConfig.scales: must be a whole number of scales >= 1"):
            L.ObjectiveConfig(scales=bad)


@pytest.mark.parametrize("case,pose", [
    ("zero motion", "identity"),
    ("out of view", [40.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
    ("behind the camera", [0.0, 0.0, -60.0, 0.0, 0.0, 0.0]),
    ("truth", None),
])
def test_gradients_are_finite(case, pose):
    s = scenes.moving_car_scene()
    T = scenes.poses(s)
    if pose == "identity":
        T = np.stack([np.eye(4, dtype=np.float32)] * 2)
    elif pose is not None:
        T = scenes.perturb(T, pose)
    gd, gT = _grad()(s.images, s.depths, T, s.semantics, s.K)
    assert np.all(np.isfinite(gd)), case
    assert np.all(np.isfinite(gT)), case
    assert float(jnp.abs(gd).max()) > 0, case


@functools.lru_cache(maxsize=None)
def _grad():
    def total(im, d, T, sem, K):
        return L.objective(im, d, T, sem, K, key=jax.random.key(0))[0]

    return jax.jit(jax.grad(total, argnums=(1, 2)))


def test_jit_vmap_matches_a_python_loop():
    a, b = scenes.static_scene(), scenes.moving_car_scene()
    batch = [np.stack([x, y]) for x, y in [(a.images, b.images), (a.depths, b.depths), (scenes.poses(a), scenes.poses(b)),
                                           (a.semantics, b.semantics), (a.K, b.K)]]
    keys = jax.random.split(jax.random.key(3), 2)
    fn = jax.jit(jax.vmap(lambda im, d, T, sem, K, k: L.objective(im, d, T, sem, K, key=k)))
    totals, terms, _ = fn(*batch, keys)
    # One example at a time, jitted too (eagerly, each of its few hundred operations would
    # compile on its own). float32, and XLA fuses the batched and the single computation
    # differently: agreement to a few float32 ulps of the sums involved.
    one = jax.jit(lambda im, d, T, sem, K, k: L.objective(im, d, T, sem, K, key=k))
    for i in range(2):
        t, ti, _ = one(*[x[i] for x in batch], keys[i])
        np.testing.assert_allclose(totals[i], t, rtol=1e-4)
        for name in ti:
            np.testing.assert_allclose(terms[name][i], ti[name], rtol=1e-4, atol=1e-7, err_msg=name)


@pytest.mark.parametrize("kwargs,match", [
    ({"terms": ("img", "flow")}, "terms"),
    ({"terms": ()}, "terms"),
    ({"b": 0.5}, "b"),
    ({"h": 0.0}, "h"),
    ({"alpha": 1.5}, "alpha"),
    ({"w_ss": -0.1}, "w_ss"),
])
def test_bad_config_is_named(kwargs, match):
    with pytest.raises(ValueError, match=f"ObjectiveConfig.{match}"):
        L.ObjectiveConfig(**kwargs)


def test_bad_input_is_named():
    s = scenes.static_scene()
    with pytest.raises(ValueError, match=r"objective: argument `T_src_tgt` must have shape \[2, 4, 4\]"):
        L.objective(s.images, s.depths, scenes.poses(s)[0], s.semantics, s.K)
    with pytest.raises(ValueError, match=r"objective: argument `semantics` must have shape \[3, H, W\] with H=48"):
        L.objective(s.images, s.depths, scenes.poses(s), s.semantics[:, :10], s.K)
