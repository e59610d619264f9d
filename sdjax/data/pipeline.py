"""Training batches. For now the synthetic world; the KITTI pipeline joins it (issue 6).

A batch is a pure function of ``(seed, step)``: which snippets make up step ``k`` does not
depend on what ran before, so the data-iterator position a checkpoint needs is the step
itself, and a resumed run sees exactly the batches of an uninterrupted one.
"""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from sdjax.data.synthetic.dataset import SplitSpec, make_split


class SyntheticSource:
    """Pre-renders the training drives of the synthetic world and serves batches.

    Batch layout (numpy): ``images [B, 3, H, W, 3]`` float32, ``semantics [B, 3, H, W]``
    int32 (noisy), ``K [B, 3, 3]``; frames ``t-1, t, t+1``.
    """

    def __init__(self, *, seed: int, drives: int, frames: int, height: int, width: int, semantic_noise: float,
                 split: str = "train", show_progress: bool = False):
        self.seed = seed
        spec = SplitSpec(drives=drives, length=frames, height=height, width=width)
        self.drives = make_split(split, spec, semantic_noise=semantic_noise)
        frames_all = [[d.frame(i) for i in tqdm(range(d.length), desc=f"render {split} drive {k + 1}/{drives}",
                                                 leave=False, disable=not show_progress)]
                      for k, d in enumerate(self.drives)]
        self.images = np.stack([[f["rgb"] for f in fs] for fs in frames_all])
        self.semantics = np.stack([[f["semantics"] for f in fs] for fs in frames_all]).astype(np.int32)
        self.K = self.drives[0].K
        self.index = [(d, j) for d in range(drives) for j in range(frames - 2)]

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, step: int, batch_size: int) -> dict:
        rng = np.random.default_rng([self.seed, step])
        picks = rng.choice(len(self.index), size=batch_size, replace=batch_size > len(self.index))
        d, j = np.array([self.index[p] for p in picks]).T
        window = j[:, None] + np.arange(3)[None]
        return {
            "images": self.images[d[:, None], window],
            "semantics": self.semantics[d[:, None], window],
            "K": np.broadcast_to(self.K, (batch_size, 3, 3)).copy(),
        }
