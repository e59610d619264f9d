"""A seeded procedural street laid along a camera trajectory.

The world is a flat ground plane (``y = camera_height`` in the world frame, y down like the
camera) whose material follows the trajectory: road, kerbs, sidewalks, terrain. On it
stand upright boxes (building facades, poles, signs, tree trunks, parked and moving cars)
and spheres (tree crowns). Everything is plain numpy arrays, so the JAX renderer can take
them as a pytree; a ``World`` is fully determined by its ``WorldConfig`` and seed.

Road coordinates: ``s`` is arc length along the camera path, ``l`` the signed lateral
offset from it (positive to the right of travel). The camera drives in the right lane:
the road spans ``l in [-5.25, 1.75]``, the lane divider is at ``l = -1.75``.
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import resources

import numpy as np

from sdjax import semantics as sem
from sdjax.data.trajectory import read_poses

# Materials (what the renderer's texture function switches on).
MAT_ASPHALT, MAT_KERB, MAT_SIDEWALK, MAT_TERRAIN = 0, 1, 2, 3
MAT_FACADE, MAT_POLE, MAT_SIGN, MAT_TRUNK, MAT_CROWN, MAT_CAR = 4, 5, 6, 7, 8, 9

# Lateral layout of the ground (metres from the camera path, positive right).
ROAD_LEFT, ROAD_RIGHT = -5.25, 1.75
KERB = 0.25
SIDEWALK = 3.0
LANE_DIVIDER = -1.75


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """What goes into a street. Defaults give a KITTI-like residential drive."""

    # Frames in the drive.
    length: int = 40
    # Trajectory: "procedural" (smooth random curve) or "kitti:NN" (a real KITTI odometry
    # ground-truth sequence from package data: 00 to 10), laid onto the flat ground (its
    # path, heading and the car's own pitch and roll: see ``_flat_kitti_poses``).
    trajectory: str = "procedural"
    # First frame of a KITTI sequence to use.
    kitti_start: int = 0
    # Procedural ego speed, metres per frame (KITTI drives at about 1 m per frame, 10 Hz).
    speed: float = 1.0
    # Height of the camera above the road (KITTI: 1.65 m).
    camera_height: float = 1.65
    # Cars driving ahead in the ego lane at about the ego speed (the case that breaks
    # self-supervised depth), and oncoming cars in the other lane.
    cars_ahead: int = 1
    cars_oncoming: int = 2
    # Probability of a parked car in each 8-20 m slot along the left road edge.
    parked_density: float = 0.5
    # Std of a per-frame multiplicative exposure change (0: none).
    exposure_jitter: float = 0.0

    def __post_init__(self):
        if self.length < 3:
            raise ValueError(f"WorldConfig.length: a drive needs at least 3 frames, got {self.length}")
        if self.speed <= 0:
            raise ValueError(f"WorldConfig.speed: must be positive (metres per frame), got {self.speed}")
        if not (self.trajectory == "procedural" or self.trajectory.startswith("kitti:")):
            raise ValueError(
                f"WorldConfig.trajectory: expected 'procedural' or 'kitti:NN', got {self.trajectory!r}"
            )
        for name in ("cars_ahead", "cars_oncoming"):
            if getattr(self, name) < 0:
                raise ValueError(f"WorldConfig.{name}: must be >= 0, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class World:
    """Arrays describing one drive. ``F`` frames, ``P`` path samples, ``B``/``D``/``S`` prims.

    Attributes:
      T_w_c: ``[F, 4, 4]`` camera-to-world poses.
      path_xz: ``[P, 2]`` dense camera path (0.5 m spacing), extended beyond both ends.
      path_s: ``[P]`` arc length of each sample.
      path_index: ``[F]`` index into the path of each frame's camera.
      boxes: dict of static upright boxes: ``centre [B, 3]``, ``yaw [B]``, ``half [B, 3]``,
        ``label [B]``, ``material [B]``, ``colour [B, 3]``.
      cars: dict of moving boxes, per frame: ``centre [F, D, 3]``, ``yaw [F, D]``, and
        ``half``, ``label``, ``material``, ``colour`` as above.
      spheres: dict ``centre [S, 3]``, ``radius [S]``, ``label``, ``material``, ``colour``.
      exposure: ``[F]`` multiplicative exposure per frame.
      ground_y: the road plane's ``y``.
    """

    T_w_c: np.ndarray
    path_xz: np.ndarray
    path_s: np.ndarray
    path_index: np.ndarray
    boxes: dict
    cars: dict
    spheres: dict
    exposure: np.ndarray
    ground_y: float


#: The KITTI odometry sequences with ground-truth poses, all in package data.
KITTI_SEQUENCES = tuple(f"{i:02d}" for i in range(11))


@functools.lru_cache(maxsize=None)
def _read_kitti_poses(name: str) -> np.ndarray:
    path = resources.files("sdjax.data.trajectories").joinpath(f"{name}.txt")
    if name not in KITTI_SEQUENCES or not path.is_file():
        raise ValueError(f"trajectory 'kitti:{name}': no such sequence in package data "
                         f"(have {KITTI_SEQUENCES[0]} to {KITTI_SEQUENCES[-1]})")
    poses = read_poses(path)
    poses.flags.writeable = False
    return poses


def load_kitti_poses(name: str) -> np.ndarray:
    """``[N, 4, 4]`` camera-to-world poses of a KITTI odometry sequence in package data
    (read once per process)."""
    return _read_kitti_poses(name).copy()


#: Frames over which a KITTI trajectory's pitch and roll are averaged to tell the road's
#: slope and bank from the car's own pitching and rolling (``_flat_kitti_poses``).
ROAD_TILT_SIGMA = 10.0


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """``x`` ``[N]`` under a Gaussian low-pass of ``sigma`` samples (edges held)."""
    r = int(np.ceil(4 * sigma))
    w = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return np.convolve(np.pad(x, r, mode="edge"), w / w.sum(), mode="valid")


@functools.lru_cache(maxsize=None)
def _flat_kitti_poses(name: str) -> np.ndarray:
    """A KITTI sequence's camera poses ``[N, 4, 4]`` laid onto the flat world: the real
    horizontal path and heading, and the camera's pitch and roll relative to the road.

    The world is a plane, the real road is not. Dropping only the height (and keeping the
    pitch and roll measured against the sequence's first frame) would tilt the camera
    against the flat ground wherever the real road climbs or leans, and make it travel off
    its optical axis by the slope: several degrees on 09's and 10's hills (the translation's
    vertical angle: std 3.2 and 3.4 deg against the real 0.5 and 0.9), a motion no car on a
    road makes. So the pitch and roll are split into the road's (their Gaussian low-pass over
    ``ROAD_TILT_SIGMA`` frames, about one second) and the car's (the rest: braking,
    bumps); the flat camera keeps the car's (std 0.1-0.45 deg over 00-10).
    """
    T = _read_kitti_poses(name)
    R = T[:, :3, :3]
    # R = R_y(yaw) R_x(pitch) R_z(roll), the camera's y pointing down.
    yaw = heading(R)
    pitch = np.arcsin(np.clip(-R[:, 1, 2], -1.0, 1.0))
    roll = np.arctan2(R[:, 1, 0], R[:, 1, 1])
    pitch = pitch - _smooth(pitch, ROAD_TILT_SIGMA)
    roll = roll - _smooth(roll, ROAD_TILT_SIGMA)
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    z, o = np.zeros_like(pitch), np.ones_like(pitch)
    R_x = np.stack([np.stack([o, z, z], -1), np.stack([z, cp, -sp], -1), np.stack([z, sp, cp], -1)], -2)
    R_z = np.stack([np.stack([cr, -sr, z], -1), np.stack([sr, cr, z], -1), np.stack([z, z, o], -1)], -2)
    flat = np.tile(np.eye(4), (len(T), 1, 1))
    flat[:, :3, :3] = np.stack([yaw_matrix(a) for a in yaw]) @ R_x @ R_z
    flat[:, 0, 3], flat[:, 2, 3] = T[:, 0, 3], T[:, 2, 3]
    flat.flags.writeable = False
    return flat


def heading(T: np.ndarray) -> np.ndarray:
    """``[..., 3+, 3+]`` rotations (or transforms) -> ``[...]`` their angle about the camera's
    vertical axis (y down), radians: the inverse of ``yaw_matrix``."""
    return np.arctan2(T[..., 0, 2], T[..., 2, 2])


def yaw_matrix(psi):
    """``[3, 3]`` rotation by ``psi`` radians about the camera's vertical axis (y down): a
    camera pose with this rotation faces ``(sin psi, 0, cos psi)``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _camera_path(cfg: WorldConfig, rng):
    """Camera poses ``[F, 4, 4]`` and the path polyline, flat (camera at y = 0)."""
    if cfg.trajectory == "procedural":
        s = np.cumsum(cfg.speed * (1 + 0.08 * np.sin(np.arange(cfg.length) * 0.3 + rng.uniform(0, 6))))
        s -= s[0]
        amp = rng.uniform(0.05, 0.25, size=2) * rng.choice([-1, 1], size=2)
        per = rng.uniform(60, 160, size=2)
        ph = rng.uniform(0, 2 * np.pi, size=2)
        psi_at = lambda x: amp[0] * np.sin(2 * np.pi * x / per[0] + ph[0]) + amp[1] * np.sin(2 * np.pi * x / per[1] + ph[1])  # noqa: E731
        grid = np.arange(-150.0, s[-1] + 150.0, 0.5)
        psi = psi_at(grid)
        step = np.stack([np.sin(psi), np.cos(psi)], -1) * 0.5
        xz = np.cumsum(step, 0)
        xz -= np.array([np.interp(0.0, grid, xz[:, 0]), np.interp(0.0, grid, xz[:, 1])])
        T = np.tile(np.eye(4), (cfg.length, 1, 1))
        for f, sf in enumerate(s):
            T[f, :3, :3] = yaw_matrix(psi_at(sf))
            T[f, 0, 3] = np.interp(sf, grid, xz[:, 0])
            T[f, 2, 3] = np.interp(sf, grid, xz[:, 1])
        return T, xz, grid
    name = cfg.trajectory.split(":", 1)[1]
    poses = _flat_kitti_poses(name)
    if cfg.kitti_start + cfg.length > len(poses):
        raise ValueError(
            f"WorldConfig: kitti:{name} has {len(poses)} frames, cannot take {cfg.length} from {cfg.kitti_start}"
        )
    T = poses[cfg.kitti_start : cfg.kitti_start + cfg.length].copy()
    # Start at the origin, facing +z: undo the first frame's heading and position only, so
    # that the ground stays the plane y = camera_height under every frame.
    T_0 = np.eye(4)
    T_0[:3, :3] = yaw_matrix(heading(T[0]))
    T_0[:3, 3] = T[0, :3, 3]
    T = np.linalg.inv(T_0) @ T
    xz = T[:, [0, 2], 3]
    seg = np.linalg.norm(np.diff(xz, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-3])  # standing still adds no path
    s_u, xz_u = s[keep], xz[keep]
    d0 = T[0, [0, 2], 2] / np.linalg.norm(T[0, [0, 2], 2])
    d1 = T[-1, [0, 2], 2] / np.linalg.norm(T[-1, [0, 2], 2])
    grid = np.arange(-150.0, s_u[-1] + 150.0, 0.5)
    inside = (grid >= 0) & (grid <= s_u[-1])
    path = np.where(
        (grid < 0)[:, None], xz_u[0] + grid[:, None] * d0,
        np.where((grid > s_u[-1])[:, None], xz_u[-1] + (grid - s_u[-1])[:, None] * d1, 0.0),
    )
    path[inside, 0] = np.interp(grid[inside], s_u, xz_u[:, 0])
    path[inside, 1] = np.interp(grid[inside], s_u, xz_u[:, 1])
    return T, path, grid


