"""experiments/demo_seeds.py: the per-seed table of the main job, its statistics and its
baseline counts, on finished runs (no training here: the main job itself is tested in
tests/test_cli.py)."""

import json
from pathlib import Path

import numpy as np
import pytest

from tests.experiments.scripts import load_script



@pytest.fixture(scope="module")
def demo_seeds():
    return load_script("demo_seeds")


def _finished_run(folder: Path, abs_rel: float, ate_5: float, *, step: int = 1200, drives: int = 1) -> None:
    folder.mkdir(parents=True)
    depth = {"abs_rel": abs_rel, "a1": 1 - abs_rel, "dynamic": {"abs_rel": 2 * abs_rel}}
    seq = {"ate_5_mean": ate_5, "ate_3_mean": ate_5 / 2, "ate_rmse": 10 * ate_5, "t_err": 100 * ate_5,
           "r_err": 50 * ate_5}
    (folder / "eval_depth.json").write_text(json.dumps(depth))
    (folder / "eval_pose.json").write_text(json.dumps({"sequences": {"synthetic_1": seq}, "step": step,
                                                       "drives": drives, **seq}))


def test_reuses_finished_runs_and_counts_the_seeds_that_beat_each_baseline(demo_seeds, tmp_path):
    for seed, (abs_rel, ate_5) in {0: (0.2, 0.02), 3: (0.3, 0.04)}.items():
        _finished_run(tmp_path / f"seed{seed}", abs_rel, ate_5)
    # Finished: read, not trained (training a 1200-step model here would take minutes).
    rows = {s: demo_seeds.run_seed(tmp_path, s, steps=None, show_progress=False) for s in (0, 3)}
    assert rows[3]["pose"]["ate_5_mean"] == 0.04
    base = {"depth": {"abs_rel": 0.25, "a1": 0.5, "dynamic": {"abs_rel": 0.45}},
            "pose": {"ate_5_mean": 0.03, "ate_3_mean": 0.001, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}}
    md, numbers = demo_seeds.table(rows, base)
    assert numbers["values"]["abs_rel"] == [0.2, 0.3]
    mean, std = np.mean([0.02, 0.04]), np.std([0.02, 0.04], ddof=1)
    assert f"| mean ± std | 0.25 ± {np.std([0.2, 0.3], ddof=1):.2g} |" in md
    assert f"{mean:.4g} ± {std:.2g}" in md
    # abs_rel: 0.2 beats 0.25, 0.3 does not; a1 (higher is better): 0.8 and 0.7 beat 0.5;
    # moving objects 0.4 < 0.45 < 0.6; the 5-frame ATE 0.02 < 0.03 < 0.04; the rest never.
    assert numbers["beats"] == {"abs_rel": 1, "a1": 2, "abs_rel, moving objects": 1, "ATE 5-frame (m)": 1,
                                "ATE 3-frame (m)": 0, "trajectory ATE (m)": 2, "t_err (%)": 0,
                                "r_err (deg/100 m)": 0}
    assert md.splitlines()[-1] == "| seeds better than the baseline | 1/2 | 2/2 | 1/2 | 1/2 | 0/2 | 2/2 | 0/2 | 0/2 |"


@pytest.mark.parametrize("argv, needle", [(["--seeds", "1", "1"], "--seeds: expected distinct integers >= 0"),
                                          (["--seeds", "-1"], "--seeds: expected distinct integers >= 0"),
                                          (["--steps", "0"], "--steps: expected an integer >= 1, got 0"),
                                          (["--pose-drives", "0"], "--pose-drives: expected an integer >= 1, got 0"),
                                          (["--set", "data.motoin=kitti"], "--set: config override data.motoin: "
                                                                           "unknown key 'motoin'")])
