"""experiments/motion_stats.py: the motion table of the synthetic world against KITTI's."""

import json

import pytest

from tests.experiments.scripts import load_script

motion_stats = load_script("motion_stats")


def test_the_table_shows_kittis_motion_in_the_kitti_drives(tmp_path, capsys):
    motion_stats.main(["--drives", "30", "--train-frames", "24", "--pose-frames", "60", "--json", str(tmp_path / "m.json")])
    rows = json.loads((tmp_path / "m.json").read_text())
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("|")]
    assert len(lines) == len(rows) + 2 == 11  # the header, its rule, 9 rows
    procedural, kitti = (rows[f"{m}: training drives (30 x 24 frames)"] for m in ("procedural", "kitti"))
    assert abs(procedural["speed_mean"] - 1.0) < 0.02 and procedural["speed_std"] < 0.1  # about 1 m/frame, steady
    assert kitti["speed_std"] > 3 * procedural["speed_std"] and kitti["yaw_rate_p99"] > 1.5 * procedural["yaw_rate_p99"]
    assert rows["KITTI 10 (real, whole)"]["stopped_share"] > 0.02  # sequence 10 stops
    # The main job's six drives span KITTI's turns (stratified), as the whole of 00-08 does.
    six = rows["kitti: the main job's training drives (6 x 24 frames)"]
    assert six["yaw_rate_p99"] > 0.5 * rows["KITTI 00-08 (real, whole)"]["yaw_rate_p99"]


def test_bad_arguments_are_named(capsys):
    with pytest.raises(SystemExit):
        motion_stats.main(["--pose-frames", "2"])
    assert "--pose-frames: expected at least 3, got 2" in capsys.readouterr().err
