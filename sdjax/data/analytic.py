"""A tiny analytic street: a textured road plane, a facade and one box-shaped car.

Exact depth, pose and semantics for three frames ``(t-1, t, t+1)`` by closed-form ray
casting, so geometry and loss tests (and the demo) have ground truth without the full
synthetic world. The car can move independently of the world (the case the paper's
semantic mask exists for).

World frame = the camera frame of the middle frame ``t`` (x right, y down, z forward); the
road is the plane ``y = camera_height``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sdjax import geometry as G
from sdjax.data import semantics as sem


@dataclasses.dataclass(frozen=True)
class AnalyticScene:
    """Three frames of the analytic street, index 0, 1, 2 = ``t-1, t, t+1``.

    Attributes:
      images: ``[3, H, W, 3]`` float32 RGB in [0, 1].
      depths: ``[3, H, W]`` float32 camera z.
      semantics: ``[3, H, W]`` int32 Cityscapes trainIds.
      dynamic: ``[3, H, W]`` bool, pixels of the moving car.
      K: ``[3, 3]`` float32 intrinsics.
      T_w_c: ``[3, 4, 4]`` float32 camera-to-world poses.
    """

    images: np.ndarray
    depths: np.ndarray
    semantics: np.ndarray
    dynamic: np.ndarray
    K: np.ndarray
    T_w_c: np.ndarray

    def T_src_tgt(self, src: int, tgt: int = 1) -> np.ndarray:
        """``[4, 4]`` transform from frame ``tgt``'s camera to frame ``src``'s."""
        return np.asarray(G.compose(G.se3_inverse(self.T_w_c[src]), self.T_w_c[tgt]))


def _texture(p, seed: float):
    """World-space procedural colour, so a static surface looks alike from every frame."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    f = (
        jnp.sin(0.9 * x + seed) * jnp.cos(0.7 * z - 0.5 * seed)
        + 0.5 * jnp.sin(2.1 * x + 1.9 * z + 2.0 * y + seed)
        + 0.25 * jnp.cos(4.3 * z - 3.1 * x + 3.3 * y)
    )
    base = 0.5 + 0.25 * f
    return jnp.stack([base, 0.5 + 0.2 * jnp.sin(2.3 * f + seed), 1.0 - base * 0.8], -1)


def _box_hit(o, d, lo, hi):
    """Slab test: distance along the rays ``o + t d`` to an axis-aligned box, inf if missed."""
    inv = 1.0 / jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    t0, t1 = (lo - o) * inv, (hi - o) * inv
    t_near = jnp.max(jnp.minimum(t0, t1), -1)
    t_far = jnp.min(jnp.maximum(t0, t1), -1)
    hit = (t_far >= t_near) & (t_near > 1e-3)
    return jnp.where(hit, t_near, jnp.inf)


def make_analytic_scene(
    *,
    height: int = 48,
    width: int = 160,
    speed: float = 1.0,
    yaw_rate: float = 0.02,
    car_velocity: tuple[float, float, float] = (0.0, 0.0, 1.0),
    camera_height: float = 1.65,
    wall_distance: float = 40.0,
) -> AnalyticScene:
    """Renders the three frames.

    Args:
      height, width: image size.
      speed: forward camera motion per frame (metres).
      yaw_rate: camera rotation about its y axis per frame (radians).
      car_velocity: the car's motion per frame in world coordinates; ``(0, 0, speed)``
        drives along with the camera, ``(0, 0, 0)`` parks it.
      camera_height: height of the camera above the road.
      wall_distance: z of the facade that closes the street (no sky in view).
    """
    fx = 0.58 * width  # KITTI's normalised focal length
    K = np.array([[fx, 0, (width - 1) / 2], [0, fx, (height - 1) / 2], [0, 0, 1]], np.float32)
    T_w_c = np.stack(
        [np.asarray(G.pose_vec_to_mat(np.array([0, 0, k * speed, 0, k * yaw_rate, 0], np.float32))) for k in (-1, 0, 1)]
    )
    car_lo = np.array([1.0, camera_height - 1.5, 8.0], np.float32)
    car_hi = np.array([2.8, camera_height, 12.0], np.float32)
    vel = np.asarray(car_velocity, np.float32)

    rays_c = np.concatenate([np.asarray(G.pixel_grid(height, width)), np.ones((height, width, 1), np.float32)], -1)
    rays_c = rays_c @ np.linalg.inv(K).T  # z = 1: distance along the ray is camera depth

    frames = []
    for k in range(3):
        R, o = T_w_c[k, :3, :3], T_w_c[k, :3, 3]
        d = jnp.asarray(rays_c @ R.T)
        t_road = jnp.where(d[..., 1] > 1e-6, (camera_height - o[1]) / jnp.where(d[..., 1] > 1e-6, d[..., 1], 1.0), jnp.inf)
        t_wall = jnp.where(d[..., 2] > 1e-6, (wall_distance - o[2]) / d[..., 2], jnp.inf)
        shift = vel * (k - 1)
        t_car = _box_hit(jnp.asarray(o), d, car_lo + shift, car_hi + shift)
        ts = jnp.stack([t_road, t_wall, t_car], -1)
        which = jnp.argmin(ts, -1)
        t = jnp.min(ts, -1)
        p = o + t[..., None] * d
        p_obj = jnp.where((which == 2)[..., None], p - shift, p)  # the car's texture moves with it
        colour = jnp.stack([_texture(p_obj, s) for s in (0.0, 1.3, 2.9)], 0)
        image = jnp.take_along_axis(colour, which[None, ..., None].repeat(3, -1), 0)[0]
        labels = jnp.array([sem.ROAD, sem.BUILDING, sem.CAR], jnp.int32)[which]
        frames.append((np.clip(np.asarray(image), 0, 1), np.asarray(t), np.asarray(labels), np.asarray(which == 2)))
    images, depths, labels, dynamic = (np.stack(x) for x in zip(*frames))
    moving = bool(np.any(vel != 0))
    return AnalyticScene(
        images=images.astype(np.float32),
        depths=depths.astype(np.float32),
        semantics=labels.astype(np.int32),
        dynamic=dynamic & moving,
        K=K,
        T_w_c=T_w_c.astype(np.float32),
    )
