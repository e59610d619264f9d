"""Cityscapes trainIds, the 19 classes the paper's segmentation network predicts."""

from __future__ import annotations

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
    import numpy as np

    lut = np.zeros((256, 3), np.uint8)
    lut[: len(PALETTE)] = PALETTE
    return lut[np.asarray(labels).astype(np.uint8)]
