"""Per-pixel ray casting of a ``World`` in JAX: RGB, exact depth, semantics, motion mask.

Every ray is tested against the ground plane, all upright boxes near the camera (culled
to a fixed count so the jitted caster never recompiles) and the tree-crown spheres; the
nearest hit wins. Textures are procedural functions of *world* (or object) coordinates,
so a static surface looks the same from every frame; shading is Lambertian from a fixed
sun. The same caster serves the camera and the simulated LiDAR.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sdjax import geometry as G
from sdjax import semantics as sem
from sdjax.data.synthetic import world as W

#: Depth written for sky pixels (no surface): like KITTI's ground truth, 0 means "none".
SKY_DEPTH = 0.0
#: Hits farther than this (metres along the ray) count as sky.
MAX_DISTANCE = 250.0
#: Fixed primitive counts handed to the jitted caster (nearest first, padded).
MAX_BOXES, MAX_SPHERES, PATH_WINDOW = 56, 16, 192
_SUN = np.array([0.35, -0.85, 0.4]) / np.linalg.norm([0.35, -0.85, 0.4])  # towards the sun (y down)


def kitti_intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI-like ``[3, 3]`` intrinsics for an image of this size (Monodepth2's normalised
    ``fx = 0.58 W``, ``fy = 1.92 H``, principal point at the image centre)."""
    return np.array([[0.58 * width, 0, (width - 1) / 2], [0, 1.92 * height, (height - 1) / 2], [0, 0, 1]], np.float32)


# ----------------------------------------------------------------------------- textures


def _hash(ix, iz, seed):
    """Uniform [0, 1) per integer lattice point: an integer hash (cheap, unlike sin hashes)."""
    h = ix.astype(jnp.int32).astype(jnp.uint32) * jnp.uint32(374761393)
    h = h + iz.astype(jnp.int32).astype(jnp.uint32) * jnp.uint32(668265263)
    h = h + jnp.uint32(int(seed * 1000) * 2654435761 % 2**32)
    h = (h ^ (h >> 13)) * jnp.uint32(1274126177)
    h = h ^ (h >> 16)
    return (h & jnp.uint32(0xFFFFFF)).astype(jnp.float32) / 16777216.0


def _vnoise(x, z, seed):
    ix, iz = jnp.floor(x), jnp.floor(z)
    fx, fz = x - ix, z - iz
    fx, fz = fx * fx * (3 - 2 * fx), fz * fz * (3 - 2 * fz)
    a, b = _hash(ix, iz, seed), _hash(ix + 1, iz, seed)
    c, d = _hash(ix, iz + 1, seed), _hash(ix + 1, iz + 1, seed)
    return (a * (1 - fx) + b * fx) * (1 - fz) + (c * (1 - fx) + d * fx) * fz


def _fbm(x, z, seed, fp, octaves=3):
    """Fractal value noise, each octave faded out as it nears the pixel footprint ``fp``
    (in the same units as ``x``): a filtered texture, so no octave aliases."""
    out, norm, amp = 0.0, 0.0, 1.0
    for o in range(octaves):
        keep = jnp.clip(2.0 - 4.0 * fp * 2**o, 0.0, 1.0)  # 1 below 1/4 cycle per pixel, 0 at 1/2
        out = out + amp * (keep * _vnoise(x * 2**o, z * 2**o, seed + o) + (1 - keep) * 0.5)
        norm += amp
        amp *= 0.5
    return out / norm


def _coverage(x, lo, hi, fp):
    """Fraction of a pixel of width ``fp`` centred at ``x`` that lies in ``[lo, hi]``."""
    fp = jnp.maximum(fp, 1e-4)
    return jnp.clip((jnp.minimum(x + fp / 2, hi) - jnp.maximum(x - fp / 2, lo)) / fp, 0.0, 1.0)


