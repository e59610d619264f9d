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


def test_the_seeds_table_is_the_one_its_results_file_gives():
    """README's main-job table is ``experiments/demo_seeds.py``'s rendering of
    ``docs/results/seeds.json`` (the file the command writes), cell for cell."""
    import json

    from tests.experiments.scripts import load_script

    text = README.read_text()
    start = text.index("<!-- seeds-table: docs/results/seeds.json -->\n") + len("<!-- seeds-table: docs/results/seeds.json -->\n")
    table = text[start:text.index("\n<!-- /seeds-table -->")]
    numbers = json.loads((README.parent / "docs" / "results" / "seeds.json").read_text())
    assert table == load_script("demo_seeds").render(numbers)
    # The prose beside it states the file's gain over the constant depth.
    gain = 1 - np.mean(numbers["values"]["abs_rel"]) / numbers["baseline"]["abs_rel"]
    assert f"Depth is learned on every seed ({100 * gain:.0f} % below" in text


def test_the_real_clip_table_is_the_one_its_results_files_give():
    """README's real-clip table is ``experiments/real_clips.py --publish``'s
    ``docs/real_clips/real_clips.md``, and each cell's mean and seed count are those of
    ``real_clips.json`` beside it."""
    import json

    text = README.read_text()
    start = text.index("<!-- real-clips-table -->\n") + len("<!-- real-clips-table -->\n")
    table = text[start:text.index("<!-- /real-clips-table -->")].strip()
    folder = README.parent / "docs" / "real_clips"
    assert table == (folder / "real_clips.md").read_text().strip()
    numbers = json.loads((folder / "real_clips.json").read_text())
    lines = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines()}
    labels = {"sim": "sim-to-real (synthetic only)", "scratch_drive_0009": "fit to drive_0009, from scratch",
              "fromsim_drive_0009": "fit to drive_0009, from sim-to-real",
              "scratch_odometry_04": "fit to odometry_04, from scratch",
              "fromsim_odometry_04": "fit to odometry_04, from sim-to-real"}
    assert sorted(numbers["rows"]) == sorted(labels)
    for key, label in labels.items():
        cells = lines[label].strip("| ").split(" | ")[2:]
        for cell, (column, stats) in zip(cells, (kv for kv in numbers["rows"][key].items() if "/" in kv[0])):
            assert cell.startswith(f"{stats['mean']:.3f} ± {stats['std']:.3f}, {stats['better']}/{stats['n']}"), \
                (label, column, cell)
