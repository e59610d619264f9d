"""The README's Python example runs as written, on the suite's learned run in place of the
main job's workdir."""

import re
from pathlib import Path

import numpy as np

from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.evaluation import evaluate_depth
from tests.train.tiny import LEARNED

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_example_runs(trained_tiny, capsys):
    (code,) = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert '"runs/demo"' in code
    exec(compile(code.replace('"runs/demo"', repr(str(trained_tiny))), str(README), "exec"), {})
    shape, abs_rel = capsys.readouterr().out.rsplit(")", 1)
    assert shape == f"(4, {LEARNED.height}, {LEARNED.width}"
    # The frames it scores, at a constant depth: the trained model does better.
    drive = SyntheticDrive(seed=7, length=4, height=LEARNED.height, width=LEARNED.width)
    gts = [drive.frame(i)["depth"] for i in range(4)]
    constant = evaluate_depth([np.ones_like(g) for g in gts], gts, crop="none")["abs_rel"]
    print(f"the example's abs_rel {float(abs_rel):.4f}, constant depth {constant:.4f}")
    assert float(abs_rel) < 0.9 * constant


def test_the_prose_states_the_seeds_file_gain():
    """The sentence under the main job's table (the table itself: ``tests/test_tables.py``)."""
    import json

    numbers = json.loads((README.parent / "docs" / "results" / "seeds.json").read_text())
    gain = 1 - np.mean(numbers["values"]["abs_rel"]) / numbers["baseline"]["abs_rel"]
    assert f"Depth is learned on every seed ({100 * gain:.0f} % below" in README.read_text()
    # ... and the other machine's mean beside it is its file's (docs/results.md has the table).
    other = json.loads((README.parent / "docs" / "results" / "seeds_avx512.json").read_text())["values"]["abs_rel"]
    stated = f"AVX-512 EPYC the same command scores abs_rel {np.mean(other):.3f} ± {np.std(other, ddof=1):.3f}"
    assert stated in " ".join(README.read_text().split())


def test_the_real_clip_table_is_the_one_its_results_files_give():
    """README's real-clip table is ``experiments/real_clips.py --publish``'s
    ``docs/real_clips/real_clips.md`` (``tests/test_tables.py``), its training line is that
    file's, and each cell's mean and seed count are those of ``real_clips.json`` beside it."""
    import json

    from tests.test_tables import tables

    text = README.read_text()
    (table,) = [t for _, name, t in tables(text) if name == "real-clips"]
    folder = README.parent / "docs" / "real_clips"
    training = next(line for line in (folder / "real_clips.md").read_text().splitlines() if line.startswith("Training:"))
    assert training in text
    numbers = json.loads((folder / "real_clips.json").read_text())
    lines = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines()}
    labels = {"sim": "sim-to-real (synthetic only)", "scratch_drive_0009": "fit to drive_0009, from scratch",
              "fromsim_drive_0009": "fit to drive_0009, from sim-to-real",
              "scratch_odometry_04": "fit to odometry_04, from scratch",
              "fromsim_odometry_04": "fit to odometry_04, from sim-to-real",
              "finetune_drive_0009": "fit to drive_0009, fine-tuned from sim-to-real (lr 0.0001)",
              "finetune_odometry_04": "fit to odometry_04, fine-tuned from sim-to-real (lr 0.0001)"}
    assert sorted(numbers["rows"]) == sorted(labels)
    for key, label in labels.items():
        cells = lines[label].strip("| ").split(" | ")[2:]
        for cell, (column, stats) in zip(cells, (kv for kv in numbers["rows"][key].items() if "/" in kv[0])):
            assert cell.startswith(f"{stats['mean']:.3f} ± {stats['std']:.3f}, {stats['better']}/{stats['n']}"), \
                (label, column, cell)


def test_the_real_clip_prose_states_the_cross_clip_gains_and_the_row_priors_of_its_results_file():
    """The sentences under the real-clip table: how far below the constant depth the fits
    from scratch score on the other clip (sequence 04's on drive 0009 over its seeds and
    from sim-to-real too), and the row priors they are read against."""
    import json

    numbers = json.loads((README.parent / "docs" / "real_clips" / "real_clips.json").read_text())
    rows, priors = numbers["rows"], numbers["row_priors"]
    constant = {c: numbers["baselines"][c]["abs_rel"] for c in ("drive_0009", "odometry_04")}

    def gain(row, clip):
        return 100 * (1 - row[f"{clip}/abs_rel"]["mean"] / constant[clip])

    city = rows["scratch_odometry_04"]["drive_0009/abs_rel"]
    seeds = [100 * (1 - v / constant["drive_0009"]) for v in city["values"]]
    prose = " ".join(README.read_text().split())
    assert (f"score {gain(rows['scratch_drive_0009'], 'odometry_04'):.0f} % (0009 on 04) and "
            f"{gain(rows['scratch_odometry_04'], 'drive_0009'):.0f} % (04 on 0009; seeds {min(seeds):.0f}-"
            f"{max(seeds):.0f} %, from sim-to-real {gain(rows['fromsim_odometry_04'], 'drive_0009'):.0f} %)") in prose
    road = rows["scratch_drive_0009"]["odometry_04/abs_rel"]["mean"]
    assert f"({road:.3f}; the oracle {priors['own']['odometry_04']['abs_rel']:.3f})" in prose
    assert (f"({city['mean']:.3f} against {priors['own']['drive_0009']['abs_rel']:.3f}; 04's profile carried over: "
            f"{priors['other']['drive_0009']['abs_rel']:.3f})") in prose
