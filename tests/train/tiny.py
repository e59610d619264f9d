"""The tiny training config shared by the training tests (compiles in ~20 s, steps in ~0.15 s)."""

from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

TINY = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)

CONFIG_FILE = '''
from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

config = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)
'''
