"""KITTI raw and odometry: calibration, split files, images, semantics, LiDAR ground truth."""

from sdjax.data.errors import DataError
from sdjax.data.kitti.calib import Calibration, camera_matrix, read_calib_file
from sdjax.data.kitti.labels import convert_labels
from sdjax.data.kitti.layout import KittiOdometry, KittiRaw, open_layout
from sdjax.data.kitti.splits import SplitLine, available_splits, read_split, read_static_frames, snippet_index
from sdjax.data.kitti.velodyne import (
    GT_KINDS, export_gt_depths, generate_depth_map, lidar_overlay, load_velodyne_points, save_gt_depths,
)
from sdjax.data.kitti.annotated import annotated_path, export_annotated_depths, read_annotated_depth

__all__ = [
    "GT_KINDS", "annotated_path", "export_annotated_depths", "read_annotated_depth", "save_gt_depths",
    "Calibration", "DataError", "KittiOdometry", "camera_matrix", "KittiRaw", "SplitLine", "available_splits", "convert_labels",
    "export_gt_depths", "generate_depth_map", "lidar_overlay", "load_velodyne_points", "open_layout", "read_calib_file",
    "read_split", "read_static_frames", "snippet_index",
]
