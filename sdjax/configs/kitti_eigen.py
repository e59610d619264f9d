"""The paper's depth setting on KITTI raw (Eigen split, Zhou et al.'s training frames).

    sdjax train --config kitti_eigen --workdir runs/kitti_eigen --set data.root=/path/to/kitti_raw

256 x 832, batch 4, 3-frame snippets, Adam (2e-4, 0.9, 0.99), the paper's loss weights
(1, 0.1, 0.1, 0.1, 0.001), 200K iterations (the paper: 10-20 epochs, about 43 hours on a
GTX 1080 Ti). Semantic maps beside the images: see docs/kitti.md.
"""

from sdjax.config import DataConfig, RuntimeConfig, TrainConfig

config = TrainConfig(
    steps=200_000,
    batch_size=4,
    height=256,
    width=832,
    data=DataConfig(source="kitti", split="eigen_zhou"),
    runtime=RuntimeConfig(checkpoint_every=5_000, log_every=100, image_every=5_000),
)
