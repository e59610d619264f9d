r"""Rigid transforms: SO(3) and SE(3) exponential and logarithm, inverse, composition.

Conventions (see docs/architecture.md):

* A transform ``T_a_b`` is a ``[4, 4]`` homogeneous matrix that maps points from frame
  ``b`` into frame ``a``: ``p_a = T_a_b @ p_b``. Composition chains the names:
  ``T_a_c = compose(T_a_b, T_b_c)``.
* A twist ``xi = (v, w) = (vx, vy, vz, wx, wy, wz)`` is an element of the Lie algebra
  se(3): translation part first, rotation part (axis-angle) last, as in jaxlie and
  kornia. ``se3_exp`` is the true group exponential, so the translation of
  ``se3_exp(xi)`` is ``V(w) @ v``, not ``v`` itself.
* A pose vector ``(tx, ty, tz, wx, wy, wz)`` (what a pose network predicts, as in
  SfMLearner and Monodepth2) keeps the translation as it is and takes the rotation by the
  axis-angle exponential: ``pose_vec_to_mat``.

Every function broadcasts over leading axes (``[..., 6] -> [..., 4, 4]``), so it works on
one example, on a batch, and under ``jax.vmap`` alike.

Numerics: every coefficient of the form ``f(theta) / theta^k`` switches to its Taylor
series for small angles with the double-``where`` trick (the unused branch is fed a safe
angle), so values *and* gradients are finite at exactly zero rotation. The logarithm goes
through a unit quaternion (Shepperd's method) and ``atan2``, which stays accurate near
both ``theta = 0`` and ``theta = pi`` where ``arccos((tr R - 1) / 2)`` is not.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from sdjax._checks import Contract

__all__ = [
    "compose",
    "mat_to_pose_vec",
    "pose_vec_to_mat",
    "se3_exp",
    "se3_inverse",
    "se3_log",
    "so3_exp",
    "so3_log",
    "transform_points",
]

# Below this squared angle the closed forms are replaced by their Taylor series. The
# series below are truncated after the theta^8 term, so at theta^2 = 0.1 their error is
# about 1e-13 relative: far below float64 test tolerances.
_SMALL_THETA2 = 0.1


def _hat(w):
    """``[..., 3] -> [..., 3, 3]`` skew-symmetric matrix with ``hat(w) @ x == cross(w, x)``."""
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    z = jnp.zeros_like(wx)
    return jnp.stack(
        [
            jnp.stack([z, -wz, wy], axis=-1),
            jnp.stack([wz, z, -wx], axis=-1),
            jnp.stack([-wy, wx, z], axis=-1),
        ],
        axis=-2,
    )


def _series(theta2, coeffs):
    """Evaluates ``sum_k coeffs[k] * theta2**k`` by Horner's rule."""
    out = jnp.full_like(theta2, coeffs[-1])
    for c in reversed(coeffs[:-1]):
        out = out * theta2 + c
    return out


def _rotation_coefficients(w):
    """Returns ``(A, B, C, D)`` of the angle ``theta = |w|``, safe at ``theta = 0``.

    ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3`` and
    ``D = (1 - (t / 2) cot(t / 2)) / t^2``; with them ``R = I + A W + B W^2``,
    ``V = I + B W + C W^2`` and ``V^-1 = I - W / 2 + D W^2`` (``W = hat(w)``).
    """
    theta2 = jnp.sum(w * w, axis=-1)
    small = theta2 < _SMALL_THETA2
    # Double where: the exact branch never sees theta = 0, so its gradient stays finite.
    safe2 = jnp.where(small, jnp.ones_like(theta2), theta2)
    t = jnp.sqrt(safe2)
    half = 0.5 * t
    sin_half_over_half = jnp.sin(half) / half
    a_exact = jnp.sin(t) / t
    # 1 - cos t = 2 sin^2(t/2): no cancellation, accurate in float32 too.
    b_exact = 0.5 * sin_half_over_half**2
    c_exact = (1.0 - a_exact) / safe2
    d_exact = (1.0 - half * jnp.cos(half) / jnp.sin(half)) / safe2
    a = jnp.where(small, _series(theta2, [1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880]), a_exact)
    b = jnp.where(small, _series(theta2, [0.5, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800]), b_exact)
    c = jnp.where(
        small, _series(theta2, [1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800]), c_exact
    )
    d = jnp.where(
        small, _series(theta2, [1 / 12, 1 / 720, 1 / 30240, 1 / 1209600, 1 / 47900160]), d_exact
    )
    return a, b, c, d


def _eye_like(x, n):
    return jnp.broadcast_to(jnp.eye(n, dtype=x.dtype), x.shape[:-1] + (n, n))


