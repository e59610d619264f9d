"""Snippets ``(t-1, t, t+1)`` of synthetic drives, with exact ground truth, and the splits."""

from __future__ import annotations

import dataclasses

import numpy as np

from sdjax import geometry as G
from sdjax.data.synthetic.noise import noisy_semantics
from sdjax.data.synthetic.renderer import kitti_intrinsics, render_frame
from sdjax.data.synthetic.world import WorldConfig, make_world

#: Seed offsets of the splits: drive ``i`` of a split has seed ``SPLIT_SEEDS[split] + i``,
#: so train, val and test never share a world.
SPLIT_SEEDS = {"train": 100_000, "val": 200_000, "test": 300_000}
_MAX_DRIVES_PER_SPLIT = 100_000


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


def make_split(split: str, spec: SplitSpec, **kwargs) -> list[SyntheticDrive]:
    """The drives of ``split`` ("train", "val" or "test"), seeds disjoint across splits."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"make_split: argument `split` must be one of {sorted(SPLIT_SEEDS)}, got {split!r}")
    if not 0 < spec.drives <= _MAX_DRIVES_PER_SPLIT:
        raise ValueError(f"make_split: SplitSpec.drives must be in 1..{_MAX_DRIVES_PER_SPLIT}, got {spec.drives}")
    return [SyntheticDrive(SPLIT_SEEDS[split] + i, spec.length, spec.height, spec.width, **kwargs)
            for i in range(spec.drives)]
