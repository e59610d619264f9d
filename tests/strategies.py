"""Hypothesis strategies and numpy references shared by the geometry tests."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st


def _unit(v):
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])


axes = st.tuples(*[st.floats(-1, 1)] * 3).map(_unit)

# Rotation angles from exactly zero through tiny (Taylor branch) to almost pi.
angles = st.one_of(
    st.just(0.0),
    st.floats(0.0, 1e-6),
    st.floats(1e-6, 0.3),
    st.floats(0.3, math.pi - 1e-3),
)


@st.composite
def rotvecs(draw, max_angle=math.pi - 1e-3):
    angle = min(draw(angles), max_angle)
    return draw(axes) * angle


translations = st.tuples(*[st.floats(-10, 10)] * 3).map(lambda t: np.asarray(t, np.float64))


@st.composite
def twists(draw):
    return np.concatenate([draw(translations), draw(rotvecs())])


def quat_to_matrix(q):
    """Rotation matrix of a unit quaternion (w, x, y, z), written out independently."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@st.composite
def rigid_transforms(draw):
    """A rigid transform built from a quaternion (not through the code under test)."""
    axis, angle = draw(axes), draw(angles)
    q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(q)
    T[:3, 3] = draw(translations)
    return T


@st.composite
def intrinsics(draw, h=12, w=16):
    fx = draw(st.floats(20.0, 500.0))
    fy = fx * draw(st.floats(0.8, 1.25))
    cx = draw(st.floats(0.2 * w, 0.8 * w))
    cy = draw(st.floats(0.2 * h, 0.8 * h))
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def expm(A, terms=30):
    """Matrix exponential by scaling and squaring of a Taylor series (numpy reference)."""
    norm = np.linalg.norm(A, 1)
    s = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0 else 0
    B = A / 2**s
    out, term = np.eye(A.shape[0]), np.eye(A.shape[0])
    for k in range(1, terms):
        term = term @ B / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def twist_matrix(xi):
    A = np.zeros((4, 4))
    A[:3, :3] = hat(xi[3:])
    A[:3, 3] = xi[:3]
    return A
