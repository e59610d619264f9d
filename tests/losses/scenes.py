"""Analytic scenes shared by the loss tests (built once per process)."""

import functools

import numpy as np

from sdjax import geometry as G
from sdjax.data.analytic import make_analytic_scene


@functools.lru_cache(maxsize=None)
def static_scene():
    return make_analytic_scene(height=48, width=160, car_velocity=(0.0, 0.0, 0.0))


@functools.lru_cache(maxsize=None)
def moving_car_scene():
    # The car crosses the street, 2.5 m per frame: the static-world warp puts most of its
    # pixels on road in both sources. The case the semantic mask is for.
    return make_analytic_scene(height=48, width=160, car_velocity=(2.5, 0.0, 0.0))


def poses(scene):
    """``[2, 4, 4]`` exact target-to-source transforms for sources t-1, t+1."""
    return np.stack([scene.T_src_tgt(0), scene.T_src_tgt(2)])


def perturb(T_src_tgt, pose_vec):
    """Left-multiplies both transforms by the same small motion."""
    dT = np.asarray(G.pose_vec_to_mat(np.asarray(pose_vec, np.float32)))
    return np.einsum("ij,sjk->sik", dT, T_src_tgt)