def _pulse(x, period, lo, hi, fp):
    """Box-filtered periodic band ``lo <= frac(x / period) < hi`` (``fp`` in units of ``x``)."""
    u = x / period - jnp.floor(x / period)
    f = fp / period
    cov = _coverage(u, lo, hi, f) + _coverage(u, lo + 1.0, hi + 1.0, f) + _coverage(u, lo - 1.0, hi - 1.0, f)
    return jnp.where(f < 1.0, cov, hi - lo)  # a footprint wider than a period sees the mean


def _mix(a, b, w):
    return a + (b - a) * w[..., None]


def _ground_albedo(s, l, fp):
    """Material id and albedo of the ground at road coordinates ``(s, l)``; ``fp`` is the
    pixel footprint on the ground (metres)."""
    n = _fbm(s * 0.8, l * 0.8, 1.0, fp * 0.8)
    fine = _fbm(s * 3.1, l * 3.1, 2.0, fp * 3.1, octaves=1)
    asphalt = (0.2 + 0.25 * n + 0.04 * fine)[..., None] * jnp.array([1.0, 1.0, 1.05])
    dashes = _coverage(l, W.LANE_DIVIDER - 0.08, W.LANE_DIVIDER + 0.08, fp) * _pulse(s, 6.0, 0.0, 0.5, fp)
    edges = (_coverage(l, W.ROAD_RIGHT - 0.32, W.ROAD_RIGHT - 0.18, fp)
             + _coverage(l, W.ROAD_LEFT + 0.18, W.ROAD_LEFT + 0.32, fp))
    asphalt = _mix(asphalt, jnp.array([0.85, 0.85, 0.8]), jnp.clip(dashes + edges, 0, 1))
    kerb = _mix(jnp.array([0.55, 0.55, 0.55]), jnp.array([0.72, 0.72, 0.7]), _pulse(s, 1.0, 0.0, 0.5, fp))
    grout = jnp.clip(_pulse(s, 0.8, 0.0, 0.06, fp) + _pulse(l, 0.8, 0.0, 0.06, fp), 0, 1)
    sidewalk = (0.42 + 0.25 * n)[..., None] * jnp.array([1.0, 0.93, 0.85]) * (1 - 0.15 * grout)[..., None]
    terrain = (0.2 + 0.35 * n + 0.12 * fine)[..., None] * jnp.array([0.55, 0.7, 0.3])
    right, left = l - W.ROAD_RIGHT, W.ROAD_LEFT - l  # distance beyond each road edge
    beyond = jnp.maximum(right, left)
    material = jnp.where(beyond <= 0, W.MAT_ASPHALT,
                         jnp.where(beyond <= W.KERB, W.MAT_KERB, jnp.where(beyond <= W.KERB + W.SIDEWALK, W.MAT_SIDEWALK, W.MAT_TERRAIN)))
    albedo = jnp.select(
        [material[..., None] == m for m in (W.MAT_ASPHALT, W.MAT_KERB, W.MAT_SIDEWALK)], [asphalt, kerb, sidewalk], terrain
    )
    return material, albedo


def _object_albedo(material, colour, u, height, full_height, point, fp):
    """Albedo of boxes and spheres from object coordinates, so the texture moves with it.

    ``u`` runs along the face that was hit, ``height`` is above the object's bottom,
    ``fp`` the pixel footprint on the surface (metres).
    """
    n = _fbm(u * 1.3, height * 1.3, 5.0, fp * 1.3)
    base = colour * (0.65 + 0.6 * n)[..., None]
    window = _pulse(u, 2.6, 0.25, 0.75, fp) * _pulse(height, 3.0, 0.35, 0.8, fp) * _coverage(height, 2.0, 1e4, fp)
    facade = _mix(base, jnp.array([0.12, 0.15, 0.22]) + 0.08 * n[..., None], window)
    car = _mix(base, jnp.array([0.08, 0.1, 0.12]), _coverage(height, full_height * 0.62, 1e4, fp))
    crown_n = _fbm(point[..., 0] * 1.7 + point[..., 1] * 0.9, point[..., 2] * 1.7 - point[..., 1] * 0.7, 9.0, fp * 1.7)
    crown = colour * (0.6 + 0.8 * crown_n)[..., None]
    return jnp.select([material[..., None] == W.MAT_FACADE, material[..., None] == W.MAT_CAR,
                       material[..., None] == W.MAT_CROWN], [facade, car, crown], base)


