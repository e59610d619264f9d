"""A tiny analytic street: a textured road and sidewalk, a facade, poles and one car.

Exact depth, pose and semantics for three frames ``(t-1, t, t+1)`` by closed-form ray
casting, so geometry and loss tests (and the demo) have ground truth without the full
synthetic world. The car can move independently of the world (the case the paper's
semantic mask exists for).

World frame = the camera frame of the middle frame ``t`` (x right, y down, z forward); the
road is the plane ``y = camera_height``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from sdjax import geometry as G
from sdjax import semantics as sem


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
        + 0.5 * jnp.sin(2.1 * x + 1.3 * z + 2.0 * y + seed)
        + 0.25 * jnp.cos(1.9 * z - 3.1 * x + 3.3 * y)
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
    supersample: int = 3,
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
      supersample: colour samples per pixel along each axis (anti-aliasing).
    """
    fx = 0.58 * width  # KITTI's normalised focal length
    K = np.array([[fx, 0, (width - 1) / 2], [0, fx, (height - 1) / 2], [0, 0, 1]], np.float32)
    T_w_c = np.stack(
        [np.asarray(G.pose_vec_to_mat(np.array([0, 0, k * speed, 0, k * yaw_rate, 0], np.float32))) for k in (-1, 0, 1)]
    )
    vel = np.asarray(car_velocity, np.float32)
    top = camera_height  # y of the road surface (y points down)
    # Surfaces: 0 road (sidewalk left of x = -2.5), 1 facade, 2 the car, 3.. poles.
    boxes = [((1.0, top - 1.5, 8.0), (2.8, top, 12.0))]  # the car, first: it may move
    boxes += [((-3.4, top - 4.0, z), (-3.1, top, z + 0.3)) for z in (5.0, 11.0, 17.0, 23.0)]
    boxes += [((4.2, top - 3.5, z), (4.5, top, z + 0.3)) for z in (14.0, 26.0)]
    lo = np.array([b[0] for b in boxes], np.float32)
    hi = np.array([b[1] for b in boxes], np.float32)

    def render(k, K_r, h, w):
        rays_c = np.concatenate([np.asarray(G.pixel_grid(h, w)), np.ones((h, w, 1), np.float32)], -1)
        rays_c = rays_c @ np.linalg.inv(K_r).T  # z = 1: distance along the ray is camera depth
        R, o = T_w_c[k, :3, :3], T_w_c[k, :3, 3]
        d = jnp.asarray(rays_c @ R.T)
        down = d[..., 1] > 1e-6
        t_road = jnp.where(down, (top - o[1]) / jnp.where(down, d[..., 1], 1.0), jnp.inf)
        t_wall = jnp.where(d[..., 2] > 1e-6, (wall_distance - o[2]) / d[..., 2], jnp.inf)
        shift = vel * (k - 1)
        t_boxes = [
            _box_hit(jnp.asarray(o), d, lo[i] + (shift if i == 0 else 0), hi[i] + (shift if i == 0 else 0))
            for i in range(len(boxes))
        ]
        ts = jnp.stack([t_road, t_wall, *t_boxes], -1)
        which = jnp.argmin(ts, -1)
        t = jnp.min(ts, -1)
        p = o + t[..., None] * d
        p_obj = jnp.where((which == 2)[..., None], p - shift, p)  # the car's texture moves with it
        seeds = (0.0, 1.3, 2.9) + (4.1,) * (len(boxes) - 1)
        colour = jnp.stack([_texture(p_obj, s) for s in seeds], 0)
        image = jnp.take_along_axis(colour, which[None, ..., None].repeat(3, -1), 0)[0]
        sidewalk = (which == 0) & (p[..., 0] < -2.5)
        image = jnp.where(sidewalk[..., None], 0.6 + 0.3 * image[..., ::-1], image)
        return np.asarray(image), np.asarray(t), np.asarray(which), np.asarray(sidewalk)

    surface_labels = np.array([sem.ROAD, sem.BUILDING, sem.CAR] + [sem.POLE] * (len(boxes) - 1), np.int32)
    frames = []
    f = supersample
    K_f = np.asarray(G.scale_intrinsics(K, f, f))
    for k in range(3):
        _, depth, which, sidewalk = render(k, K, height, width)
        # Colour is the mean of f x f sub-pixel samples (an area filter, no aliasing on
        # the grazing road); geometry and labels are exact at the pixel centres.
        fine = render(k, K_f, f * height, f * width)[0]
        image = fine.reshape(height, f, width, f, 3).mean(axis=(1, 3))
        labels = np.where(sidewalk, sem.SIDEWALK, surface_labels[which])
        frames.append((np.clip(image, 0, 1), depth, labels, which == 2))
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