def _frame_on_path(path_xz, path_s, s, l):
    """World (x, z) and heading of the point at arc length ``s``, lateral offset ``l``."""
    x = np.interp(s, path_s, path_xz[:, 0])
    z = np.interp(s, path_s, path_xz[:, 1])
    i = np.clip(np.searchsorted(path_s, s), 1, len(path_s) - 1)
    d = path_xz[i] - path_xz[i - 1]
    psi = np.arctan2(d[..., 0], d[..., 1])
    right = np.stack([np.cos(psi), -np.sin(psi)], -1)
    return np.stack([x, z], -1) + np.asarray(l)[..., None] * right, psi


class _Prims:
    def __init__(self):
        self.rows = []

    def add(self, xz, y_top, y_bottom, psi, half_w, half_l, label, material, colour):
        cx, cz = xz
        self.rows.append(
            (np.array([cx, 0.5 * (y_top + y_bottom), cz]), psi, np.array([half_w, 0.5 * (y_bottom - y_top), half_l]),
             label, material, np.asarray(colour, float))
        )

    def arrays(self):
        if not self.rows:
            return {"centre": np.zeros((0, 3), np.float32), "yaw": np.zeros(0, np.float32), "half": np.zeros((0, 3), np.float32),
                    "label": np.zeros(0, np.int32), "material": np.zeros(0, np.int32), "colour": np.zeros((0, 3), np.float32)}
        c, yaw, half, label, mat, col = zip(*self.rows)
        return {"centre": np.array(c, np.float32), "yaw": np.array(yaw, np.float32), "half": np.array(half, np.float32),
                "label": np.array(label, np.int32), "material": np.array(mat, np.int32), "colour": np.array(col, np.float32)}


