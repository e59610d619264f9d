"""The CLI: help text, argument errors, and the geometry demo end to end."""

import json
import subprocess
import sys

import pytest

from sdjax import cli


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    assert "demo" in capsys.readouterr().out


def test_bad_argument_is_named(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["demo", "--height", "three"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--height" in err and "'three'" in err


def test_demo_warps_the_static_scene(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "sdjax", "demo", "--workdir", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "geometry_demo.json").read_text())
    assert (tmp_path / "geometry_demo.png").stat().st_size > 10_000
    for src in ("t-1", "t+1"):
        s = summary[src]
        # Exact depth and pose reconstruct static pixels far better than no warp at all ...
        assert s["l1_warped_static"] < 0.25 * s["l1_unwarped_static"]
        assert s["label_agreement_static"] > 0.9  # the thin poles' edges disagree
        # ... but not the car, which moves on its own.
        assert s["l1_warped_moving_car"] > 2 * s["l1_warped_static"]
