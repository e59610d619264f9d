"""The data tests' view of the synthetic KITTI export (``kitti_export``, tests/conftest.py):
its sizes, a copy to damage, and a calibration reader independent of sdjax."""

import shutil

import numpy as np
import pytest

from tests.conftest import KITTI_EXPORT

#: Native size of the exported images of ``kitti_export`` (tests/conftest.py; the pipeline
#: tests resize to other sizes), and its frames per drive.
H, W, FRAMES = KITTI_EXPORT["height"], KITTI_EXPORT["width"], KITTI_EXPORT["frames"]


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


@pytest.fixture
def kitti_copy(kitti_export, tmp_path):
    """A private copy of the export that a test may damage."""
    root = tmp_path / "kitti"
    shutil.copytree(kitti_export[0], root)
    return root
