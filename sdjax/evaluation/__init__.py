"""Evaluation: Eigen depth metrics, SfMLearner ATE and KITTI odometry errors, inference, figures."""

from sdjax.evaluation.depth import compute_errors, crop_mask, evaluate_depth
from sdjax.evaluation.inference import predict_depths, predict_pair_poses
from sdjax.evaluation.pose import (align, ate_rmse, chain, evaluate_pose, kitti_errors, relative_poses, snippet_ate,
                                   umeyama, write_kitti, write_tum)

__all__ = [
    "align", "ate_rmse", "chain", "compute_errors", "crop_mask", "evaluate_depth", "evaluate_pose", "kitti_errors",
    "predict_depths", "predict_pair_poses", "relative_poses", "snippet_ate", "umeyama", "write_kitti", "write_tum",
]
