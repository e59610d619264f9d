"""experiments/real_clips.py: the order of its runs, its table (statistics, baseline counts,
which cells are test-time adaptation and which cross-clip), its clock and its argument
errors, on finished results (the training itself is ``sdjax.train``'s, tested there)."""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from tests.experiments.scripts import load_script


@pytest.fixture(scope="module")
def rc():
    return load_script("real_clips")


class _Clip:
    def __init__(self, poses):
        self.poses = poses

    def has_poses(self):
        return self.poses


CLIPS = {"a": _Clip(False), "b": _Clip(True)}


def test_runs_seed_by_seed_fits_then_sim_then_fine_tunes(rc):
    names = [n for n, *_ in rc.run_names(["a", "b"], [0, 1], ["scratch", "sim", "fromsim"])]
    assert names == ["fit_a_scratch_s0", "fit_b_scratch_s0", "sim_s0", "fit_a_fromsim_s0", "fit_b_fromsim_s0",
                     "fit_a_scratch_s1", "fit_b_scratch_s1", "sim_s1", "fit_a_fromsim_s1", "fit_b_fromsim_s1"]
    # A fine-tune needs its sim-to-real run, so asking for it alone trains that too.
    assert [n for n, *_ in rc.run_names(["a"], [0], ["fromsim"])] == ["sim_s0", "fit_a_fromsim_s0"]
    assert [n for n, *_ in rc.run_names(["a"], [0], ["finetune", "scratch"])] == [
        "fit_a_scratch_s0", "sim_s0", "fit_a_finetune_s0"]


def test_the_fine_tuned_fits_start_from_sim_to_real_at_their_own_learning_rate(rc, tmp_path):
    class Args:
        height, width, fit_steps, sim_steps, finetune_lr, set = 32, 104, 200, 200, 3e-5, []
        clips = {"a": type("C", (), {"layout": "odometry", "root": tmp_path,
                                     "write_split": lambda self, path: path})()}
    fine = rc.config_for("finetune", "a", 0, Args, tmp_path)
    fit = rc.config_for("fromsim", "a", 0, Args, tmp_path)
    assert fine.lr == 3e-5 and fit.lr == 1e-3
    assert dataclasses.replace(fine, lr=fit.lr) == fit  # nothing else differs
    assert "finetune" in rc.FROM_SIM and "fromsim" in rc.FROM_SIM and "scratch" not in rc.FROM_SIM


def test_train_minutes_add_up_the_logged_intervals(rc, tmp_path):
    log = tmp_path / "metrics.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in
                           ({"step": 10, "steps_per_s": 0.5}, {"step": 20, "steps_per_s": 2.0},
                            {"step": 25, "steps_per_s": 1.0})))
    assert rc.train_minutes(log) == pytest.approx({10: 20 / 60, 20: 25 / 60, 25: 30 / 60})


def _result(a, b, ate):
    final = {"a": {"abs_rel": a, "a1": 1 - a}, "b": {"abs_rel": b, "a1": 1 - b},
             "b_pose": {"ate_5_mean": ate, "ate_3_mean": ate / 2}}
    return {"final": final, "train_minutes": 5.0}


def test_table_statistics_counts_and_protocol_tags(rc):
    baselines = {"a": {"abs_rel": 0.4, "a1": 0.5}, "b": {"abs_rel": 0.5, "a1": 0.4},
                 "b_pose": {"ate_5_mean": 0.02, "ate_3_mean": 0.01}}
    results = {"fit_a_scratch_s0": _result(0.1, 0.45, 0.03), "fit_a_scratch_s1": _result(0.2, 0.55, 0.01),
               "sim_s0": _result(0.5, 0.6, 0.05)}
    priors = {"own": {"a": {"abs_rel": 0.3, "a1": 0.6}, "b": {"abs_rel": 0.25, "a1": 0.7}},
              "other": {"a": {"abs_rel": 0.35, "a1": 0.55}}}
    text, rows = rc.table(results, baselines, CLIPS, [0, 1], row_priors=priors)
    lines = text.splitlines()
    assert lines[2].startswith("| constant depth / Mean Odom. (baselines) | - | 0.400 | 0.500 |")
    assert lines[3] == "| row prior, the clip's own LiDAR (an oracle) | - | 0.300 | 0.250 | 0.600 | 0.700 | - | - |"
    assert lines[4] == "| row prior, the other clip's LiDAR | - | 0.350 | - | 0.550 | - | - | - |"
    fit = next(line for line in lines if line.startswith("| fit to a, from scratch"))
    # Mean ± sample std over the two seeds, and the seeds better than the baseline.
    assert "| 0.150 ± 0.071, 2/2 (TTA) |" in fit and "| 0.500 ± 0.071, 1/2 (cross) |" in fit
    assert "| 0.850 ± 0.071, 2/2 (TTA) |" in fit  # a1 of clip a: higher is better
    assert "| 0.020 ± 0.014, 1/2 (cross) |" in fit  # clip b's poses, fitted on a
    assert rows["scratch_a"]["a/abs_rel"]["values"] == [0.1, 0.2] and rows["scratch_a"]["train_minutes_mean"] == 5
    sim = next(line for line in lines if line.startswith("| sim-to-real"))
    assert "| 1 |" in sim and "TTA" not in sim and "cross" not in sim
    assert not any(line.startswith("| fit to b") for line in lines)  # no finished run: no row


