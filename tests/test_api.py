"""Conventions every public kernel keeps (in the spirit of dm_pix's api_test):

the same answer plain, under ``jax.jit`` and under ``jax.vmap``; options keyword-only; bad
input rejected at the door with a ValueError naming the argument and both shapes.
"""

import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import geometry as G
from sdjax import losses as Lo
from sdjax import sampling

pytestmark = pytest.mark.float64  # float64 arrays: jax_enable_x64 (tests/conftest.py)

rng = np.random.default_rng(0)
K = np.array([[20.0, 0.0, 6.0], [0.0, 19.0, 4.0], [0.0, 0.0, 1.0]], np.float32)
XI = np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.4], np.float32)
T = np.asarray(G.se3_exp(XI))
DEPTH = rng.uniform(1, 5, size=(8, 12)).astype(np.float32)
POINTS = np.concatenate([rng.normal(size=(8, 12, 2)), rng.uniform(1, 5, size=(8, 12, 1))], -1).astype(np.float32)
IMAGE = rng.uniform(size=(8, 12, 3)).astype(np.float32)
UV = rng.uniform(-2, 14, size=(8, 12, 2)).astype(np.float32)
LABELS = rng.integers(0, 19, size=(8, 12)).astype(np.int32)

# (name, function, example arguments): every batched argument gets a batch axis for vmap.
KERNELS = [
    ("se3_exp", G.se3_exp, (XI,)),
    ("se3_log", G.se3_log, (T,)),
    ("so3_exp", G.so3_exp, (XI[3:],)),
    ("so3_log", G.so3_log, (T[:3, :3],)),
    ("se3_inverse", G.se3_inverse, (T,)),
    ("compose", G.compose, (T, T)),
    ("pose_vec_to_mat", G.pose_vec_to_mat, (XI,)),
    ("mat_to_pose_vec", G.mat_to_pose_vec, (T,)),
    ("transform_points", G.transform_points, (T, POINTS)),
    ("backproject", G.backproject, (DEPTH, K)),
    ("project", G.project, (POINTS, K)),
    ("unproject", G.unproject, (UV, DEPTH, K)),
    ("scale_intrinsics", lambda k: G.scale_intrinsics(k, 0.5, 0.25), (K,)),
    ("reproject", G.reproject, (DEPTH, T, K)),
    ("bilinear", sampling.bilinear, (IMAGE, UV)),
    ("nearest", sampling.nearest, (LABELS, UV)),
    ("ssim_dissimilarity", Lo.ssim_dissimilarity, (IMAGE, IMAGE[::-1])),
    ("reprojection_error", Lo.reprojection_error, (IMAGE, IMAGE[:, ::-1])),
    ("smoothness_loss", Lo.smoothness_loss, (DEPTH, IMAGE)),
    ("road_loss", Lo.road_loss, (DEPTH, LABELS % 2)),
    ("point_error", Lo.point_error, (POINTS, DEPTH, UV, T, K)),
]


def _batch(args, n=3):
    """Stacks n perturbed copies of every argument (labels shuffled instead)."""
    out = []
    for a in args:
        if np.issubdtype(a.dtype, np.integer):
            out.append(np.stack([np.roll(a, i) for i in range(n)]))
        elif a.shape in ((4, 4), (3, 3)):
            out.append(np.stack([a] * n))
        else:
            out.append(np.stack([a * (1 + 0.1 * i) for i in range(n)]))
    return out


def _assert_tree_close(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), rtol=2e-5, atol=2e-5)


@pytest.mark.parametrize("name,fn,args", KERNELS, ids=[k[0] for k in KERNELS])
def test_plain_jit_and_vmap_agree(name, fn, args):
    plain = fn(*args)
    _assert_tree_close(plain, jax.jit(fn)(*args))
    batched = _batch(args)
    vmapped = jax.vmap(fn)(*batched)
    for i in range(len(batched[0])):
        _assert_tree_close(jax.tree.map(lambda x: x[i], vmapped), fn(*[b[i] for b in batched]))


PUBLIC = [getattr(G, n) for n in G.__all__ if callable(getattr(G, n))] + [sampling.bilinear, sampling.nearest]
LOSSES = [getattr(Lo, n) for n in Lo.__all__ if callable(getattr(Lo, n)) and not isinstance(getattr(Lo, n), type)]


@pytest.mark.parametrize("fn", PUBLIC + LOSSES, ids=lambda f: f.__name__)
def test_options_are_keyword_only(fn):
    for p in inspect.signature(fn).parameters.values():
        if p.default is not inspect.Parameter.empty:
            assert p.kind is inspect.Parameter.KEYWORD_ONLY, f"{fn.__name__}({p.name}=...) must be keyword-only"


