"""experiments/landscapes.py: the objective's landscape judged drive by drive."""

import json
from pathlib import Path

import numpy as np
import pytest

from sdjax.losses.landscape import CLASS_PUSHES
from tests.experiments.scripts import load_script

landscapes = load_script("landscapes")
#: A small trained run (tests/train/fixtures): a network whose depth the pull is taken at.
OLD_RUN = Path(__file__).parents[1] / "train" / "fixtures" / "old_run"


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


def test_pull_reports_every_term_on_the_drives_with_each_class(tmp_path, capsys):
    landscapes.main(["--drives", "2", "--snippets", "1", "--frames", "3", "--no-progress", "--pull",
                     "--checkpoint", str(OLD_RUN), "--json", str(tmp_path / "l.json")])
    out = json.loads((tmp_path / "l.json").read_text())
    pull = out["pull"]
    assert len(pull) == 2 and any("poles" in d for d in pull)
    for d in pull:
        for name, factors in d.items():
            push = dict((n, f) for _, n, f in CLASS_PUSHES)[name]
            assert list(factors) == [str(f) for f in landscapes.pull_factors(push)]
            assert all(set(terms) == {"img", "ss", "3d", "smooth"} for terms in factors.values())
    assert all(np.isfinite(v) for d in pull for f in d.values() for t in f.values() for v in t.values())
    # At a network's own depth: factor 1 only, with the class's median depth ratio to the truth.
    at = out["pull_at"][str(OLD_RUN)]
    assert len(at) == 2 and [d.keys() for d in at] == [d.keys() for d in pull]
    assert all(set(c) == {"1.0", "ratio"} and c["ratio"] > 0 for d in at for c in d.values())
    printed = capsys.readouterr().out
    assert "| poles x2.3 |" in printed and "| poles x1.0 |" in printed and f"| poles at {OLD_RUN} (x" in printed


def test_bad_arguments_are_named(capsys):
    with pytest.raises(SystemExit):
        landscapes.main(["--frames", "2"])
    assert "--frames at least 3" in capsys.readouterr().err
    for bad, message in ((["--set", "scales=0"], "argument --set: ObjectiveConfig.scales: must be a whole number"),
                         (["--set", "nope=1"], "argument --set: config override nope: unknown key 'nope'"),
                         (["--checkpoint", str(OLD_RUN)], "argument --checkpoint: needs --pull"),
                         (["--pull", "--checkpoint", "no/such/run"], "argument --checkpoint: checkpoint=no/such/run: "
                                                                     "no such directory")):
        with pytest.raises(SystemExit) as e:
            landscapes.main(["--drives", "1", *bad])
        assert e.value.code == 2 and message in capsys.readouterr().err
