"""Semantic maps for KITTI: Cityscapes labelId PNGs converted to the trainIds the pipeline reads."""

from __future__ import annotations

from pathlib import Path

import cv2
from tqdm.auto import tqdm

from sdjax.data.errors import DataError
from sdjax.errors import ArgumentError
from sdjax.outputs import Outputs
from sdjax.semantics import NUM_CLASSES, labelids_to_trainids


def convert_labels(input_dir: str | Path, out_dir: str | Path, *, show_progress: bool = True,
                   force: bool = False) -> list[Path]:
    """Reads every ``.png`` under ``input_dir`` (Cityscapes labelIds 0..33) and writes the same
    tree under ``out_dir`` with trainIds (0..18, 255 = ignore); returns the written paths.

    ``out_dir`` must not be ``input_dir`` or inside it (converting in place would destroy
    the labelIds), and a tree with no value above 18 is refused as trainIds already.
    Every map is checked before anything is written, and so is ``out_dir``: a map there
    that sdjax did not write is replaced only with ``force`` (``sdjax.outputs``).
    """
    src, dst = Path(input_dir), Path(out_dir)
    files = sorted(src.rglob("*.png")) if src.is_dir() else []
    if not files:
        raise ArgumentError("{input_dir}: no .png label maps found", input_dir=src)
    if dst.resolve() == src.resolve() or src.resolve() in dst.resolve().parents:
        raise ArgumentError("{out_dir} is or lies inside {input_dir:name}: converting in place would overwrite the "
                            "labelIds (and a second run would read trainIds as labelIds); choose another output folder",
                            out_dir=dst, input_dir=src)
    maps = []
    for path in tqdm(files, desc="check labels", unit="map", disable=not show_progress):
        labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if labels is None or labels.ndim != 2:
            raise DataError(path, "expected a single-channel label map of Cityscapes labelIds")
        try:
            labelids_to_trainids(labels)
        except ValueError as e:
            raise DataError(path, str(e)) from None
        maps.append(int(labels.max()))
    if max(maps) < NUM_CLASSES:
        # A street scene's labelIds always include values above 18 (vegetation 21, sky 23,
        # car 26, ...); trainIds never do. Converting trainIds again would scramble them.
        raise ArgumentError(f"{{input_dir}}: no value above {NUM_CLASSES - 1} in any of the {len(files)} maps: these "
                            "look like trainIds already (converting them again would scramble the classes)",
                            input_dir=src)
    outputs = Outputs(dst, arg="out_dir", command="kitti convert-labels", force=force, inputs=[src])
    names = [path.relative_to(src).as_posix() for path in files]
    outputs.claim(names)
    written = []
    for path in tqdm(files, desc="convert labels", unit="map", disable=not show_progress):
        train = labelids_to_trainids(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(target), train):
            raise OSError(f"{target}: could not write the trainId map")
        written.append(target)
    outputs.record(*names)
    return written
