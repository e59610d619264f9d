"""Split files: the real ones shipped with the package, the line format, the snippet index."""

import pytest

from sdjax.data.kitti import DataError, available_splits, read_split, read_static_frames, snippet_index
from sdjax.data.kitti.splits import parse_split_line
from sdjax.data.synthetic.world import load_kitti_poses


def test_real_splits_parse():
    assert available_splits() == {
        "eigen": ["test"], "eigen_benchmark": ["test"], "eigen_zhou": ["train", "val"],
        "odom": ["test_09", "test_10", "train", "val"],
    }
    eigen = read_split("eigen", "test")
    assert len(eigen) == 697
    assert eigen[0].folder == "2011_09_26/2011_09_26_drive_0002_sync" and eigen[0].frame == 69 and eigen[0].side == "l"
    assert len(read_split("eigen_benchmark", "test")) == 652
    zhou = read_split("eigen_zhou")
    assert len(zhou) == 39810 and {l.side for l in zhou} == {"l", "r"}
    # Zhou et al.'s training frames come from drives none of which is an Eigen test scene.
    test_drives = {l.folder for l in eigen}
    assert not test_drives & {l.folder for l in zhou}


@pytest.mark.parametrize("seq", [9, 10])
def test_odometry_test_lists_cover_the_sequences(seq):
    lines = read_split("odom", f"test_{seq:02d}")
    assert {l.folder for l in lines} == {str(seq)}
    frames = [l.frame for l in lines]
    # Every frame of the sequence but the last, in order (a pose between frames i, i+1).
    assert frames == list(range(len(load_kitti_poses(f"{seq:02d}")) - 1))


def test_static_frames():
    static = read_static_frames()
    assert len(static) == 8044
    assert ("2011_09_26/2011_09_26_drive_0009_sync", 386) in static
    zhou = {(l.folder, l.frame) for l in read_split("eigen_zhou")}
    assert not static & zhou  # Zhou et al. already removed them


def test_line_format():
    assert parse_split_line("9 12") == parse_split_line("9 12 l")
    assert parse_split_line("a/b 0000000069 r").frame == 69


@pytest.mark.parametrize("text", ["2011_09_26/x", "x 1 l extra", "x one l", "x 1 left", "x -1 l"])
def test_malformed_line_names_file_and_line(tmp_path, text):
    path = tmp_path / "train_files.txt"
    path.write_text(f"a/b 1 l\n\n{text}\n")
    with pytest.raises(DataError, match=r"train_files.txt:3: .*") as e:
        read_split(path)
    assert e.value.line == 3 and e.value.path == str(path)


def test_split_resolution_errors(tmp_path):
    with pytest.raises(ValueError, match=r"'nope'.*eigen_zhou \(train/val\)"):
        read_split("nope")
    with pytest.raises(ValueError, match=r"split 'eigen' has no part 'train'; it has test"):
        read_split("eigen", "train")
    with pytest.raises(DataError, match=r"split folder has no val part"):
        read_split(tmp_path, "val")


def test_snippet_index_drops_lines_without_neighbours():
    lines = [parse_split_line(t) for t in ("d 0", "d 1", "d 4", "d 5", "d 9", "e 3")]
    have = {"d": {0, 1, 2, 4, 5, 6}, "e": {2, 3, 4}}
    kept, dropped = snippet_index(lines, lambda folder, side: have[folder], exclude={("e", 3)})
    # d 9 itself is missing: kept, so that loading it raises instead of dropping it silently.
    assert [(l.folder, l.frame) for l in kept] == [("d", 1), ("d", 5), ("d", 9)]
    assert [(l.folder, l.frame) for l in dropped] == [("d", 0), ("d", 4), ("e", 3)]