# ----------------------------------------------------------------------------- casting


def _to_box(x, c, s):
    """World-frame vectors ``[..., 3]`` into a box frame rotated by ``yaw`` about y."""
    return jnp.stack([c * x[..., 0] - s * x[..., 2], x[..., 1], s * x[..., 0] + c * x[..., 2]], -1)


def _box_distance(origins, dirs, b):
    """``[N, B]`` distance along each ray to each box (``inf`` if missed).

    Written per axis so XLA fuses it into the argmin that follows, without materialising
    ``[N, B, 3]`` intermediates.
    """
    c, s = jnp.cos(b["yaw"])[None], jnp.sin(b["yaw"])[None]
    ox = origins[:, None, 0] - b["centre"][None, :, 0]
    oy = origins[:, None, 1] - b["centre"][None, :, 1]
    oz = origins[:, None, 2] - b["centre"][None, :, 2]
    dx, dy, dz = dirs[:, None, 0], dirs[:, None, 1], dirs[:, None, 2]
    local_o = (c * ox - s * oz, oy, s * ox + c * oz)
    local_d = (c * dx - s * dz, jnp.broadcast_to(dy, ox.shape), s * dx + c * dz)
    t_near = jnp.full(ox.shape, -jnp.inf, dirs.dtype)
    t_far = jnp.full(ox.shape, jnp.inf, dirs.dtype)
    for a in range(3):
        inv = 1.0 / jnp.where(jnp.abs(local_d[a]) < 1e-9, 1e-9, local_d[a])
        h = b["half"][None, :, a]
        t1, t2 = (-h - local_o[a]) * inv, (h - local_o[a]) * inv
        t_near = jnp.maximum(t_near, jnp.minimum(t1, t2))
        t_far = jnp.minimum(t_far, jnp.maximum(t1, t2))
    return jnp.where((t_far >= t_near) & (t_near > 1e-3), t_near, jnp.inf)


def _sphere_distance(origins, dirs, sp):
    """``[N, S]`` distance along each ray to each sphere (``inf`` if missed), per axis."""
    o = [origins[:, None, a] - sp["centre"][None, :, a] for a in range(3)]
    d = [dirs[:, None, a] for a in range(3)]
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    bq = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    disc = bq * bq - a * (o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - sp["radius"][None] ** 2)
    t = (-bq - jnp.sqrt(jnp.maximum(disc, 0.0))) / a
    return jnp.where((disc > 0) & (t > 1e-3), t, jnp.inf)


def _argmin_rows(x):
    """``argmin`` over axis 1 of a non-negative ``[N, M]`` float32 array, fast on CPU.

    XLA:CPU runs a variadic (value, index) reduction an order of magnitude slower than a
    plain ``min``; so the index is packed into the low bits of the value's (order-
    preserving) bit pattern and one integer ``min`` finds both. Values closer than
    ``2^-(23 - bits)`` relative tie, and the lower index wins.
    """
    bits = max(int(np.ceil(np.log2(max(x.shape[1], 2)))), 1)
    xi = jax.lax.bitcast_convert_type(jnp.maximum(x, 0.0).astype(jnp.float32), jnp.int32)
    key = (xi & ~((1 << bits) - 1)) | jnp.arange(x.shape[1], dtype=jnp.int32)[None]
    return jnp.min(key, axis=1) & ((1 << bits) - 1)


def _nearest(t):
    return _argmin_rows(t), jnp.min(t, axis=1)