def test_bad_arguments_are_refused_before_any_run(demo_seeds, tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as e:
        demo_seeds.main(["--workdir", str(tmp_path / "w"), *argv])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_a_damaged_results_file_reruns_that_seed_only(demo_seeds, tmp_path, monkeypatch):
    _finished_run(tmp_path / "seed0", 0.2, 0.02)
    _finished_run(tmp_path / "seed1", 0.3, 0.03)
    (tmp_path / "seed1" / "eval_pose.json").write_text('{"sequences": {')  # cut off mid-write
    calls = []

    def fake_main_job(workdir, config, **kwargs):  # what the real job leaves: fresh results files
        calls.append((Path(workdir).name, config.seed))
        seq = {"ate_5_mean": 0.05, "ate_3_mean": 0.02, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}
        (Path(workdir) / "eval_pose.json").write_text(json.dumps({"sequences": {"synthetic_1": seq}, "step": config.steps,
                                                                  "drives": kwargs["pose_drives"], **seq}))

    monkeypatch.setattr(demo_seeds.jobs, "run_demo", fake_main_job)
    rows = {s: demo_seeds.run_seed(tmp_path, s, steps=None, show_progress=False) for s in (0, 1)}
    assert calls == [("seed1", 1)]
    assert rows[1]["pose"]["ate_5_mean"] == 0.05 and rows[0]["pose"]["ate_5_mean"] == 0.02


def test_results_of_another_step_or_drive_count_are_not_reused(demo_seeds, tmp_path, monkeypatch):
    # A folder copied to train on (--steps 3600) or scored anew (--pose-drives 10) has the
    # old run's results in it: reading them would put a 1200-step, 1-drive row in the table.
    _finished_run(tmp_path / "seed0", 0.2, 0.02)
    calls = []

    def fake_main_job(workdir, config, **kwargs):
        calls.append((config.steps, kwargs["pose_drives"]))
        n = kwargs["pose_drives"]
        seq = {"ate_5_mean": 0.01 * n, "ate_3_mean": 0.01, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}
        pose = {"sequences": {f"synthetic_{k + 1}": seq for k in range(n)}, "step": config.steps, "drives": n, **seq}
        (Path(workdir) / "eval_pose.json").write_text(json.dumps(pose))

    monkeypatch.setattr(demo_seeds.jobs, "run_demo", fake_main_job)
    assert demo_seeds.run_seed(tmp_path, 0, steps=None, show_progress=False)["pose"]["ate_5_mean"] == 0.02
    assert calls == []  # the config's 1200 steps and one drive: reused
    demo_seeds.run_seed(tmp_path, 0, steps=3600, show_progress=False)
    assert calls == [(3600, 1)]
    row = demo_seeds.run_seed(tmp_path, 0, steps=3600, show_progress=False, pose_drives=10)
    assert calls == [(3600, 1), (3600, 10)] and row["pose"]["ate_5_mean"] == 0.1


def test_results_read_with_other_pairs_are_scored_again(demo_seeds, tmp_path, monkeypatch):
    # A results file without "pairs" was read the default way ("first"): reused for it, and
    # scored again for --pose-pairs mean, which is then recorded and reused.
    _finished_run(tmp_path / "seed0", 0.2, 0.02)
    calls = []

    def fake_main_job(workdir, config, **kwargs):
        calls.append(kwargs["pose_pairs"])
        seq = {"ate_5_mean": 0.015, "ate_3_mean": 0.01, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}
        (Path(workdir) / "eval_pose.json").write_text(json.dumps(
            {"sequences": {"synthetic_1": seq}, "step": config.steps, "drives": 1, "pairs": kwargs["pose_pairs"], **seq}))

    monkeypatch.setattr(demo_seeds.jobs, "run_demo", fake_main_job)
    assert demo_seeds.run_seed(tmp_path, 0, steps=None, show_progress=False)["pose"]["ate_5_mean"] == 0.02
    assert calls == []
    row = demo_seeds.run_seed(tmp_path, 0, steps=None, show_progress=False, pose_pairs="mean")
    assert calls == ["mean"] and row["pose"]["ate_5_mean"] == 0.015
    demo_seeds.run_seed(tmp_path, 0, steps=None, show_progress=False, pose_pairs="mean")
    assert calls == ["mean"]


def test_several_pose_drives_give_their_mean_and_an_undefined_metric_stays_nan(demo_seeds, tmp_path):
    _finished_run(tmp_path / "seed0", 0.2, 0.02)
    pose = json.loads((tmp_path / "seed0" / "eval_pose.json").read_text())
    first = pose["sequences"]["synthetic_1"]
    second = dict(first, ate_5_mean=0.04, t_err=None)  # eval_pose writes nan as JSON's null
    pose = {"sequences": {"synthetic_1": first, "synthetic_2": second}, "step": 1200, "drives": 2, **first,
            "ate_5_mean": 0.03, "t_err": None}
    (tmp_path / "seed0" / "eval_pose.json").write_text(json.dumps(pose))
    row = demo_seeds.run_seed(tmp_path, 0, steps=None, show_progress=False, pose_drives=2)
    assert row["pose"]["ate_5_mean"] == 0.03  # the top level: the mean over the drives, not the first drive
    base = {"depth": {"abs_rel": 0.25, "a1": 0.5, "dynamic": {"abs_rel": 0.45}},
            "pose": {"ate_5_mean": 0.05, "ate_3_mean": 0.001, "ate_rmse": 1.0, "t_err": None, "r_err": 1.0}}
    md, numbers = demo_seeds.table({0: row}, base)
    assert np.isnan(numbers["values"]["t_err (%)"][0]) and numbers["beats"]["t_err (%)"] == 0
    assert numbers["beats"]["ATE 5-frame (m)"] == 1
    # ... and the table says n/a for it, its mean and its seed count (no "0/1" for a
    # metric no seed has), while the defined columns keep their numbers.
    cells = {line.split(" | ")[0].lstrip("| "): line.strip("| ").split(" | ") for line in md.splitlines()}
    column = list(numbers["values"]).index("t_err (%)") + 1
    assert all(cells[label][column] == "n/a" for label in ("0", "mean ± std", "seeds better than the baseline"))
    assert cells["seeds better than the baseline"][column - 1] == "1/1" and "nan" not in md


def test_the_papers_mean_odom_gets_its_own_rows_where_the_baselines_have_it(demo_seeds, tmp_path):
    for seed, (abs_rel, ate_5) in {0: (0.2, 0.02), 1: (0.3, 0.04)}.items():
        _finished_run(tmp_path / f"seed{seed}", abs_rel, ate_5)
    rows = {s: demo_seeds.run_seed(tmp_path, s, steps=None, show_progress=False) for s in (0, 1)}
    pose = {"ate_5_mean": 0.03, "ate_3_mean": 0.001, "ate_rmse": 1.0, "t_err": 1.0, "r_err": 1.0}
    base = {"depth": {"abs_rel": 0.25, "a1": 0.5, "dynamic": {"abs_rel": 0.45}}, "pose": pose}
    md_without, _ = demo_seeds.table(rows, base)
    md, numbers = demo_seeds.table(rows, base | {"pose_paper": dict(pose, ate_5_mean=0.05)})
    assert md.startswith(md_without + "\n")  # the same table, two rows more
    label, *cells = md.splitlines()[-2].strip("| ").split(" | ")
    assert label == "Mean Odom. as the paper's (the training drives' mean)"
    assert cells[:3] == ["—"] * 3 and cells[3] == "0.05"  # no depth; its 5-frame ATE
    counts = md.splitlines()[-1].strip("| ").split(" | ")
    assert counts[0] == "seeds better than it" and counts[1:4] == ["—"] * 3 and counts[4] == "2/2"
    assert numbers["beats_paper"]["ATE 5-frame (m)"] == 2 and numbers["beats"]["ATE 5-frame (m)"] == 1
