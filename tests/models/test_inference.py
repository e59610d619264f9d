"""Inference with a model: the jitted functions live on the model and die with it."""

import gc
import weakref

import numpy as np
import pytest

from sdjax.models import init_model, predict_depths, predict_pair_poses
from tests.train.tiny import TINY


def test_jitted_functions_are_cached_on_the_model_and_do_not_keep_it_alive():
    model, params = init_model(TINY.depth, TINY.pose)
    images = np.random.default_rng(0).uniform(size=(3, TINY.height, TINY.width, 3)).astype(np.float32)
    labels = np.zeros(images.shape[:3], np.int32)
    depth = predict_depths(model, params, images, labels, batch_size=2)
    assert depth.shape == images.shape[:3] and np.all(np.isfinite(depth)) and np.all(depth > 0)
    assert model.jitted_depth is model.jitted_depth  # compiled once per model
    poses = predict_pair_poses(model, params, images)
    assert poses.shape == (2, 4, 4) and poses.dtype == np.float64
    np.testing.assert_allclose(poses[:, 3], [[0, 0, 0, 1]] * 2)
    alive = weakref.ref(model)
    del model
    gc.collect()
    assert alive() is None, "something still holds the model (a global cache?)"


def test_bad_inputs_are_named():
    model, params = init_model(TINY.depth, TINY.pose)
    images = np.zeros((2, TINY.height, TINY.width, 3), np.float32)
    with pytest.raises(ValueError, match="needs `semantics`"):
        predict_depths(model, params, images)
    with pytest.raises(ValueError, match="`images` is empty"):
        predict_depths(model, params, images[:0], images[:0, ..., 0])
    with pytest.raises(ValueError, match="at least 3 frames, got 2"):
        predict_pair_poses(model, params, images)
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        predict_depths(model, params, images, images[..., 0].astype(np.int32), batch_size=0)
