"""The paper's pose setting on KITTI odometry (train on 00-08, test on 09 and 10).

    sdjax train --config kitti_odom --workdir runs/kitti_odom --set data.root=/path/to/kitti_odometry

Same optimisation and losses as ``kitti_eigen``; the odometry layout (docs/kitti.md).
"""

import dataclasses

from sdjax.config import load_config

_eigen = load_config("kitti_eigen")
config = dataclasses.replace(_eigen, data=dataclasses.replace(_eigen.data, split="odom", layout="odometry"))
