"""Weights from one network into another: one to one, across the semantic encoder, and
clear errors on shapes that differ."""

import dataclasses
import functools

import jax
import numpy as np
import pytest
from flax import nnx

from sdjax.models import DepthNet, PoseNet
from sdjax.models.model import init_model as _init_model, predict_disparities
from sdjax.models.warm_start import transfer
from tests.train.tiny import TINY

RGB = dataclasses.replace(TINY, data=dataclasses.replace(TINY.data, semantics="none"))


def _with_seed(config, seed):
    return dataclasses.replace(config, seed=seed)


def init_model(config):
    return _init_model(config.depth, config.pose, seed=config.seed)


def _zeros(config):
    """Parameters of ``config``'s networks with their shapes and zero values, built
    abstractly: the shape checks read no values, and nothing is compiled for them."""
    abstract = {name: nnx.split(nnx.eval_shape(lambda: net(cfg, rngs=nnx.Rngs(0))), nnx.Param)[1]
                for name, net, cfg in (("depth", DepthNet, config.depth), ("pose", PoseNet, config.pose))}
    return jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), abstract)


def _disparities(model, params, images, labels):
    # Jitted: eagerly every operation of the network is compiled on its own (minutes).
    return jax.jit(functools.partial(predict_disparities, model))(params, images, labels)


def _leaves(tree):
    return {jax.tree_util.keystr(k): np.asarray(v) for k, v in jax.tree_util.tree_flatten_with_path(tree)[0]}


def test_same_architecture_takes_every_weight():
    _, source = init_model(_with_seed(TINY, 1))
    _, target = init_model(_with_seed(TINY, 2))
    out, notes = transfer(source, target, source_depth=TINY.depth, target_depth=TINY.depth)
    assert notes == []
    got, want = _leaves(out), _leaves(source)
    assert got.keys() == want.keys()
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])


def _inputs(config, n=2):
    key = jax.random.key(0)
    images = jax.random.uniform(key, (n, config.height, config.width, 3))
    labels = jax.random.randint(jax.random.fold_in(key, 1), (n, config.height, config.width), 0, 19)
    return images, labels


def test_rgb_only_checkpoint_into_a_dual_network_computes_the_same_depth():
    """The semantic path starts at zero in the decoder, so nothing changes at first."""
    rgb_model, rgb = init_model(_with_seed(RGB, 1))
    dual_model, fresh = init_model(_with_seed(TINY, 2))
    out, notes = transfer(rgb, fresh, source_depth=RGB.depth, target_depth=TINY.depth)
    assert len(notes) == 1 and "semantic encoder starts fresh" in notes[0]
    images, labels = _inputs(TINY)
    want = _disparities(rgb_model, rgb, images, None)
    got = _disparities(dual_model, out, images, labels)
    for w, g in zip(want, got):
        np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-6)
    # The semantic encoder kept its own (fresh) weights.
    fresh_sem, out_sem = _leaves(fresh["depth"]["sem"]), _leaves(out["depth"]["sem"])
    for k in fresh_sem:
        np.testing.assert_array_equal(out_sem[k], fresh_sem[k])


def test_dual_checkpoint_into_a_map_free_network_takes_rgb_encoder_decoder_and_pose():
    _, dual = init_model(_with_seed(TINY, 1))
    rgb_model, fresh = init_model(_with_seed(RGB, 2))
    out, notes = transfer(dual, fresh, source_depth=TINY.depth, target_depth=RGB.depth)
    assert len(notes) == 1 and "semantic encoder is not used" in notes[0] and "pose net taken" in notes[0]
    for part in ("pose",):
        a, b = _leaves(out[part]), _leaves(dual[part])
        assert all(np.array_equal(a[k], b[k]) for k in b)
    a, b = _leaves(out["depth"]["rgb"]), _leaves(dual["depth"]["rgb"])
    assert all(np.array_equal(a[k], b[k]) for k in b)
    # The decoder's first layer keeps the rows of the RGB features, in order.
    src_k = np.asarray(dual["depth"]["upconvs"][0]["kernel"][...])
    got_k = np.asarray(out["depth"]["upconvs"][0]["kernel"][...])
    n = got_k.shape[2]
    assert src_k.shape[2] == 2 * n
    np.testing.assert_array_equal(got_k, src_k[:, :, :n])
    # An iconv with a skip and a disparity input: [up | rgb | sem | disp] -> [up | rgb | disp].
    src_i = np.asarray(dual["depth"]["iconvs"][4]["kernel"][...])
    got_i = np.asarray(out["depth"]["iconvs"][4]["kernel"][...])
    up = np.asarray(dual["depth"]["upconvs"][4]["kernel"][...]).shape[3]
    skip = (src_i.shape[2] - up - 1) // 2
    np.testing.assert_array_equal(got_i, np.concatenate([src_i[:, :, :up + skip], src_i[:, :, -1:]], axis=2))
    # It is a working RGB-only network.
    images, _ = _inputs(RGB)
    assert all(np.isfinite(d).all() for d in _disparities(rgb_model, out, images, None))


def test_a_different_width_is_an_error_naming_the_layer():
    wide = dataclasses.replace(TINY, depth=dataclasses.replace(TINY.depth, width=0.25))
    source, target = _zeros(wide), _zeros(TINY)
    with pytest.raises(ValueError, match=r"layer depth/(rgb|sem|upconvs|iconvs|predict)/.*(shape|channels)"):
        transfer(source, target, source_depth=wide.depth, target_depth=TINY.depth)


def test_a_different_pose_width_is_an_error_naming_the_pose_layer():
    source, target = _zeros(dataclasses.replace(TINY, pose=dataclasses.replace(TINY.pose, width=0.25))), _zeros(TINY)
    with pytest.raises(ValueError, match=r"layer pose/.*shape"):
        transfer(source, target, source_depth=TINY.depth, target_depth=TINY.depth)


def test_a_different_kernel_size_is_an_error():
    other = dataclasses.replace(TINY, depth=dataclasses.replace(TINY.depth, first_kernels=(5, 5, 7, 7)))
    source, target = _zeros(other), _zeros(TINY)
    with pytest.raises(ValueError, match=r"layer depth/(rgb|sem)/layers/0/kernel: the checkpoint has shape \(5, 5"):
        transfer(source, target, source_depth=other.depth, target_depth=TINY.depth)