def cast(origins, dirs, prims, ground_y, pixel_angle=0.0):
    """Nearest hit of each ray.

    Two passes: distances to every primitive reduce to the nearest one per ray; then only
    the winner's attributes (normal, texture coordinates) are computed.

    Args:
      origins: ``[N, 3]`` world-frame ray origins.
      dirs: ``[N, 3]`` directions (any length: ``t`` is in units of it).
      prims: pytree from ``gather_prims``.
      ground_y: the ground plane's ``y``.
      pixel_angle: angular size of a pixel (radians), for texture filtering; 0 gives
        unfiltered textures.

    Returns:
      dict of ``t [N]`` (``inf`` for sky), ``label``, ``albedo [N, 3]``, ``normal [N, 3]``,
      ``dynamic`` (hit a moving car), ``sky``.
    """
    big = jnp.asarray(jnp.inf, dirs.dtype)
    down = dirs[:, 1] > 1e-6
    t_ground = jnp.where(down, (ground_y - origins[:, 1]) / jnp.where(down, dirs[:, 1], 1.0), big)
    t_ground = jnp.where(t_ground > 1e-3, t_ground, big)
    b, sp = prims["boxes"], prims["spheres"]
    j_box, t_box = _nearest(_box_distance(origins, dirs, b))
    j_sph, t_sph = _nearest(_sphere_distance(origins, dirs, sp))
    ts = jnp.stack([t_ground, t_box, t_sph], -1)
    kind = jnp.argmin(ts, -1)
    t = jnp.min(ts, -1)
    t = jnp.where(t < MAX_DISTANCE * jnp.linalg.norm(dirs, axis=-1), t, big)
    sky = ~jnp.isfinite(t)
    point = origins + jnp.where(sky, 0.0, t)[:, None] * dirs
    dist = jnp.where(sky, 0.0, t) * jnp.linalg.norm(dirs, axis=-1)
    unit = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)

    # Ground: road coordinates from the nearest path sample in the window.
    path = prims["path"]
    dx = point[:, None, 0] - path["xz"][None, :, 0]
    dz = point[:, None, 2] - path["xz"][None, :, 1]
    k = _argmin_rows(dx * dx + dz * dz)
    rel = point[:, [0, 2]] - path["xz"][k]
    fwd = path["fwd"][k]
    s_road = path["s"][k] + jnp.sum(rel * fwd, -1)
    l_road = rel[:, 0] * fwd[:, 1] - rel[:, 1] * fwd[:, 0]  # right = (fwd_z, -fwd_x)
    # Footprint on a surface: distance x pixel angle, stretched by the grazing angle.
    fp_ground = dist * pixel_angle / jnp.maximum(jnp.abs(unit[:, 1]), 0.05)
    g_mat, g_albedo = _ground_albedo(s_road, l_road, fp_ground)
    g_label = jnp.select([g_mat == W.MAT_ASPHALT, g_mat == W.MAT_TERRAIN], [sem.ROAD, sem.TERRAIN], sem.SIDEWALK)

    # The winning box: local hit point, the face's axis, its normal.
    cb, sb = jnp.cos(b["yaw"][j_box]), jnp.sin(b["yaw"][j_box])
    half = b["half"][j_box]
    local = _to_box(point - b["centre"][j_box], cb, sb)
    axis = jnp.argmax(jnp.abs(local) / jnp.maximum(half, 1e-6), -1)
    n_local = jnp.sign(jnp.take_along_axis(local, axis[:, None], 1)) * jax.nn.one_hot(axis, 3, dtype=dirs.dtype)
    n_box = _to_box(n_local, cb, -sb)
    u_face = jnp.where(axis == 0, local[:, 2], local[:, 0])
    fp_box = dist * pixel_angle / jnp.maximum(jnp.abs(jnp.sum(unit * n_box, -1)), 0.05)
    b_albedo = _object_albedo(b["material"][j_box], b["colour"][j_box], u_face, half[:, 1] - local[:, 1],
                              2 * half[:, 1], point, fp_box)
    # The winning sphere.
    sc = sp["centre"][j_sph]
    n_sph = (point - sc) / jnp.maximum(sp["radius"][j_sph], 1e-6)[:, None]
    fp_sph = dist * pixel_angle / jnp.maximum(jnp.abs(jnp.sum(unit * n_sph, -1)), 0.05)
    s_albedo = _object_albedo(sp["material"][j_sph], sp["colour"][j_sph], point[:, 0] + point[:, 2], -point[:, 1],
                              jnp.ones_like(t), point, fp_sph)

    pick = lambda g, bx, sph: jnp.select([kind == 0, kind == 1], [g, bx], sph)  # noqa: E731
    pick3 = lambda g, bx, sph: jnp.select([kind[:, None] == 0, kind[:, None] == 1], [g, bx], sph)  # noqa: E731
    label = jnp.where(sky, sem.SKY, pick(g_label, b["label"][j_box], sp["label"][j_sph]))
    normal = pick3(jnp.broadcast_to(jnp.array([0.0, -1.0, 0.0], dirs.dtype), point.shape), n_box, n_sph)
    albedo = pick3(g_albedo, b_albedo, s_albedo)
    dynamic = (kind == 1) & b["dynamic"][j_box] & ~sky
    return {"t": t, "label": label.astype(jnp.int32), "albedo": albedo, "normal": normal, "dynamic": dynamic, "sky": sky}


