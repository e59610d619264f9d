"""A small model on the built-in synthetic world, sized for a 2-core CPU.

    sdjax train --config synthetic_small --workdir runs/synthetic_small

The paper's losses and weights (in sdjax's trainable forms, see docs/paper.md, "the paper
says / sdjax does"), dual encoder, at 64 x 208 with the depth network slimmed to a quarter of
its widths and the pose network to half; 1200 steps (4-12 minutes on 2 CPU cores, by the CPU) at a learning rate of 1e-3
instead of the paper's 2e-4, which is meant for 200K steps.
"""

from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

config = TrainConfig(
    steps=1200,
    batch_size=4,
    height=64,
    width=208,
    lr=1e-3,
    seed=0,
    depth=DepthNetConfig(width=0.25),
    pose=PoseNetConfig(width=0.5),
    data=DataConfig(source="synthetic", train_drives=6, frames_per_drive=24, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=200, keep_checkpoints=3, log_every=10, image_every=200),
)
