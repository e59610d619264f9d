"""Differentiable pinhole and rigid-body geometry: pure, jit- and vmap-able kernels.

See ``camera`` (pixel grid, back-projection, projection, intrinsics scaling), ``se3``
(SO(3)/SE(3) exponential, logarithm, inverse, composition) and ``reproject`` (the paper's
Eq. 1, target pixel to source pixel).
"""

from sdjax.geometry.camera import (
    MIN_DEPTH,
    backproject,
    intrinsics,
    pixel_grid,
    project,
    scale_intrinsics,
    unproject,
)
from sdjax.geometry.reproject import reproject
from sdjax.geometry.se3 import (
    compose,
    mat_to_pose_vec,
    pose_vec_to_mat,
    se3_exp,
    se3_inverse,
    se3_log,
    so3_exp,
    so3_log,
    transform_points,
)

__all__ = [
    "MIN_DEPTH",
    "backproject",
    "compose",
    "intrinsics",
    "mat_to_pose_vec",
    "pixel_grid",
    "pose_vec_to_mat",
    "project",
    "reproject",
    "scale_intrinsics",
    "se3_exp",
    "se3_inverse",
    "se3_log",
    "so3_exp",
    "so3_log",
    "transform_points",
    "unproject",
]