BAD = [
    ("pixel_grid", lambda: G.pixel_grid(0, 4), "`h`", "got 0"),
    ("intrinsics", lambda: G.intrinsics(np.ones(2), 1.0, 0.5, 0.5), "`fx`", r"must have shape \[\], got shape \(2,\)"),
    ("backproject", lambda: G.backproject(np.ones((4, 5, 1), np.float32), K), "`depth`", r"\[h, w\], got shape \(4, 5, 1\)"),
    ("project", lambda: G.project(np.ones((4, 2), np.float32), K), "`points`", r"\[\.\.\., 3\], got shape \(4, 2\)"),
    ("unproject", lambda: G.unproject(UV, DEPTH[:4], K), "`z`", r"\(8, 12\).*got shape \(4, 12\)"),
    ("scale_intrinsics", lambda: G.scale_intrinsics(np.eye(4, dtype=np.float32), 0.5, 0.5), "`K`", r"\[3, 3\], got shape \(4, 4\)"),
    ("reproject", lambda: G.reproject(DEPTH, np.eye(3, dtype=np.float32), K), "`T_src_tgt`", r"\[4, 4\], got shape \(3, 3\)"),
    ("se3_exp", lambda: G.se3_exp(np.zeros(3, np.float32)), "`xi`", r"\[\.\.\., 6\], got shape \(3,\)"),
    ("se3_log", lambda: G.se3_log(np.eye(3, dtype=np.float32)), "`T`", r"\[\.\.\., 4, 4\], got shape \(3, 3\)"),
    ("so3_exp", lambda: G.so3_exp(np.zeros(6, np.float32)), "`w`", r"got shape \(6,\)"),
    ("so3_log", lambda: G.so3_log(np.eye(4, dtype=np.float32)), "`R`", r"got shape \(4, 4\)"),
    ("se3_inverse", lambda: G.se3_inverse(np.zeros((4, 3), np.float32)), "`T_a_b`", r"got shape \(4, 3\)"),
    ("compose", lambda: G.compose(T, np.eye(3, dtype=np.float32)), r"`transforms\[1\]`", r"got shape \(3, 3\)"),
    ("transform_points", lambda: G.transform_points(T, np.ones((5, 4), np.float32)), "`points_b`", r"got shape \(5, 4\)"),
    ("pose_vec_to_mat", lambda: G.pose_vec_to_mat(np.zeros(7, np.float32)), "`pose`", r"got shape \(7,\)"),
    ("mat_to_pose_vec", lambda: G.mat_to_pose_vec(np.zeros(6, np.float32)), "`T`", r"got shape \(6,\)"),
    ("bilinear", lambda: sampling.bilinear(IMAGE[..., 0], UV), "`image`", r"\[H, W, C\], got shape \(8, 12\)"),
    ("nearest", lambda: sampling.nearest(LABELS, UV[..., :1]), "`uv`", r"\[\.\.\., 2\], got shape \(8, 12, 1\)"),
]


@pytest.mark.parametrize("name,call,arg,shape", BAD, ids=[b[0] for b in BAD])
def test_bad_shape_names_argument_and_shapes(name, call, arg, shape):
    with pytest.raises(ValueError, match=f"{name}: argument {arg}") as e:
        call()
    assert e.match(shape)


def test_every_public_function_has_a_bad_input_test():
    covered = {b[0] for b in BAD}
    assert covered >= {f.__name__ for f in PUBLIC}


def test_bad_dtypes_and_mismatched_sizes():
    with pytest.raises(ValueError, match=r"backproject: argument `depth` must be a floating array.*int64"):
        G.backproject(np.ones((3, 4), np.int64), K)
    with pytest.raises(ValueError, match=r"nearest: argument `labels` must be an integer array.*float32"):
        sampling.nearest(LABELS.astype(np.float32), UV)
    with pytest.raises(ValueError, match=r"backproject: argument `K` must have the same dtype"):
        G.backproject(DEPTH, K.astype(np.float64))
    with pytest.raises(ValueError, match=r"scale_intrinsics: argument `sx` must be a positive"):
        G.scale_intrinsics(K, -1.0, 0.5)
    with pytest.raises(ValueError, match=r"pixel_grid: argument `dtype` must be a floating dtype"):
        G.pixel_grid(2, 2, dtype=jnp.int32)
    with pytest.raises(ValueError, match=r"compose: needs at least one transform"):
        G.compose()
