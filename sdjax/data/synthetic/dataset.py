"""Snippets ``(t-1, t, t+1)`` of synthetic drives, with exact ground truth, and the splits."""

from __future__ import annotations

import dataclasses

import numpy as np

from sdjax import geometry as G
from sdjax.data.synthetic.noise import noisy_semantics
from sdjax.data.synthetic.renderer import kitti_intrinsics, render_frame
from sdjax.data.synthetic.world import WorldConfig, heading, load_kitti_poses, make_world

#: Seed offsets of the splits: drive ``i`` of a split has seed ``SPLIT_SEEDS[split] + i``,
#: so train, val and test never share a world.
SPLIT_SEEDS = {"train": 100_000, "val": 200_000, "test": 300_000}
_MAX_DRIVES_PER_SPLIT = 100_000
#: The KITTI odometry sequences whose motion a split's drives follow with ``motion="kitti"``:
#: training drives segments of 00-08, held-out ones segments of 09 and 10 (the paper's
#: odometry split: Zhou et al.'s train and test sequences).
KITTI_MOTION = {"train": tuple(f"{i:02d}" for i in range(9)), "val": ("09", "10"), "test": ("09", "10")}
MOTIONS = ("procedural", "kitti")


class SyntheticDrive:
    """One procedural drive, rendered on demand (frames are cached).

    ``drive[j]`` is the snippet whose target is frame ``j + 1``; ``len(drive)`` is
    ``length - 2``. Fully deterministic for a given seed and configuration.

    Args:
      seed: the world's seed.
      length: frames in the drive.
      height, width: image size.
      world: extra ``WorldConfig`` fields (trajectory, moving cars, exposure jitter ...).
      semantic_noise: strength of the segmentation-like label noise (0: exact).
      supersample: colour samples per pixel along each axis.
    """

    def __init__(self, seed: int, length: int, height: int, width: int, *, semantic_noise: float = 0.5,
                 supersample: int = 1, **world):
        if height < 8 or width < 8:
            raise ValueError(f"SyntheticDrive: image size must be at least 8 x 8, got {height} x {width}")
        self.seed, self.height, self.width = int(seed), int(height), int(width)
        self.config = WorldConfig(length=length, **world)
        self.world = make_world(self.config, self.seed)
        self.K = kitti_intrinsics(height, width)
        self.semantic_noise = float(semantic_noise)
        self.supersample = int(supersample)
        self._frames: dict[int, dict] = {}

    @property
    def length(self) -> int:
        return self.config.length

    def frame(self, i: int) -> dict:
        """Frame ``i``: ``rgb``, ``depth``, ``semantics`` (noisy), ``semantics_exact``,
        ``dynamic``, ``sky``, ``T_w_c [4, 4]``, ``K [3, 3]``."""
        if not 0 <= i < self.length:
            raise IndexError(f"SyntheticDrive(seed={self.seed}): frame {i} outside 0..{self.length - 1}")
        if i not in self._frames:
            out = render_frame(self.world, i, self.K, self.height, self.width, supersample=self.supersample)
            out["semantics_exact"] = out["semantics"]
            out["semantics"] = noisy_semantics(out["semantics"], strength=self.semantic_noise,
                                               seed=self.seed * 7919 + i)
            out["T_w_c"] = self.world.T_w_c[i]
            out["K"] = self.K
            self._frames[i] = out
        return self._frames[i]

    def __len__(self) -> int:
        return self.length - 2

    def __getitem__(self, j: int) -> dict:
        if not 0 <= j < len(self):
            raise IndexError(f"SyntheticDrive(seed={self.seed}): snippet {j} outside 0..{len(self) - 1}")
        frames = [self.frame(j + k) for k in range(3)]
        snippet = {key: np.stack([f[key] for f in frames]) for key in
                   ("rgb", "depth", "semantics", "semantics_exact", "dynamic", "sky", "T_w_c")}
        snippet["images"] = snippet.pop("rgb")
        T = snippet["T_w_c"]
        snippet["T_src_tgt"] = np.stack([np.asarray(G.compose(G.se3_inverse(T[s]), T[1])) for s in (0, 2)])
        snippet["K"] = self.K
        return snippet

    def __iter__(self):
        return (self[j] for j in range(len(self)))


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """How many drives of what size a split holds."""

    # Drives in the split.
    drives: int
    # Frames per drive.
    length: int
    # Image size.
    height: int
    width: int


