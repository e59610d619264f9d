"""The CLI: help text, argument errors, the geometry demo and the main job end to end."""

import json
import subprocess
import sys

import pytest

from sdjax import cli
from sdjax.config import load_config
from sdjax.jobs.demo import PAPER_MEAN_ODOM
from tests.train.tiny import TINY, program


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    assert "demo" in capsys.readouterr().out


def test_bad_argument_is_named(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["geometry-demo", "--height", "three"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--height" in err and "'three'" in err


def test_demo_warps_the_static_scene(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "sdjax", "geometry-demo", "--workdir", str(tmp_path)],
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


#: The main job shrunk to TINY's program (tests/train/tiny.py: synthetic_small's lr at
#: TINY's size and batch), which the suite compiles once.
MAIN_JOB_SETS = ["steps=3", "batch_size=2", "height=48", "width=160", "depth.width=0.125", "pose.width=0.125",
                 "data.train_drives=1", "data.frames_per_drive=5", "runtime.log_every=1", "runtime.checkpoint_every=3"]


def test_main_job_writes_the_report(tmp_path):
    """``sdjax demo`` end to end, shrunk: a few steps of a tiny model, small evaluations."""
    sets = MAIN_JOB_SETS
    assert program(load_config("synthetic_small", sets)) == program(TINY)
    out = subprocess.run(
        [sys.executable, "-m", "sdjax", "demo", "--workdir", str(tmp_path), "--depth-drives", "1", "--depth-frames", "3",
         "--pose-frames", "8", "--no-progress", *[a for s in sets for a in ("--set", s)]],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = tmp_path / "report.md"
    assert f"report: {report}" in out.stdout
    text = report.read_text()
    for needle in ("## Depth", "| sdjax |", "| constant depth (baseline) |", "than the constant baseline",
                   "## Pose", "| Mean Odom. (baseline) |", "Trained to step 3"):
        assert needle in text, needle
    for figure in ("depth.png", "loss.png", "synthetic_1_trajectory.png"):
        assert (tmp_path / "figures" / figure).stat().st_size > 5_000
        assert f"figures/{figure}" in text
    depth = json.loads((tmp_path / "eval_depth.json").read_text())
    assert f"{depth['abs_rel']:.3f}" in text  # the table shows the measured numbers
    base = json.loads((tmp_path / "baselines.json").read_text())  # and the baselines' numbers are kept too
    assert f"| constant depth (baseline) | {base['depth']['abs_rel']:.3f} |" in text
    assert f"| Mean Odom. (baseline) | {base['pose']['ate_5_mean']:.4f}" in text
    assert f"| {PAPER_MEAN_ODOM} | {base['pose_paper']['ate_5_mean']:.4f}" in text
