"""A picture of a drive: RGB, depth, semantics (noisy and exact) and the motion mask."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sdjax import semantics as sem
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.visual import depth_colour, to_uint8, write_rgb


def preview_strip(drive: SyntheticDrive, frames, path: str | Path) -> Path:
    """Writes a PNG with one row per frame: RGB | depth | noisy semantics | exact | dynamic."""
    rows = []
    for i in frames:
        f = drive.frame(i)
        dyn = np.zeros_like(f["rgb"], dtype=np.uint8)
        dyn[f["dynamic"]] = (255, 80, 40)
        rgb8 = to_uint8(f["rgb"])
        dyn = np.where(f["dynamic"][..., None], dyn, rgb8 // 3)
        tiles = [rgb8, depth_colour(f["depth"], sky=f["sky"]), sem.colorize(f["semantics"]),
                 sem.colorize(f["semantics_exact"]), dyn]
        sep = np.full((f["rgb"].shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate([x for t in tiles for x in (t, sep)][:-1], axis=1))
    hsep = np.full((4, rows[0].shape[1], 3), 255, np.uint8)
    image = np.concatenate([x for r in rows for x in (r, hsep)][:-1], axis=0)
    return write_rgb(path, image)
