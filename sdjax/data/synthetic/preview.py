"""A picture of a drive: RGB, depth, semantics (noisy and exact) and the motion mask."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sdjax.data import semantics as sem
from sdjax.data.synthetic.dataset import SyntheticDrive


def depth_colour(depth: np.ndarray, *, sky: np.ndarray | None = None) -> np.ndarray:
    """``[H, W]`` depth -> ``[H, W, 3]`` uint8 RGB, magma on disparity scaled to its 95th percentile."""
    import matplotlib

    disp = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), 0.0)
    vmax = np.percentile(disp[disp > 0], 95) if np.any(disp > 0) else 1.0
    rgb = matplotlib.colormaps["magma"](np.clip(disp / vmax, 0, 1))[..., :3]
    if sky is not None:
        rgb[sky] = 0.0
    return (rgb * 255).astype(np.uint8)


def preview_strip(drive: SyntheticDrive, frames, path: str | Path) -> Path:
    """Writes a PNG with one row per frame: RGB | depth | noisy semantics | exact | dynamic."""
    rows = []
    for i in frames:
        f = drive.frame(i)
        dyn = np.zeros_like(f["rgb"], dtype=np.uint8)
        dyn[f["dynamic"]] = (255, 80, 40)
        rgb8 = (f["rgb"] * 255).astype(np.uint8)
        dyn = np.where(f["dynamic"][..., None], dyn, rgb8 // 3)
        tiles = [rgb8, depth_colour(f["depth"], sky=f["sky"]), sem.colorize(f["semantics"]),
                 sem.colorize(f["semantics_exact"]), dyn]
        sep = np.full((f["rgb"].shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate([x for t in tiles for x in (t, sep)][:-1], axis=1))
    hsep = np.full((4, rows[0].shape[1], 3), 255, np.uint8)
    image = np.concatenate([x for r in rows for x in (r, hsep)][:-1], axis=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return path