def _so3_exp(w):
    a, b, _, _ = _rotation_coefficients(w)
    W = _hat(w)
    return _eye_like(w, 3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_exp(w: ArrayLike) -> jax.Array:
    r"""Rotation matrix of an axis-angle vector (Rodrigues' formula).

    ``R = I + (sin t / t) W + ((1 - cos t) / t^2) W^2`` with ``W = hat(w)``, ``t = |w|``.

    Args:
      w: ``[..., 3]`` axis-angle vector (radians).

    Returns:
      ``[..., 3, 3]`` rotation matrix.
    """
    w = Contract("so3_exp").floating("w", w, "... 3")
    return _so3_exp(w)


def _matrix_to_quaternion(R):
    """``[..., 3, 3] -> [..., 4]`` unit quaternion ``(qw, qx, qy, qz)`` with ``qw >= 0``."""
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # Shepperd: of the four expressions for 4 q_i^2, divide by the largest (always >= 1).
    ts = jnp.stack(
        [1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22],
        axis=-1,
    )
    case = jnp.argmax(ts, axis=-1)
    candidates = jnp.stack(
        [
            jnp.stack([ts[..., 0], r21 - r12, r02 - r20, r10 - r01], axis=-1),
            jnp.stack([r21 - r12, ts[..., 1], r01 + r10, r02 + r20], axis=-1),
            jnp.stack([r02 - r20, r01 + r10, ts[..., 2], r12 + r21], axis=-1),
            jnp.stack([r10 - r01, r02 + r20, r12 + r21, ts[..., 3]], axis=-1),
        ],
        axis=-2,
    )
    onehot = case[..., None] == jnp.arange(4)
    # Double where: unselected cases may have t <= 0; give them a safe 1 before sqrt.
    t = jnp.sum(jnp.where(onehot, ts, 0.0), axis=-1)
    t = jnp.where(t > 0, t, jnp.ones_like(t))
    q = jnp.sum(jnp.where(onehot[..., None], candidates, 0.0), axis=-2) * (0.5 / jnp.sqrt(t))[..., None]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return jnp.where(q[..., :1] < 0, -q, q)


def _so3_log(R):
    q = _matrix_to_quaternion(R)
    qw, v = q[..., 0], q[..., 1:]
    n2 = jnp.sum(v * v, axis=-1)
    small = n2 < 1e-6
    n = jnp.sqrt(jnp.where(small, jnp.ones_like(n2), n2))
    # theta / n with theta = 2 atan2(n, qw); for small n its series in (n / qw)^2.
    exact = 2.0 * jnp.arctan2(n, qw) / n
    r2 = n2 / jnp.where(small, qw * qw, jnp.ones_like(qw))
    series = 2.0 / jnp.where(small, qw, jnp.ones_like(qw)) * _series(r2, [1.0, -1 / 3, 1 / 5])
    return jnp.where(small, series, exact)[..., None] * v


def so3_log(R: ArrayLike) -> jax.Array:
    r"""Axis-angle vector of a rotation matrix, the inverse of ``so3_exp``.

    Returns the principal value: ``|w| in [0, pi]``. At exactly ``pi`` the axis sign is
    arbitrary (both are correct).

    Args:
      R: ``[..., 3, 3]`` rotation matrix.

    Returns:
      ``[..., 3]`` axis-angle vector.
    """
    R = Contract("so3_log").floating("R", R, "... 3 3")
    return _so3_log(R)


def _assemble(R, t):
    top = jnp.concatenate([R, t[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(
        jnp.array([0, 0, 0, 1], dtype=R.dtype), R.shape[:-2] + (1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)


def se3_exp(xi: ArrayLike) -> jax.Array:
    r"""Group exponential of a twist: ``T = exp(hat(xi))``.

    ``R = so3_exp(w)``, ``t = V(w) v`` with ``V = I + B W + C W^2``,
    ``B = (1 - cos t)/t^2``, ``C = (t - sin t)/t^3``.

    Args:
      xi: ``[..., 6]`` twist ``(vx, vy, vz, wx, wy, wz)``.

    Returns:
      ``[..., 4, 4]`` rigid transform.
    """
    xi = Contract("se3_exp").floating("xi", xi, "... 6")
    v, w = xi[..., :3], xi[..., 3:]
    a, b, c, _ = _rotation_coefficients(w)
    W = _hat(w)
    W2 = W @ W
    eye = _eye_like(w, 3)
    R = eye + a[..., None, None] * W + b[..., None, None] * W2
    V = eye + b[..., None, None] * W + c[..., None, None] * W2
    return _assemble(R, (V @ v[..., None])[..., 0])


def se3_log(T: ArrayLike) -> jax.Array:
    r"""Group logarithm, the inverse of ``se3_exp`` for rotations of angle below ``pi``.

    ``w = so3_log(R)``, ``v = V(w)^{-1} t`` with ``V^{-1} = I - W/2 + D W^2``,
    ``D = (1 - (t/2) cot(t/2)) / t^2``.

    Args:
      T: ``[..., 4, 4]`` rigid transform (the last row is not read).

    Returns:
      ``[..., 6]`` twist ``(vx, vy, vz, wx, wy, wz)``.
    """
    T = Contract("se3_log").floating("T", T, "... 4 4")
    R, t = T[..., :3, :3], T[..., :3, 3]
    w = _so3_log(R)
    _, _, _, d = _rotation_coefficients(w)
    W = _hat(w)
    V_inv = _eye_like(w, 3) - 0.5 * W + d[..., None, None] * (W @ W)
    v = (V_inv @ t[..., None])[..., 0]
    return jnp.concatenate([v, w], axis=-1)


def se3_inverse(T_a_b: ArrayLike) -> jax.Array:
    """Inverse of a rigid transform, ``T_b_a = [R^T, -R^T t]``, exact (no matrix solve).

    Args:
      T_a_b: ``[..., 4, 4]`` rigid transform.

    Returns:
      ``[..., 4, 4]`` the transform ``T_b_a``.
    """
    T_a_b = Contract("se3_inverse").floating("T_a_b", T_a_b, "... 4 4")
    R_t = jnp.swapaxes(T_a_b[..., :3, :3], -1, -2)
    t = T_a_b[..., :3, 3]
    return _assemble(R_t, -(R_t @ t[..., None])[..., 0])


def compose(*transforms: ArrayLike) -> jax.Array:
    """Chains rigid transforms left to right: ``compose(T_a_b, T_b_c) == T_a_c``.

    Args:
      *transforms: one or more ``[..., 4, 4]`` transforms (leading axes broadcast).

    Returns:
      ``[..., 4, 4]`` their product.
    """
    if not transforms:
        raise ValueError("compose: needs at least one transform, got none")
    c = Contract("compose")
    first = c.floating("transforms[0]", transforms[0], "... 4 4")
    out = first
    for i, T in enumerate(transforms[1:], start=1):
        out = out @ c.floating(f"transforms[{i}]", T, "... 4 4", like=first)
    return out


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> jax.Array:
    """Maps 3D points from frame ``b`` into frame ``a``: ``p_a = R p_b + t``.

    Args:
      T_a_b: ``[4, 4]`` rigid transform.
      points_b: ``[..., 3]`` points in frame ``b`` (any leading axes, e.g. ``[h, w, 3]``).

    Returns:
      ``[..., 3]`` the points in frame ``a``.
    """
    c = Contract("transform_points")
    T_a_b = c.floating("T_a_b", T_a_b, "4 4")
    points_b = c.floating("points_b", points_b, "... 3", like=T_a_b)
    return affine(T_a_b[:3, :3], points_b, offset=T_a_b[:3, 3])


def affine(M: jax.Array, p: jax.Array, *, offset: jax.Array | None = None,
           scale: jax.Array | None = None) -> jax.Array:
    """``scale[..., None] * (p @ M.T + offset)``: the ``[m, n]`` matrix ``M`` applied to the
    ``[..., n]`` vectors ``p`` (then ``+ offset`` ``[m]``, then ``x scale`` ``[...]``), one
    output component at a time from the input components (for the 3-vectors of whole
    images). A kernel for this package's checked functions (``transform_points``,
    ``camera.backproject`` / ``unproject`` / ``project``): it checks no shapes itself.

    Why not a matrix product and broadcasts: XLA:CPU hands a ``dot`` to a GEMM library
    (YNNPACK), which runs a product whose contracted axis has 3 entries at well under 1
    GFLOP/s and apart from the elementwise work around it; and the gradient of a broadcast
    over the 3-axis is a reduction over it, which goes the same way (docs/measurements.md,
    "Point maps"). Scalar-times-map
    multiply-adds fuse with their neighbours, forward and backward. The same sums, to float
    rounding.
    """
    m, n = M.shape
    cols = [p[..., j] for j in range(n)]
    out = []
    for i in range(m):
        row = M[i, 0] * cols[0]
        for j in range(1, n):
            row = row + M[i, j] * cols[j]
        if offset is not None:
            row = row + offset[i]
        out.append(row if scale is None else row * scale)
    return jnp.stack(out, axis=-1)


def pose_vec_to_mat(pose: ArrayLike) -> jax.Array:
    """Rigid transform of a pose vector ``(tx, ty, tz, wx, wy, wz)``.

    The translation is taken as it is and the rotation by the axis-angle exponential, as
    Monodepth2's ``transformation_from_parameters`` does; this is what the pose network's
    outputs mean. (``se3_exp`` is the group exponential instead.)

    Args:
      pose: ``[..., 6]`` pose vector.

    Returns:
      ``[..., 4, 4]`` rigid transform.
    """
    pose = Contract("pose_vec_to_mat").floating("pose", pose, "... 6")
    return _assemble(_so3_exp(pose[..., 3:]), pose[..., :3])


def mat_to_pose_vec(T: ArrayLike) -> jax.Array:
    """Inverse of ``pose_vec_to_mat``: ``(t, so3_log(R))``.

    Args:
      T: ``[..., 4, 4]`` rigid transform.

    Returns:
      ``[..., 6]`` pose vector ``(tx, ty, tz, wx, wy, wz)``.
    """
    T = Contract("mat_to_pose_vec").floating("T", T, "... 4 4")
    return jnp.concatenate([T[..., :3, 3], _so3_log(T[..., :3, :3])], axis=-1)