def test_the_fine_tuned_rows_are_labelled_with_their_learning_rate(rc):
    baselines = {"a": {"abs_rel": 0.4, "a1": 0.5}, "b": {"abs_rel": 0.5, "a1": 0.4},
                 "b_pose": {"ate_5_mean": 0.02, "ate_3_mean": 0.01}}
    results = {"fit_b_finetune_s0": _result(0.3, 0.1, 0.01), "fit_b_fromsim_s0": _result(0.35, 0.09, 0.01)}
    text, rows = rc.table(results, baselines, CLIPS, [0], finetune_lr=1e-4)
    fine = next(line for line in text.splitlines() if line.startswith("| fit to b, fine-tuned from sim-to-real (lr 0.0001) |"))
    assert "| 0.300 ± 0.000, 1/1 (cross) |" in fine and "| 0.100 ± 0.000, 1/1 (TTA) |" in fine
    assert set(rows) == {"finetune_b", "fromsim_b"}


@pytest.mark.parametrize("args, message", [
    (["--fit-steps", "10"], "--fit-steps: expected at least 100"),
    (["--seeds", "1", "1"], "--seeds: expected distinct seeds"),
    (["--data", "/nowhere"], "--data: /nowhere: no such folder"),
    (["--finetune-lr", "0"], "--finetune-lr: expected a learning rate in (0, 1), got 0.0"),
])
def test_bad_arguments_are_refused_before_anything_runs(rc, tmp_path, args, message, capsys):
    with pytest.raises(SystemExit) as e:  # the script's main, in this process
        rc.main(["--workdir", str(tmp_path / "w"), *args])
    assert e.value.code == 2 and message in capsys.readouterr().err and not (tmp_path / "w").exists()


def test_publish_copies_the_table_numbers_and_the_first_seeds_figures_downscaled(rc, tmp_path):
    work = tmp_path / "work"
    (work / "figures").mkdir(parents=True)
    for name in ("real_clips.md", "real_clips.json"):
        (work / name).write_text(name)
    wide = np.zeros((300, 3000, 3), np.uint8)
    wide[:, 1500:] = 200  # a left half dark, a right half bright: survives the downscale
    for fig in ("constant_a", "sim_s0_a", "fit_a_scratch_s0_trajectory", "sim_s1_a", "fit_a_scratch_s10_a"):
        cv2.imwrite(str(work / "figures" / f"{fig}.png"), wide)
    cv2.imwrite(str(work / "figures" / "learning_curve.png"), wide[:100, :500])
    rc.publish(tmp_path / "docs", work, 0)
    docs = tmp_path / "docs"
    assert sorted(p.name for p in docs.iterdir()) == [
        "constant_a.png", "fit_a_scratch_s0_trajectory.png", "learning_curve.png", "real_clips.json",
        "real_clips.md", "sim_s0_a.png"]
    strip = cv2.imread(str(docs / "sim_s0_a.png"))
    assert strip.shape == (100, rc.PUBLISH_WIDTH, 3) and rc.PUBLISH_WIDTH == 1000
    assert strip[:, :490].max() == 0 and strip[:, 510:].min() == 200
    assert cv2.imread(str(docs / "learning_curve.png")).shape == (100, 500, 3)  # narrow: as it was


def test_publish_names_a_figure_it_cannot_read(rc, tmp_path):
    work = tmp_path / "work"
    (work / "figures").mkdir(parents=True)
    for name in ("real_clips.md", "real_clips.json"):
        (work / name).write_text(name)
    (work / "figures" / "constant_a.png").write_bytes(b"not a png")
    with pytest.raises(OSError, match="constant_a.png: not a readable PNG"):
        rc.publish(tmp_path / "docs", work, 0)


def test_set_reaches_every_run_and_is_checked(rc, tmp_path, capsys):
    class Args:
        height, width, fit_steps, sim_steps, finetune_lr = 32, 104, 200, 200, 1e-4
        set = ["loss.scales=1"]
        clips = {"a": type("C", (), {"layout": "odometry", "root": tmp_path,
                                     "write_split": lambda self, path: path})()}
    for kind in ("sim", "scratch", "fromsim", "finetune"):
        assert rc.config_for(kind, "a", 0, Args, tmp_path).loss.scales == 1, kind
    with pytest.raises(SystemExit) as e:
        rc.main(["--workdir", str(tmp_path / "w"), "--data", str(tmp_path), "--set", "loss.nope=1"])
    assert e.value.code == 2 and "argument --set: config override loss.nope" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_a_finished_run_of_another_setting_is_refused_not_reused(rc, tmp_path, capsys):
    class Args:
        height, width, fit_steps, sim_steps, finetune_lr, set = 64, 208, 600, 1200, 1e-4, []
    made = {"step": 600, "final": {}, "setting": rc.setting("scratch", Args)}
    assert rc.stale(made, "scratch", Args) is None
    assert rc.stale({"step": 600}, "scratch", Args) is None  # written before settings were kept: by its step
    assert rc.stale({"step": 300}, "scratch", Args) == {"steps": 300}
    Args.set = ["loss.scales=1"]
    assert rc.stale(made, "scratch", Args) == {"set": []}
    results = tmp_path / "w" / "results"
    results.mkdir(parents=True)
    (results / "fit_drive_0009_scratch_s0.json").write_text(json.dumps(made))
    with pytest.raises(SystemExit) as e:
        rc.main(["--workdir", str(tmp_path / "w"), "--data", str(tmp_path), "--seeds", "0", "--only", "scratch",
                 "--set", "loss.scales=1"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "fit_drive_0009_scratch_s0.json is a run of another setting" in err, err
    assert "give another --workdir" in err and sorted(p.name for p in (tmp_path / "w").iterdir()) == ["results"]
