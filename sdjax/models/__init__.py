"""The networks: the dual-encoder DispNet depth network and SfMLearner's pose network."""

from sdjax.models.depth_net import DepthNet, DepthNetConfig, count_params
from sdjax.models.pose_net import PoseNet, poses_to_T_src_tgt

__all__ = ["DepthNet", "DepthNetConfig", "PoseNet", "count_params", "poses_to_T_src_tgt"]
