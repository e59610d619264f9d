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
ROAD, SIDEWALK, BUILDING, POLE = 0, 1, 2, 5
VEGETATION, TERRAIN, SKY, CAR = 8, 9, 10, 13
