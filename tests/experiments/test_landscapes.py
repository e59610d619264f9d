"""experiments/landscapes.py: the objective's landscape judged drive by drive."""

import json

import pytest

from tests.experiments.scripts import load_script

landscapes = load_script("landscapes")


def test_every_drive_and_probe_is_judged(tmp_path, capsys):
    landscapes.main(["--drives", "2", "--snippets", "1", "--frames", "3", "--no-progress", "--json", str(tmp_path / "l.json")])
    out = json.loads((tmp_path / "l.json").read_text())
    assert len(out["per_drive"]) == 2 and len(out["counts"]) == 38  # every probe but the truth
    assert {"everything near", "everything far", "identity warp", "tz +small", "depth x0.05", "depth range ^0.7",
            "depth blurred"} <= out["counts"].keys()
    # L_img: no probe at or below the truth on either drive (one snippet each; the total can
    # fall below it at a 5 cm/frame speed error on one snippet: not on any of 24 drives of
    # three snippets, experiments/landscapes.py's default).
    assert all(c["img"] == 0 for c in out["counts"].values())
    assert sum(sum(c.values()) for c in out["counts"].values()) == len(out["cases"])
    assert "| everything near | 0/2 |" in capsys.readouterr().out


def test_bad_arguments_are_named(capsys):
    with pytest.raises(SystemExit):
        landscapes.main(["--frames", "2"])
    assert "--frames at least 3" in capsys.readouterr().err
    for bad, message in ((["--set", "scales=0"], "argument --set: ObjectiveConfig.scales: must be a whole number"),
                         (["--set", "nope=1"], "argument --set: config override nope: unknown key 'nope'")):
        with pytest.raises(SystemExit) as e:
            landscapes.main(["--drives", "1", *bad])
        assert e.value.code == 2 and message in capsys.readouterr().err
