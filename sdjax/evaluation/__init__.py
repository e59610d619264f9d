"""Evaluation: pure metrics and figures over arrays, the paper's protocols.

Eigen depth metrics (``depth``), SfMLearner's snippet ATE, Sim(3)-aligned trajectory ATE
and KITTI odometry errors (``pose``), and the pictures of results (``figures``). Nothing
here loads a checkpoint or trains: ``sdjax.jobs.evaluate`` feeds these functions.
"""

from sdjax.evaluation.depth import compute_errors, crop_mask, evaluate_depth, range_statistics, row_prior, scale_ratios
from sdjax.evaluation.figures import depth_strip, lidar_error_strip, trajectory_plot
from sdjax.evaluation.pose import (align, ate_parts, ate_rmse, chain, evaluate_pose, kitti_errors, mean_odometry, motion_statistics,
                                   relative_poses, rotation_gain, sideways_coupling, snippet_ate, translation_angles,
                                   umeyama, yaw_degrees)

__all__ = [
    "align", "ate_parts", "ate_rmse", "chain", "compute_errors", "crop_mask", "depth_strip", "evaluate_depth", "evaluate_pose",
    "kitti_errors", "lidar_error_strip", "mean_odometry", "motion_statistics", "range_statistics", "relative_poses", "rotation_gain", "row_prior", "scale_ratios", "sideways_coupling", "snippet_ate",
    "trajectory_plot", "translation_angles", "umeyama", "yaw_degrees",
]
