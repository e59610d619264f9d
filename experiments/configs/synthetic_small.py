"""A small model on the built-in synthetic world, sized for a 2-core CPU.

    sdjax train --config synthetic_small --workdir runs/synthetic_small

The paper's losses and weights, dual encoder, at 64 x 208 with the networks slimmed to a
quarter of their widths.
"""

from sdjax.config import DataConfig, TrainConfig
from sdjax.models import DepthNetConfig

config = TrainConfig(
    steps=2_000,
    batch_size=4,
    height=64,
    width=208,
    checkpoint_every=250,
    keep_checkpoints=3,
    log_every=10,
    image_every=250,
    seed=0,
    pose_width=0.5,
    depth=DepthNetConfig(width=0.25),
    data=DataConfig(source="synthetic", train_drives=6, frames_per_drive=24, semantic_noise=0.5),
)
