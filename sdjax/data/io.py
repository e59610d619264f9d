"""Reading images and label maps, with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sdjax.data.errors import DataError, missing
from sdjax.semantics import IGNORE, NUM_CLASSES


def read_image(path) -> np.ndarray:
    """An 8-bit colour image file -> ``[H, W, 3]`` float32 RGB in [0, 1]."""
    path = Path(path)
    if not path.is_file():
        raise missing(path, "image")
    data = path.read_bytes()
    # libjpeg decodes a truncated JPEG with a grey bottom and only a warning on stderr.
    if path.suffix.lower() in (".jpg", ".jpeg") and data.rstrip(b"\x00")[-2:] != b"\xff\xd9":
        raise DataError(path, f"truncated JPEG ({len(data)} bytes, no end-of-image marker)")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None:
        raise DataError(path, f"not a readable image ({len(data)} bytes; corrupt or truncated?)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def check_labels(labels: np.ndarray, path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Checks a ``[H, W]`` map of Cityscapes trainIds (0..18, 255 = ignore)."""
    if labels.ndim != 2:
        raise DataError(path, f"expected a single-channel label map of trainIds, got shape {labels.shape}")
    if shape is not None and labels.shape != tuple(shape):
        raise DataError(path, f"label map is {labels.shape[0]} x {labels.shape[1]}, its image is {shape[0]} x {shape[1]}")
    bad = np.unique(labels[(labels >= NUM_CLASSES) & (labels != IGNORE)])
    if bad.size:
        raise DataError(path, f"labels must be Cityscapes trainIds 0..{NUM_CLASSES - 1} or {IGNORE}, found "
                              f"{', '.join(map(str, bad[:8]))} (labelIds? convert with `sdjax kitti convert-labels`)")
    return labels


def read_labels(path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A single-channel 8-bit PNG of trainIds -> ``[H, W]`` int32, checked (see ``check_labels``)."""
    path = Path(path)
    if not path.is_file():
        raise missing(path, "semantic label map")
    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise DataError(path, "not a readable label map (corrupt or truncated?)")
    return check_labels(labels, path, shape).astype(np.int32)


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """``[H, W, 3]`` -> ``[height, width, 3]`` with area interpolation (the training resize)."""
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def resize_labels(labels: np.ndarray, height: int, width: int) -> np.ndarray:
    """``[H, W]`` trainIds -> ``[height, width]`` int32, nearest neighbour (OpenCV's exact,
    pixel-centred variant), so no label is invented."""
    return cv2.resize(np.asarray(labels, np.uint8), (width, height),
                      interpolation=cv2.INTER_NEAREST_EXACT).astype(np.int32)
