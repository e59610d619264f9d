"""The networks and their inference: the dual-encoder DispNet depth network, SfMLearner's
pose network, ``Model`` (both graphs and their configs) and prediction over images."""

from sdjax.models.depth_net import DepthNet, DepthNetConfig, count_params
from sdjax.models.inference import predict_depths, predict_pair_poses
from sdjax.models.model import Model, init_model, predict_disparities, predict_poses, stack_frames
from sdjax.models.pose_net import PoseNet, PoseNetConfig, poses_to_T_src_tgt

__all__ = [
    "DepthNet", "DepthNetConfig", "Model", "PoseNet", "count_params", "init_model", "predict_depths",
    "PoseNetConfig", "predict_disparities", "predict_pair_poses", "predict_poses", "poses_to_T_src_tgt", "stack_frames",
]