def _segment_turn(poses: np.ndarray, length: int) -> np.ndarray:
    """Mean absolute yaw (rad per frame) of every ``length``-frame segment of ``poses``."""
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    yaw = np.abs(heading(rel))
    c = np.concatenate([[0.0], np.cumsum(yaw)])
    return (c[length - 1:] - c[: len(c) - length + 1]) / (length - 1)


def kitti_segment(split: str, seed: int, length: int, *, stratum: tuple[int, int] | None = None,
                  sequence: str | None = None) -> dict:
    """Where a drive of ``split`` with ``motion="kitti"`` follows KITTI:
    ``{"trajectory": "kitti:NN", "kitti_start": i}``, frames ``i .. i + length - 1`` of a
    sequence of ``KITTI_MOTION[split]``, drawn from ``seed`` uniformly over every segment
    of that length in those sequences (a long sequence gives more drives than a short one;
    stops, turns and accelerations come as often as KITTI has them).

    ``stratum=(i, n)``: drawn instead from the ``i``-th of ``n`` equal shares of those
    segments ordered by their mean turn rate, so that ``n`` drives span KITTI's turns (a
    stratified sample: over its drives the same distribution, without the chance that a
    handful of uniform draws all come from straight road, which most of KITTI is).
    ``sequence``: from that one of the split's sequences only.
    """
    every = {n: load_kitti_poses(n) for n in KITTI_MOTION[split]}
    shortest = min(every, key=lambda n: len(every[n]))
    if length > len(every[shortest]):
        raise ValueError(f"make_split: {length} frames per drive is longer than KITTI sequence "
                         f"{shortest} ({len(every[shortest])} frames)")
    if sequence is not None and sequence not in every:
        raise ValueError(f"kitti_segment: split {split!r} follows sequences {list(every)}, got {sequence!r}")
    names = (sequence,) if sequence is not None else tuple(every)
    poses = [every[n] for n in names]
    sizes = np.array([len(p) for p in poses])
    starts = sizes - length + 1
    rng = np.random.default_rng([seed, 4_541])
    if stratum is None:
        k = int(rng.integers(starts.sum()))
    else:
        i, n = stratum
        if not 0 <= i < n:
            raise ValueError(f"kitti_segment: stratum must be (i, n) with 0 <= i < n, got {stratum}")
        order = np.argsort(np.concatenate([_segment_turn(p, length) for p in poses]), kind="stable")
        lo = i * len(order) // n
        hi = max((i + 1) * len(order) // n, lo + 1)
        k = int(order[rng.integers(lo, hi)])
    i = int(np.searchsorted(np.cumsum(starts), k, side="right"))
    return {"trajectory": f"kitti:{names[i]}", "kitti_start": k - int(starts[:i].sum())}


def make_split(split: str, spec: SplitSpec, *, motion: str = "procedural", **kwargs) -> list[SyntheticDrive]:
    """The drives of ``split`` ("train", "val" or "test"), seeds disjoint across splits.

    ``motion``: "procedural" (the world's own smooth curves at about 1 m/frame) or "kitti"
    (each drive follows a segment of a real KITTI odometry trajectory: ``kitti_segment``;
    training drive ``i`` of ``n`` from the ``i``-th stratum of turn rates, held-out drive
    ``i`` from sequence 09 when ``i`` is even and 10 when it is odd, so that two held-out
    drives follow both of the paper's test sequences).
    """
    if split not in SPLIT_SEEDS:
        raise ValueError(f"make_split: argument `split` must be one of {sorted(SPLIT_SEEDS)}, got {split!r}")
    if not 0 < spec.drives <= _MAX_DRIVES_PER_SPLIT:
        raise ValueError(f"make_split: SplitSpec.drives must be in 1..{_MAX_DRIVES_PER_SPLIT}, got {spec.drives}")
    if motion not in MOTIONS:
        raise ValueError(f"make_split: argument `motion` must be one of {list(MOTIONS)}, got {motion!r}")
    if motion == "kitti" and {"trajectory", "kitti_start"} & kwargs.keys():
        raise ValueError("make_split: motion 'kitti' chooses each drive's trajectory; drop `trajectory` and `kitti_start`")
    drives = []
    for i in range(spec.drives):
        seed = SPLIT_SEEDS[split] + i
        world = {}
        if motion == "kitti" and split == "train":
            world = kitti_segment(split, seed, spec.length, stratum=(i, spec.drives))
        elif motion == "kitti":
            world = kitti_segment(split, seed, spec.length, sequence=KITTI_MOTION[split][i % len(KITTI_MOTION[split])])
        drives.append(SyntheticDrive(seed, spec.length, spec.height, spec.width, **world, **kwargs))
    return drives