#: ``cast`` compiled once per ray count (the LiDAR's scans all have the same).
cast_jit = jax.jit(cast)


def _shade(hit, dirs_world):
    lambert = jnp.maximum(jnp.sum(hit["normal"] * jnp.asarray(_SUN, hit["normal"].dtype), -1), 0.0)
    rgb = hit["albedo"] * (0.45 + 0.6 * lambert)[..., None]
    up = jnp.clip(-dirs_world[..., 1] / jnp.linalg.norm(dirs_world, axis=-1), 0, 1)
    sky = jnp.array([0.78, 0.86, 0.95]) * (1 - up[..., None]) + jnp.array([0.42, 0.58, 0.85]) * up[..., None]
    return jnp.clip(jnp.where(hit["sky"][..., None], sky, rgb), 0.0, 1.0)


@functools.partial(jax.jit, static_argnames=("height", "width", "supersample"))
def _render(prims, ground_y, T_w_c, K, exposure, *, height, width, supersample):
    f = supersample
    K_f = G.scale_intrinsics(K, f, f)
    rays_c = jnp.concatenate([G.pixel_grid(f * height, f * width), jnp.ones((f * height, f * width, 1), jnp.float32)], -1)
    rays_c = (rays_c @ jnp.linalg.inv(K_f).T).reshape(-1, 3)  # camera z = 1: t is depth
    dirs = rays_c @ T_w_c[:3, :3].T
    origins = jnp.broadcast_to(T_w_c[:3, 3], dirs.shape)
    hit = cast(origins, dirs, prims, ground_y, pixel_angle=1.0 / K_f[0, 0])
    rgb = (_shade(hit, dirs) * exposure).reshape(height, f, width, f, 3).mean(axis=(1, 3))
    # Geometry and labels at the pixel centre: with an odd supersampling factor that is
    # the middle sample; with an even one, cast the centre rays separately.
    if f % 2 == 1:
        centre = lambda x: x.reshape(height, f, width, f)[:, f // 2, :, f // 2]  # noqa: E731
        t, label, dyn, sky = (centre(hit[k]) for k in ("t", "label", "dynamic", "sky"))
    else:
        rays = jnp.concatenate([G.pixel_grid(height, width), jnp.ones((height, width, 1), jnp.float32)], -1)
        d0 = (rays @ jnp.linalg.inv(K).T).reshape(-1, 3) @ T_w_c[:3, :3].T
        h0 = cast(jnp.broadcast_to(T_w_c[:3, 3], d0.shape), d0, prims, ground_y)
        t, label, dyn, sky = (h0[k].reshape(height, width) for k in ("t", "label", "dynamic", "sky"))
    depth = jnp.where(sky, SKY_DEPTH, t)
    # float32 out even where x64 is on (constants would otherwise promote).
    return {"rgb": jnp.clip(rgb, 0, 1).astype(jnp.float32), "depth": depth.astype(jnp.float32), "semantics": label,
            "dynamic": dyn, "sky": sky}


def gather_prims(world: W.World, frame: int, position=None, *, cull_behind: bool = True) -> dict:
    """The fixed-size primitive set for a frame: nearest static boxes and spheres, all of
    the frame's moving cars, and the path window around the camera.

    ``position`` overrides the camera position (the LiDAR's); ``cull_behind=False`` keeps
    primitives behind the camera in the running (a 360-degree scan needs them).
    """
    pos = world.T_w_c[frame, :3, 3] if position is None else np.asarray(position)

    def nearest(arrays, n, dist):
        idx = np.argsort(dist)[:n]
        out = {k: v[idx] for k, v in arrays.items()}
        pad = n - len(idx)
        if pad > 0:  # far away, zero size: never hit
            for k, v in out.items():
                filler = np.zeros((pad,) + v.shape[1:], v.dtype)
                if k == "centre":
                    filler[:] = 1e6
                out[k] = np.concatenate([v, filler])
        return out

    # Nearest first; a primitive wholly behind the camera is pushed to the back of the
    # queue. The box budget is the caster's cost: far objects past it are dropped.
    fwd_c = world.T_w_c[frame, :3, 2]
    bx = world.boxes
    radius = np.linalg.norm(bx["half"], axis=1)
    d_box = np.linalg.norm(bx["centre"] - pos, axis=1) - radius
    if cull_behind:
        d_box = np.where((bx["centre"] - pos) @ fwd_c < -radius, d_box + 1e4, d_box)
    boxes = nearest({**bx, "dynamic": np.zeros(len(d_box), bool)}, MAX_BOXES - world.cars["centre"].shape[1], d_box)
    cars = world.cars
    moving = {"centre": cars["centre"][frame], "yaw": cars["yaw"][frame], "half": cars["half"], "label": cars["label"],
              "material": cars["material"], "colour": cars["colour"], "dynamic": np.ones(len(cars["label"]), bool)}
    boxes = {k: np.concatenate([boxes[k], moving[k]]).astype(boxes[k].dtype) for k in boxes}
    sp = world.spheres
    d_sph = np.linalg.norm(sp["centre"] - pos, axis=1) - sp["radius"]
    if cull_behind:
        d_sph = np.where((sp["centre"] - pos) @ fwd_c < -sp["radius"], d_sph + 1e4, d_sph)
    spheres = nearest(sp, MAX_SPHERES, d_sph)
    spheres["radius"] = np.where(spheres["centre"][:, 0] > 1e5, 0.0, spheres["radius"]).astype(np.float32)
    # Every other path sample (1 m apart), from 40 m behind the camera to 150 m ahead;
    # the lateral offset is measured against the local direction, so it stays exact.
    n = len(world.path_s)
    i = int(np.argmin(np.linalg.norm(world.path_xz - pos[[0, 2]], axis=1)))
    idx = np.clip(i - 80 + 2 * np.arange(PATH_WINDOW), 0, n - 1)
    fwd = world.path_xz[np.minimum(idx + 1, n - 1)] - world.path_xz[np.maximum(idx - 1, 0)]
    fwd = fwd / np.linalg.norm(fwd, axis=1, keepdims=True)
    path = {"xz": world.path_xz[idx], "s": world.path_s[idx], "fwd": fwd.astype(np.float32)}
    return {"boxes": boxes, "spheres": spheres, "path": path}


def render_frame(world: W.World, frame: int, K, height: int, width: int, *, supersample: int = 1) -> dict:
    """Renders one frame of ``world`` with the pinhole ``K`` at ``height x width``.

    Args:
      supersample: colour samples per pixel along each axis (anti-aliasing); depth,
        labels and the motion mask are exact at the pixel centres.

    Returns:
      numpy dict: ``rgb [H, W, 3]`` float32 in [0, 1], ``depth [H, W]`` (camera z, metres;
      ``SKY_DEPTH`` on sky), ``semantics [H, W]`` int32 trainIds, ``dynamic [H, W]`` bool
      (moving cars), ``sky [H, W]`` bool.
    """
    out = _render(gather_prims(world, frame), world.ground_y, world.T_w_c[frame], np.asarray(K, np.float32),
                  world.exposure[frame], height=height, width=width, supersample=supersample)
    return {k: np.asarray(v) for k, v in out.items()}
