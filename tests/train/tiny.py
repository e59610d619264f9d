"""The tiny training config shared by the training tests (compiles in ~20 s, steps in ~0.15 s)."""

import dataclasses

from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

TINY = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)

#: 300 steps that learn (lr 1e-3, no augmentation, more frames): trained once per suite by
#: the ``trained_tiny`` fixture (tests/conftest.py) for the learning and command tests.
LEARNED = dataclasses.replace(
    TINY, steps=300, lr=1e-3, runtime=dataclasses.replace(TINY.runtime, checkpoint_every=300, log_every=1),
    data=dataclasses.replace(TINY.data, train_drives=4, frames_per_drive=12, flip=False, color_jitter=False))

CONFIG_FILE = '''
from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

config = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)
'''