def _car_colour(rng):
    palette = np.array([[0.8, 0.1, 0.1], [0.1, 0.2, 0.7], [0.85, 0.85, 0.85], [0.15, 0.15, 0.15],
                        [0.6, 0.6, 0.65], [0.9, 0.7, 0.1], [0.2, 0.5, 0.3]])
    return palette[rng.integers(len(palette))] * rng.uniform(0.8, 1.1)


def make_world(config: WorldConfig, seed: int) -> World:
    """Builds the street for ``config`` deterministically from ``seed``."""
    rng = np.random.default_rng(seed)
    T_w_c, path_xz, path_s = _camera_path(config, rng)
    ground = config.camera_height
    s_end = path_s[-1] - 150.0
    lo, hi = -40.0, s_end + 110.0
    at = lambda s, l: _frame_on_path(path_xz, path_s, s, l)  # noqa: E731

    static = _Prims()
    # Building facades on both sides, with gaps.
    for side, l0 in ((1, ROAD_RIGHT + KERB + SIDEWALK + 1.0), (-1, ROAD_LEFT - KERB - SIDEWALK - 1.0)):
        s = lo + rng.uniform(0, 5)
        while s < hi:
            length, depth = rng.uniform(8, 20), rng.uniform(8, 14)
            setback = l0 + side * rng.uniform(0, 2.5)
            xz, psi = at(s + length / 2, setback + side * depth / 2)
            height = rng.uniform(6, 18)
            colour = rng.uniform([0.45, 0.35, 0.3], [0.9, 0.8, 0.75])
            static.add(xz, ground - height, ground, psi, depth / 2, length / 2, sem.BUILDING, MAT_FACADE, colour)
            s += length + rng.uniform(0, 7) * (rng.uniform() < 0.6)
    # Poles (some with a sign) on the right sidewalk.
    s = lo + rng.uniform(0, 10)
    while s < hi:
        xz, psi = at(s, ROAD_RIGHT + KERB + 0.6)
        static.add(xz, ground - 5.0, ground, psi, 0.09, 0.09, sem.POLE, MAT_POLE, [0.55, 0.55, 0.6])
        if rng.uniform() < 0.4:
            xz, psi = at(s, ROAD_RIGHT + KERB + 0.3)
            static.add(xz, ground - 4.9, ground - 4.1, psi + np.pi / 2, 0.04, 0.4, sem.TRAFFIC_SIGN, MAT_SIGN,
                       [0.1, 0.2, 0.8] if rng.uniform() < 0.5 else [0.85, 0.1, 0.1])
        s += rng.uniform(14, 26)
    # Trees on the left sidewalk: trunk box and crown sphere.
    crowns = []
    s = lo + rng.uniform(0, 8)
    while s < hi:
        xz, psi = at(s, ROAD_LEFT - KERB - SIDEWALK + 0.8)
        crown_y = ground - rng.uniform(3.2, 4.5)
        static.add(xz, crown_y, ground, psi, 0.15, 0.15, sem.VEGETATION, MAT_TRUNK, [0.35, 0.25, 0.15])
        crowns.append((np.array([xz[0], crown_y, xz[1]]), rng.uniform(1.3, 2.3)))
        s += rng.uniform(9, 22)
    # Parked cars along the left road edge.
    s = lo + rng.uniform(0, 6)
    while s < hi:
        if rng.uniform() < config.parked_density:
            xz, psi = at(s, ROAD_LEFT + 1.0)
            static.add(xz, ground - 1.5, ground, psi + rng.uniform(-0.05, 0.05), 0.9, 2.1, sem.CAR, MAT_CAR, _car_colour(rng))
        s += rng.uniform(8, 20)

    # Moving cars: s(t) along the road at a speed of their own.
    frame_s = _frames_arclength(T_w_c, path_xz, path_s)
    ego_speed = max((frame_s[-1] - frame_s[0]) / max(config.length - 1, 1), 0.1)
    movers = []
    for k in range(config.cars_ahead):
        movers.append((rng.uniform(9, 22) + 12 * k, 0.0, ego_speed * rng.uniform(0.9, 1.1), 0.0))
    for k in range(config.cars_oncoming):
        movers.append((rng.uniform(20, 60) + 25 * k, LANE_DIVIDER * 2, -ego_speed * rng.uniform(0.8, 1.2), np.pi))
    n_f = config.length
    car = {"centre": np.zeros((n_f, len(movers), 3), np.float32), "yaw": np.zeros((n_f, len(movers)), np.float32),
           "half": np.tile(np.array([[0.9, 0.75, 2.1]], np.float32), (len(movers), 1)),
           "label": np.full(len(movers), sem.CAR, np.int32), "material": np.full(len(movers), MAT_CAR, np.int32),
           "colour": np.array([_car_colour(rng) for _ in movers], np.float32).reshape(len(movers), 3)}
    for j, (s0, l, v, dpsi) in enumerate(movers):
        s_t = s0 + v * np.arange(n_f)
        xz, psi = at(s_t, l)
        car["centre"][:, j] = np.stack([xz[:, 0], np.full(n_f, ground - 0.75), xz[:, 1]], -1)
        car["yaw"][:, j] = psi + dpsi

    spheres = {
        "centre": np.array([c for c, _ in crowns], np.float32).reshape(-1, 3),
        "radius": np.array([r for _, r in crowns], np.float32),
        "label": np.full(len(crowns), sem.VEGETATION, np.int32),
        "material": np.full(len(crowns), MAT_CROWN, np.int32),
        "colour": rng.uniform([0.15, 0.35, 0.1], [0.3, 0.55, 0.2], size=(len(crowns), 3)).astype(np.float32),
    }
    exposure = np.exp(config.exposure_jitter * rng.normal(size=n_f)).astype(np.float32)
    path_index = np.searchsorted(path_s, frame_s).astype(np.int32)
    return World(T_w_c=T_w_c.astype(np.float32), path_xz=path_xz.astype(np.float32), path_s=path_s.astype(np.float32),
                 path_index=path_index, boxes=static.arrays(), cars=car, spheres=spheres, exposure=exposure,
                 ground_y=float(ground))


def _frames_arclength(T_w_c, path_xz, path_s):
    """Arc length of each camera position along the path (nearest sample)."""
    cam = T_w_c[:, [0, 2], 3]
    d = np.linalg.norm(path_xz[None] - cam[:, None], axis=-1)
    return path_s[np.argmin(d, axis=1)]
