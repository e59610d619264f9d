"""Images and label maps: bad files give errors naming them; the labelId converter."""


import cv2
import numpy as np
import pytest

from sdjax import semantics as sem
from sdjax.data.kitti import DataError
from sdjax.data.io import read_image, read_labels


def test_missing_and_corrupt_image(tmp_path):
    with pytest.raises(DataError, match=r"0000000003.png: image not found"):
        read_image(tmp_path / "0000000003.png")
    bad = tmp_path / "0000000004.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(DataError, match=r"0000000004.png: not a readable image \(48 bytes; corrupt or truncated\?\)"):
        read_image(bad)


def test_truncated_png(tmp_path):
    path = tmp_path / "t.png"
    cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 255, (40, 60, 3), dtype=np.uint8))
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DataError, match=r"t.png: not a readable image"):
        read_image(path)


def test_labels_wrong_size_and_values(tmp_path):
    path = tmp_path / "s.png"
    cv2.imwrite(str(path), np.full((4, 6), 13, np.uint8))
    assert read_labels(path, (4, 6)).dtype == np.int32
    with pytest.raises(DataError, match=r"s.png: label map is 4 x 6, its image is 5 x 6"):
        read_labels(path, (5, 6))
    labels = np.zeros((4, 6), np.uint8)
    labels[0, :3] = (19, 26, 255)
    cv2.imwrite(str(path), labels)
    with pytest.raises(DataError, match=r"s.png: labels must be Cityscapes trainIds 0..18 or 255, found 19, 26"):
        read_labels(path)
    cv2.imwrite(str(path), np.zeros((4, 6, 3), np.uint8))
    with pytest.raises(DataError, match=r"single-channel"):
        read_labels(path)
    with pytest.raises(DataError, match=r"missing.png: semantic label map not found"):
        read_labels(tmp_path / "missing.png")


def test_labelid_table():
    ids = np.array([7, 8, 11, 21, 23, 24, 26, 33, 0, 9, 255])
    np.testing.assert_array_equal(
        sem.labelids_to_trainids(ids),
        [sem.ROAD, sem.SIDEWALK, sem.BUILDING, sem.VEGETATION, sem.SKY, sem.PERSON, sem.CAR, 18, 255, 255, 255])
    # The 19 trainIds each come from exactly one labelId.
    train = [t for t in sem.LABELID_TO_TRAINID if t != sem.IGNORE]
    assert sorted(train) == list(range(sem.NUM_CLASSES))
    with pytest.raises(ValueError, match=r"not Cityscapes labelIds \(0..33\): found 34, 40"):
        sem.labelids_to_trainids(np.array([3, 34, 40]))


def test_convert_labels_cli(tmp_path, sdjax_cli):
    src = tmp_path / "in" / "drive" / "data"
    src.mkdir(parents=True)
    cv2.imwrite(str(src / "0000000000.png"), np.array([[7, 26], [23, 4]], np.uint8))
    code, _, err = sdjax_cli("kitti", "convert-labels", "--input", tmp_path / "in", "--out", tmp_path / "out", "--no-progress")
    assert code == 0, err
    out = read_labels(tmp_path / "out" / "drive" / "data" / "0000000000.png")
    np.testing.assert_array_equal(out, [[sem.ROAD, sem.CAR], [sem.SKY, 255]])
    cv2.imwrite(str(src / "0000000001.png"), np.array([[50]], np.uint8))
    code, _, err = sdjax_cli("kitti", "convert-labels", "--input", tmp_path / "in", "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and "0000000001.png: not Cityscapes labelIds (0..33): found 50" in err
