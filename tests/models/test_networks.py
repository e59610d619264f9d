"""The depth and pose networks: shapes at several sizes, parameter counts, conventions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from sdjax import geometry as G
from sdjax.models import DepthNet, DepthNetConfig, PoseNet, PoseNetConfig, count_params, poses_to_T_src_tgt


def _abstract(cfg):
    return nnx.eval_shape(lambda: DepthNet(cfg, rngs=nnx.Rngs(0)))


def _output_shapes(net, *inputs):
    """What an abstract network (``nnx.eval_shape``) returns for ``inputs``, traced only."""
    graph, state = nnx.split(net)
    return jax.eval_shape(lambda st, *a: nnx.merge(graph, st)(*a), state, *inputs)


def test_one_encoder_width_one_is_sfmlearners_dispnets():
    assert count_params(_abstract(DepthNetConfig(semantic_encoder=False))) == 31_596_900


def test_dual_encoder_adds_a_semantic_encoder_and_wider_skips():
    single = count_params(_abstract(DepthNetConfig(semantic_encoder=False)))
    dual = count_params(_abstract(DepthNetConfig()))
    # The semantic encoder (19 input channels) ...
    enc_rgb = sum(ci * co * k * k + co for ci, co, k in
                  zip([3, 32, 32, 64, 64, 128, 128, 256, 256, 512, 512, 512, 512, 512],
                      [32, 32, 64, 64, 128, 128, 256, 256, 512, 512, 512, 512, 512, 512],
                      [7, 7, 5, 5] + [3] * 10))
    enc_sem = enc_rgb + (19 - 3) * 32 * 7 * 7
    # ... and the decoder layers that read both encoders' features.
    wider = 512 * 512 * 9 + sum(9 * c * o for c, o in [(512, 512), (512, 512), (256, 256), (128, 128), (64, 64), (32, 32)])
    assert dual == single + enc_sem + wider


@pytest.mark.parametrize("size", [(128, 416), (256, 832), (64, 192), (96, 320), (33, 47)])
def test_shapes_at_any_size(size):
    h, w = size
    # Abstract networks: shapes only, nothing initialised or compiled.
    net = _abstract(DepthNetConfig(width=0.125))
    disps = _output_shapes(net, jax.ShapeDtypeStruct((2, h, w, 3), jnp.float32), jax.ShapeDtypeStruct((2, h, w, 19), jnp.float32))
    expected = [(2, h, w)]
    for _ in range(3):
        expected.append((2, -(-expected[-1][1] // 2), -(-expected[-1][2] // 2)))
    assert [d.shape for d in disps] == expected
    pose = nnx.eval_shape(lambda: PoseNet(PoseNetConfig(width=0.25), rngs=nnx.Rngs(0)))
    assert _output_shapes(pose, jax.ShapeDtypeStruct((2, h, w, 9), jnp.float32)).shape == (2, 2, 6)


def test_full_width_shapes_at_the_papers_resolution():
    net = nnx.eval_shape(lambda: DepthNet(DepthNetConfig(), rngs=nnx.Rngs(0)))
    graph, state = nnx.split(net)
    out = jax.eval_shape(lambda st, x, s: nnx.merge(graph, st)(x, s), state,
                         jax.ShapeDtypeStruct((4, 256, 832, 3), jnp.float32), jax.ShapeDtypeStruct((4, 256, 832, 19), jnp.float32))
    assert [o.shape for o in out] == [(4, 256, 832), (4, 128, 416), (4, 64, 208), (4, 32, 104)]


@pytest.mark.parametrize("mapping,lo,hi", [("sfmlearner", 0.01, 10.01), ("monodepth2", 0.01, 10.0)])
def test_disparity_range(mapping, lo, hi):
    net = DepthNet(DepthNetConfig(width=0.125, disp_mapping=mapping, semantic_encoder=False), rngs=nnx.Rngs(1))
    for extreme in (-1e4, 1e4):
        d = np.asarray(net.sigmoid_to_disparity(jnp.asarray(extreme)))
        assert lo - 1e-6 <= d <= hi + 1e-6
    disps = net(jnp.asarray(np.random.default_rng(0).uniform(size=(1, 40, 64, 3)), jnp.float32))
    assert all(np.all((np.asarray(d) >= lo) & (np.asarray(d) <= hi)) for d in disps)


def test_semantics_change_the_dual_networks_output_but_not_the_rgb_one():
    x = jnp.asarray(np.random.default_rng(0).uniform(size=(1, 40, 64, 3)), jnp.float32)
    s1 = jax.nn.one_hot(jnp.zeros((1, 40, 64), jnp.int32), 19)
    s2 = jax.nn.one_hot(jnp.full((1, 40, 64), 13), 19)
    dual = DepthNet(DepthNetConfig(width=0.125), rngs=nnx.Rngs(0))
    assert not np.allclose(dual(x, s1)[0], dual(x, s2)[0])
    rgb = DepthNet(DepthNetConfig(width=0.125, semantic_encoder=False), rngs=nnx.Rngs(0))
    np.testing.assert_array_equal(rgb(x, s1)[0], rgb(x, None)[0])


def test_pose_direction_convention():
    # Pose vectors p01 (T_0_1) and p12 (T_1_2): the sources' T_src_tgt are T_0_1 and T_1_2^-1.
    p = np.array([[0.1, 0.0, 0.5, 0.0, 0.02, 0.0], [0.0, 0.1, 0.4, 0.01, 0.0, 0.0]], np.float32)
    T = np.asarray(poses_to_T_src_tgt(p))
    np.testing.assert_allclose(T[0], G.pose_vec_to_mat(p[0]), atol=1e-6)
    np.testing.assert_allclose(T[1] @ np.asarray(G.pose_vec_to_mat(p[1])), np.eye(4), atol=1e-6)


def test_bad_inputs_and_config():
    net = DepthNet(DepthNetConfig(width=0.125), rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="needs `semantics`"):
        net(jnp.zeros((1, 40, 64, 3)))
    with pytest.raises(ValueError, match="at least 32"):
        net(jnp.zeros((1, 16, 64, 3)), jnp.zeros((1, 16, 64, 19)))
    with pytest.raises(ValueError, match="first_kernels"):
        DepthNetConfig(first_kernels=(7, 7, 5))
    with pytest.raises(ValueError, match="disp_mapping"):
        DepthNetConfig(disp_mapping="linear")


@pytest.mark.parametrize("mapping", ["sfmlearner", "monodepth2"])
def test_the_untrained_network_predicts_its_init_depth(mapping):
    x = jnp.asarray(np.random.default_rng(0).uniform(size=(1, 40, 64, 3)), jnp.float32)
    for init, tol in ((10.0, 0.25), (3.0, 0.25)):
        net = DepthNet(DepthNetConfig(width=0.125, disp_mapping=mapping, semantic_encoder=False, init_depth=init),
                       rngs=nnx.Rngs(0))
        for d in net(x):
            np.testing.assert_allclose(np.median(1.0 / np.asarray(d)), init, rtol=tol)
    zero = DepthNet(DepthNetConfig(width=0.125, disp_mapping=mapping, semantic_encoder=False, init_depth=0.0),
                    rngs=nnx.Rngs(0))
    assert float(np.median(1.0 / np.asarray(zero(x)[0]))) < 0.5  # SfMLearner's start: about 0.2 m
    with pytest.raises(ValueError, match="init_depth"):
        DepthNetConfig(init_depth=1000.0)


def test_pose_head_starts_at_the_identity_and_scales_translation_and_rotation_apart():
    x = jnp.asarray(np.random.default_rng(0).uniform(size=(2, 64, 96, 9)), jnp.float32)
    np.testing.assert_array_equal(PoseNet(PoseNetConfig(width=0.25), rngs=nnx.Rngs(0))(x), 0.0)
    random_head = PoseNet(PoseNetConfig(width=0.25, zero_init=False, translation_scale=1.0, rotation_scale=0.01), rngs=nnx.Rngs(0))
    sfm = PoseNet(PoseNetConfig(width=0.25, zero_init=False, translation_scale=0.01, rotation_scale=0.01), rngs=nnx.Rngs(0))
    a, b = np.asarray(random_head(x)), np.asarray(sfm(x))
    assert np.abs(a).max() > 0
    np.testing.assert_allclose(a[..., :3], 100 * b[..., :3], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(a[..., 3:], b[..., 3:], rtol=1e-6)
    with pytest.raises(ValueError, match="translation_scale: must be positive"):
        PoseNetConfig(width=0.25, translation_scale=0.0)
    off_axis = PoseNet(PoseNetConfig(width=0.25, zero_init=False, off_axis_scale=0.1), rngs=nnx.Rngs(0))
    c = np.asarray(off_axis(x))
    np.testing.assert_allclose(c[..., :2], 0.1 * a[..., :2], rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(c[..., 2:], a[..., 2:])
    with pytest.raises(ValueError, match="off_axis_scale: must be positive"):
        PoseNetConfig(off_axis_scale=float("nan"))
