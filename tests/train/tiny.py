"""The tiny training config shared by the training tests.

One program for as many tests as can share it: the training tests, the learned run, the
main job's and the KITTI recipes' shrunk runs and the notebook's fast setting all train
this network at this size, batch and learning rate (1e-3, synthetic_small's), so the
suite compiles its step once (the persistent compilation cache, ``tests/conftest.py``), and
once more for the learned run, whose process runs at other XLA flags."""

import dataclasses

from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

TINY = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, lr=1e-3, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)

#: 300 steps that learn (no augmentation, more frames; TINY's step, so that the learning
#: test vouches for the step the other tests run): trained once per suite by the
#: ``trained_tiny`` fixture (tests/conftest.py, in a process of its own at other XLA
#: flags, so it compiles its own copy) for the learning and command tests.
LEARNED = dataclasses.replace(
    TINY, steps=300, runtime=dataclasses.replace(TINY.runtime, checkpoint_every=300, log_every=1),
    data=dataclasses.replace(TINY.data, train_drives=4, frames_per_drive=12, flip=False, color_jitter=False))


#: TINY without the auto-mask and the mask M, at lr 2e-4 and Adam's epsilon 1e-6, for the
#: tests that compare two ways of running the same training (one device or two, one
#: process or two, a resume with other kernels): the masks' hard per-pixel selections turn
#: a float rounding that differs between the two ways into a flipped near-tie pixel, which
#: moves the loss by that pixel's whole share (~1e-5); and Adam's update, lr g / (|g| +
#: eps), turns a rounding of 1e-9 in a gradient of 1e-8 into a tenth of lr at epsilon 1e-8
#: (observed), a thousandth at 1e-6. Without them the step is smooth, and a tolerance can
#: be a part of Adam's first step, ~lr. Those tests share its one-device program.
SMOOTH = ["lr=2e-4", "eps=1e-6", "loss.automask=false", "loss.semantic_mask=false"]


def program(config: TrainConfig) -> tuple:
    """What decides a run's compiled training step (``make_train_step``'s key and the
    batch's shapes): runs with equal programs share one compile."""
    cosine = config.steps if config.lr_schedule == "cosine" else None
    return (config.depth, config.pose, config.loss, config.lr, config.b1, config.b2, config.eps, config.lr_schedule, cosine,
            config.batch_size, config.height, config.width, config.runtime.conv_impl, config.runtime.ss_impl)


CONFIG_FILE = '''
from sdjax.config import DataConfig, RuntimeConfig, TrainConfig
from sdjax.models import DepthNetConfig, PoseNetConfig

config = TrainConfig(
    steps=12, batch_size=2, height=48, width=160, lr=1e-3, seed=0, depth=DepthNetConfig(width=0.125),
    pose=PoseNetConfig(width=0.125), data=DataConfig(train_drives=2, frames_per_drive=8, semantic_noise=0.5),
    runtime=RuntimeConfig(checkpoint_every=4, keep_checkpoints=5, log_every=1, image_every=100),
)
'''
