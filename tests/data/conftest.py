"""A small synthetic export in KITTI's raw and odometry layouts, shared by the data tests."""

import shutil

import numpy as np
import pytest

from sdjax.data.synthetic.export import export

#: Native size of the exported images (the pipeline tests resize to other sizes).
H, W = 64, 208
DRIVES, FRAMES = 3, 7


def read_calib_independently(path) -> dict:
    """A KITTI calibration file read without sdjax: ``key: numbers`` lines as arrays,
    other values (``calib_time: 09-Jan-2012 ...``) as text."""
    out = {}
    for line in path.read_text().splitlines():
        key, _, values = line.partition(":")
        try:
            out[key] = np.array([float(v) for v in values.split()])
        except ValueError:
            out[key] = values.strip()
    return out


@pytest.fixture(scope="session")
def kitti_export(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    summary = export(root, drives=DRIVES, frames=FRAMES, height=H, width=W, seed=5, show_progress=False)
    return root, summary


@pytest.fixture
def kitti_copy(kitti_export, tmp_path):
    """A private copy of the export that a test may damage."""
    root = tmp_path / "kitti"
    shutil.copytree(kitti_export[0], root)
    return root
