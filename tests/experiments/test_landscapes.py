"""experiments/landscapes.py: the objective's landscape judged drive by drive."""

import json

import pytest

from sdjax.losses.landscape import CLASS_PUSHES
from tests.experiments.scripts import load_script

landscapes = load_script("landscapes")


def test_every_drive_and_probe_is_judged(tmp_path, capsys):
    landscapes.main(["--drives", "2", "--snippets", "1", "--frames", "3", "--no-progress", "--json", str(tmp_path / "l.json")])
    out = json.loads((tmp_path / "l.json").read_text())
    # Every probe but the truth: the 38 of every drive, and the class probes of the drives
    # whose labels have the class (each judged on those drives only).
    classes = {f"{name} x{factor}" for _, name, factor in CLASS_PUSHES}
    assert len(out["per_drive"]) == 2 and len(set(out["counts"]) - classes) == 38
    for n, drives in out["drives_with"].items():
        assert drives == (sum(n in d for d in out["per_drive"]) if n in classes else 2)
        assert all(c <= drives for c in out["counts"][n].values())
    assert {"everything near", "everything far", "identity warp", "tz +small", "depth x0.05", "depth range ^0.7",
            "depth blurred"} <= out["counts"].keys()
    # L_img: no probe at or below the truth on either drive (one snippet each; the total can
    # fall below it at a 5 cm/frame speed error on one snippet: not on any of 24 drives of
    # three snippets, experiments/landscapes.py's default).
    # On one snippet a class pushed back can undercut it by under 0.1 % (here the cars on
    # drive 0, the poles on drive 1); over 24 drives of three snippets the poles never do,
    # distant cars on 3 of 24 procedural drives (docs/losses.md). Not held to it here.
    assert all(c["img"] == 0 for n, c in out["counts"].items() if n not in classes)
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
