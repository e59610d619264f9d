"""Make exact labels look like a pre-trained segmentation network's output.

Two kinds of error that such networks make (and that the paper's "noisy semantic
segmentation" has): boundaries that wander by a pixel or two, and blobs where a class is
confused with a similar one (road/sidewalk, building/wall, vegetation/terrain, car/truck,
pole/traffic sign). Both scale with ``strength`` (0 = exact labels).
"""

from __future__ import annotations

import cv2
import numpy as np

from sdjax import semantics as sem

#: Which class a confused blob turns into.
CONFUSIONS = {
    sem.ROAD: sem.SIDEWALK, sem.SIDEWALK: sem.ROAD, sem.BUILDING: sem.WALL, sem.WALL: sem.BUILDING,
    sem.FENCE: sem.WALL, sem.POLE: sem.TRAFFIC_SIGN, sem.TRAFFIC_SIGN: sem.POLE,
    sem.VEGETATION: sem.TERRAIN, sem.TERRAIN: sem.VEGETATION, sem.CAR: sem.TRUCK, sem.TRUCK: sem.CAR,
}
_LUT = np.arange(256, dtype=np.uint8)
for _a, _b in CONFUSIONS.items():
    _LUT[_a] = _b


def _smooth_field(rng, h, w, cell):
    """Low-frequency noise in [-1, 1]-ish, ``cell`` pixels per lattice step."""
    coarse = rng.normal(size=(max(h // cell, 1) + 2, max(w // cell, 1) + 2)).astype(np.float32)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)


def noisy_semantics(labels: np.ndarray, *, strength: float, seed: int) -> np.ndarray:
    """Returns a noisy copy of ``labels`` (``[H, W]`` trainIds), deterministic in ``seed``.

    Args:
      labels: exact labels.
      strength: 0 for none; 1 for about 2 px boundary jitter and confusion blobs over
        roughly 3% of the image.
      seed: noise seed.
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"noisy_semantics: argument `labels` must have shape [H, W], got shape {labels.shape}")
    if strength < 0:
        raise ValueError(f"noisy_semantics: argument `strength` must be >= 0, got {strength}")
    if strength == 0:
        return labels.copy()
    rng = np.random.default_rng(seed)
    h, w = labels.shape
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    dx = 2.0 * strength * _smooth_field(rng, h, w, 12)
    dy = 2.0 * strength * _smooth_field(rng, h, w, 12)
    out = cv2.remap(labels.astype(np.uint8), gx + dx, gy + dy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    blobs = _smooth_field(rng, h, w, 16)
    confused = blobs > np.quantile(blobs, 1.0 - 0.03 * min(strength, 3.0))
    out = np.where(confused, _LUT[out], out)
    return out.astype(labels.dtype)
