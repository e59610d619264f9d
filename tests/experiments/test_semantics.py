"""experiments/semantics.py: each row's config, the seed-by-seed order, the table and the
paired differences, on stand-in main jobs (the main job itself is tested in
tests/test_cli.py; three rows of it take half an hour)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.experiments.scripts import load_script


@pytest.fixture(scope="module")
def semantics():
    return load_script("semantics")


def _results(workdir: Path, abs_rel: float, ate_5: float, *, step: int = 7) -> None:
    """What a finished main job leaves that the experiment reads (trained ``step`` steps,
    its pose scored on one drive)."""
    workdir.mkdir(parents=True, exist_ok=True)
    per_class = {c: {"abs_rel": abs_rel * (i + 1)} for i, c in enumerate(("car", "pole", "traffic sign", "road"))}
    depth = {"abs_rel": abs_rel, "a1": 1 - abs_rel, "dynamic": {"abs_rel": 2 * abs_rel}, "per_class": per_class}
    seq = {"ate_5_mean": ate_5, "ate_3_mean": ate_5 / 2, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}
    pose = {"sequences": {"synthetic_1": seq}, "step": step, "drives": 1, **seq}
    (workdir / "metrics.jsonl").write_text(json.dumps({"step": 7, "steps_per_s": 7 / 30}) + "\n")  # 0.5 min
    (workdir / "eval_depth.json").write_text(json.dumps(depth))
    (workdir / "eval_pose.json").write_text(json.dumps(pose))
    (workdir / "baselines.json").write_text(json.dumps({"depth": {"abs_rel": 0.45, "a1": 0.3,
                                                                  "dynamic": {"abs_rel": 0.85}},
                                                        "pose": {"ate_5_mean": 0.021, "ate_3_mean": 0.008}}))


#: Stand-in results: row -> seed -> (abs_rel, ATE 5-frame).
RESULTS = {"all": {0: (0.20, 0.030), 1: (0.18, 0.020)},
           "map-free": {0: (0.22, 0.025), 1: (0.19, 0.024)},
           "RGB-only encoder": {0: (0.19, 0.030), 1: (0.17, 0.010)}}


def test_each_row_is_the_main_job_with_its_change_run_seed_by_seed(semantics, tmp_path, monkeypatch, capsys):
    calls = []

    def fake_main_job(workdir, config, **kwargs):
        row = {"all": "all", "map_free": "map-free", "RGB_only_encoder": "RGB-only encoder"}[Path(workdir).parent.name]
        calls.append((row, config.seed, config.steps, config.data.semantics, config.depth.semantic_encoder))
        _results(Path(workdir), *RESULTS[row][config.seed], step=config.steps)

    monkeypatch.setattr(sys.modules["demo_seeds"].jobs, "run_demo", fake_main_job)
    assert semantics.main(["--workdir", str(tmp_path), "--seeds", "0", "1", "--steps", "7", "--no-progress"]) == 0
    # Every row of seed 0 before seed 1 (an interruption leaves complete pairs); each row
    # changes what it names (map-free has no semantic encoder either: no maps to encode).
    assert calls == [("all", 0, 7, "maps", True), ("map-free", 0, 7, "none", False),
                     ("RGB-only encoder", 0, 7, "maps", False),
                     ("all", 1, 7, "maps", True), ("map-free", 1, 7, "none", False),
                     ("RGB-only encoder", 1, 7, "maps", False)]
    numbers = json.loads((tmp_path / "semantics.json").read_text())
    assert numbers["all"]["abs_rel"] == [0.20, 0.18] and numbers["all"]["seeds"] == [0, 1]
    assert np.isnan(numbers["all"]["vegetation"][0])  # a class the run has no pixels of
    np.testing.assert_allclose(numbers["differences"]["map-free"]["abs_rel"], [0.02, 0.01])
    np.testing.assert_allclose(numbers["differences"]["RGB-only encoder"]["ATE 5-frame (m)"], [0.0, -0.01])
    assert numbers["baseline"]["abs_rel"] == 0.45 and np.isnan(numbers["baseline"]["car"])
    md = (tmp_path / "semantics.md").read_text()
    assert numbers["train_minutes"] == pytest.approx(3.0) and "training: 6 runs, 3 min in all" in md
    assert md.endswith(semantics.render(numbers) + "\n")  # the table is its numbers' rendering
    assert f"| all | 2 | 0.1900 ± {np.std([0.20, 0.18], ddof=1):.4f} |" in md
    assert "| constant depth / Mean Odom. | — | 0.4500 | 0.3000 | 0.8500 | — |" in md
    # abs_rel: map-free worse on both seeds; the RGB-only encoder better on both; its
    # 5-frame ATE equal on seed 0 (not better) and better on seed 1.
    assert "| map-free | +0.0150 (+0.0200, +0.0100; 0/2 better) |" in md
    rgb = next(line for line in md.splitlines() if line.startswith("| RGB-only encoder | -0.0100"))
    assert "-0.0050 (+0.0000, -0.0100; 1/2 better)" in rgb
    assert md in capsys.readouterr().out

    # A second invocation reads the finished runs and trains nothing.
    calls.clear()
    assert semantics.main(["--workdir", str(tmp_path), "--seeds", "0", "1", "--steps", "7", "--no-progress"]) == 0
    assert calls == []


@pytest.mark.parametrize("argv, needle", [(["--seeds", "1", "1"], "--seeds: expected distinct integers >= 0"),
                                          (["--steps", "0"], "--steps: expected an integer >= 1, got 0"),
                                          (["--rows", "semantics-only"], "--rows: invalid choice: 'semantics-only'")])
def test_bad_arguments_are_refused_before_any_run(semantics, tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as e:
        semantics.main(["--workdir", str(tmp_path / "w"), *argv])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
