"""The paper's losses as pure per-example kernels (batch them with ``jax.vmap``).

Every term returns ``(value, maps)``: its scalar and a dict of per-pixel maps.
"""

from sdjax.losses.objective import TERMS, ObjectiveConfig, objective, warp_source
from sdjax.losses.photometric import auto_mask, image_loss, reprojection_error, ssim_dissimilarity
from sdjax.losses.points import point_error, point_loss
from sdjax.losses.semantic import road_loss, semantic_loss, semantic_mismatch_mask, smoothed_label_distance
from sdjax.losses.smoothness import smoothness_loss

__all__ = [
    "TERMS",
    "ObjectiveConfig",
    "auto_mask",
    "image_loss",
    "objective",
    "point_error",
    "point_loss",
    "reprojection_error",
    "road_loss",
    "semantic_loss",
    "semantic_mismatch_mask",
    "smoothed_label_distance",
    "smoothness_loss",
    "ssim_dissimilarity",
    "warp_source",
]
