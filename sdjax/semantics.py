"""Cityscapes trainIds, the 19 classes the paper's segmentation network predicts."""

from __future__ import annotations

import numpy as np

#: Class names by trainId (0..18); 255 is "ignore".
CLASSES = (
    "road", "sidewalk", "building", "wall", "fence", "pole", "traffic light",
    "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car", "truck",
    "bus", "train", "motorcycle", "bicycle",
)
NUM_CLASSES = len(CLASSES)
IGNORE = 255
ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE = 0, 1, 2, 3, 4, 5
TRAFFIC_LIGHT, TRAFFIC_SIGN = 6, 7
VEGETATION, TERRAIN, SKY, PERSON, RIDER, CAR, TRUCK, BUS = 8, 9, 10, 11, 12, 13, 14, 15

#: The Cityscapes colour of each trainId (RGB, 0..255), for pictures.
PALETTE = (
    (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153), (153, 153, 153),
    (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152), (70, 130, 180), (220, 20, 60),
    (255, 0, 0), (0, 0, 142), (0, 0, 70), (0, 60, 100), (0, 80, 100), (0, 0, 230), (119, 11, 32),
)


def colorize(labels):
    """``[H, W]`` trainIds -> ``[H, W, 3]`` uint8 Cityscapes colours (ignore is black)."""
    lut = np.zeros((256, 3), np.uint8)
    lut[: len(PALETTE)] = PALETTE
    return lut[np.asarray(labels).astype(np.uint8)]


#: Cityscapes labelId (0..33) -> trainId, from cityscapesScripts' ``labels.py``: the 19
#: evaluated classes keep their trainIds, everything else (void, parking, rail track,
#: guard rail, bridge, tunnel, polegroup, caravan, trailer) is ``IGNORE``.
LABELID_TO_TRAINID = (
    IGNORE, IGNORE, IGNORE, IGNORE, IGNORE, IGNORE, IGNORE, ROAD, SIDEWALK, IGNORE, IGNORE, BUILDING, WALL,
    FENCE, IGNORE, IGNORE, IGNORE, POLE, IGNORE, TRAFFIC_LIGHT, TRAFFIC_SIGN, VEGETATION, TERRAIN, SKY, PERSON,
    RIDER, CAR, TRUCK, BUS, IGNORE, IGNORE, 16, 17, 18,
)


def labelids_to_trainids(labels):
    """``[H, W]`` Cityscapes labelIds (0..33) -> uint8 trainIds (0..18, 255 = ignore).

    Raises ``ValueError`` for values that are not labelIds (the license-plate id -1
    is stored by some tools as 255 and maps to ignore).
    """
    labels = np.asarray(labels)
    lut = np.full(256, -1, np.int32)
    lut[: len(LABELID_TO_TRAINID)] = LABELID_TO_TRAINID
    lut[255] = IGNORE
    if labels.min(initial=0) < 0 or labels.max(initial=0) > 255 or np.any(lut[labels.astype(np.int64)] < 0):
        bad = np.unique(labels[(labels < 0) | (labels > 255) | (lut[np.clip(labels, 0, 255).astype(np.int64)] < 0)])
        raise ValueError(f"not Cityscapes labelIds (0..33): found {', '.join(map(str, bad[:8]))}")
    return lut[labels.astype(np.int64)].astype(np.uint8)
