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
