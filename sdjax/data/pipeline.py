"""Training batches: snippets ``(t-1, t, t+1)`` with their semantics and K, from the
synthetic world or from KITTI on disk, augmented, decoded in parallel and prefetched.

A batch is a pure function of ``(seed, step)``: ``stream`` picks the snippets of a step,
``augment`` flips and jitters them (and, with ``data.turn_degrees``, turns them) with draws
from ``(seed, step, slot)``, ``sources`` loads them (synthetic world or KITTI) and
``prefetch`` runs ahead of the step. This module is the front door to the four.

Batch layout (numpy): ``images [B, 3, H, W, 3]`` float32 in [0, 1] (what the losses
compare), ``inputs`` (the same, colour-jittered: what the networks see, as in
Monodepth2), ``semantics [B, 3, H, W]`` int32 trainIds, ``K [B, 3, 3]`` float32.
"""

from sdjax.data.augment import augment, color_jitter, flip_snippet, turn_snippet
from sdjax.data.prefetch import Prefetcher
from sdjax.data.sources import KittiSource, SyntheticSource, make_source, needs_semantics
from sdjax.data.stream import sample_indices

__all__ = ["KittiSource", "Prefetcher", "SyntheticSource", "augment", "color_jitter", "flip_snippet", "make_source",
           "needs_semantics", "sample_indices", "turn_snippet"]
