"""The 3D point loss L_3D."""

import jax
import numpy as np
import pytest

from sdjax import geometry as G
from sdjax import losses as L
from tests.losses import scenes

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)


def _l3d(scene, depths, T, mismatch=None, error="relative"):
    uv = np.stack([np.asarray(G.reproject(depths[1], T[i], scene.K)[0]) for i in range(2)])
    if mismatch is None:
        mismatch = np.zeros((2,) + depths.shape[1:], np.float32)
    return L.point_loss(G.backproject(depths[1], scene.K), depths[[0, 2]], uv,
                        np.asarray(G.se3_inverse(T)), mismatch, scene.K, error=error)


def test_point_error_vanishes_for_exact_depth_on_a_plane():
    # A fronto-parallel plane: its source depth is constant, so bilinear interpolation is
    # exact and pe is zero up to rounding.
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 9.5], [0, 0, 1]])
    depth = np.full((20, 32), 6.0)
    T_src_tgt = np.asarray(G.pose_vec_to_mat(np.array([0.3, 0.0, -0.5, 0, 0, 0])))
    uv, _, _ = G.reproject(depth, T_src_tgt, K)
    # The source camera sits 0.5 m further forward, so the plane is 5.5 m from it.
    pe = L.point_error(G.backproject(depth, K), np.full((20, 32), 5.5), uv, np.asarray(G.se3_inverse(T_src_tgt)), K)
    inside = (np.asarray(uv)[..., 0] >= 0) & (np.asarray(uv)[..., 0] <= 31)
    np.testing.assert_allclose(np.asarray(pe)[inside], 0.0, atol=1e-9)
    # A source depth 1 m too far puts the points 1 m too far in z alone.
    pe_bad = np.asarray(L.point_error(G.backproject(depth, K), np.full((20, 32), 6.5), uv, np.asarray(G.se3_inverse(T_src_tgt)), K))
    assert np.all(pe_bad[inside] >= 1.0 - 1e-9)


@pytest.mark.parametrize("error,factor", [("relative", 3), ("metric", 5)])
def test_l3d_is_near_zero_at_truth_and_grows_with_errors(error, factor):
    s = scenes.static_scene()
    T = scenes.poses(s)
    l3d = jax.jit(lambda depths, poses: _l3d_jnp(s, depths, poses, error=error))  # one compile for the four
    value, maps = l3d(s.depths, T)
    assert float(np.median(maps["pe"])) < 1e-4
    for depths, poses in [(s.depths * 0.5, T), (s.depths * 1.5, T), (s.depths, scenes.perturb(T, [0.3, 0, 0, 0, 0.02, 0]))]:
        assert float(l3d(depths, poses)[0]) > factor * float(value)


def test_relative_point_error_is_the_metric_one_over_the_mean_depth():
    s = scenes.static_scene()
    T = scenes.perturb(scenes.poses(s), [0.3, 0, 0, 0, 0.02, 0])
    uv, _, _ = G.reproject(s.depths[1], T[0], s.K)
    args = (G.backproject(s.depths[1], s.K), s.depths[0], uv, np.asarray(G.se3_inverse(T[0])), s.K)
    metric, relative = (np.asarray(L.point_error(*args, relative=r)) for r in (False, True))
    ratio = metric / np.maximum(relative, 1e-12)
    z = np.asarray(s.depths[1])
    # The mean depth of the two points lies near the target's (the source point is close).
    keep = relative > 1e-6
    np.testing.assert_allclose(np.median(ratio[keep] / z[keep]), 1.0, rtol=0.05)
    # Scale-free: the scene and the translation scaled together leave it unchanged.
    T2 = np.asarray(T[0]).copy()
    T2[:3, 3] *= 0.1
    uv2, _, _ = G.reproject(0.1 * s.depths[1], T2, s.K)
    scaled = L.point_error(G.backproject(0.1 * s.depths[1], s.K), 0.1 * s.depths[0], uv2, np.linalg.inv(T2), s.K,
                           relative=True)
    np.testing.assert_allclose(scaled, relative, rtol=1e-3, atol=1e-6)


def test_l3d_masking_takes_the_other_source_or_drops_the_pixel():
    s = scenes.static_scene()
    T = scenes.poses(s)
    M = np.zeros((2, 48, 160), np.float32)
    M[0, :10] = 1.0
    M[:, 10:20] = 1.0
    _, maps = _l3d(s, s.depths, T, M)
    keep, pe, min_mpe = (np.asarray(maps[k]) for k in ("keep", "pe", "min_mpe"))
    np.testing.assert_array_equal(keep[10:20], 0.0)
    np.testing.assert_array_equal(np.asarray(maps["loss"])[10:20], 0.0)
    np.testing.assert_allclose(min_mpe[:10], pe[1, :10], rtol=1e-6)
    np.testing.assert_allclose(min_mpe[20:], pe.min(0)[20:], rtol=1e-6)


def test_l3d_gradients_are_finite_with_out_of_view_reprojections():
    s = scenes.static_scene()
    T = scenes.perturb(scenes.poses(s), [30.0, 0, 0, 0, 0.5, 0])
    g = jax.jit(jax.grad(lambda d: _l3d_jnp(s, d, T)[0]))(s.depths)  # one compile, not one per operation
    assert np.all(np.isfinite(g))


def _l3d_jnp(s, depths, T, error="relative"):
    """``_l3d`` without numpy conversions (traceable): ``(L_3D, maps)``."""
    import jax.numpy as jnp

    uv = jnp.stack([G.reproject(depths[1], T[i], s.K)[0] for i in range(2)])
    return L.point_loss(G.backproject(depths[1], s.K), depths[jnp.array([0, 2])], uv, G.se3_inverse(T),
                        jnp.zeros((2,) + depths.shape[1:]), s.K, error=error)


def test_bad_input():
    with pytest.raises(ValueError, match=r"point_loss: argument `T_tgt_src`"):
        L.point_loss(np.zeros((4, 5, 3), np.float32), np.ones((2, 4, 5), np.float32), np.zeros((2, 4, 5, 2), np.float32),
                     np.zeros((3, 4, 4), np.float32), np.zeros((2, 4, 5)), np.eye(3, dtype=np.float32))
