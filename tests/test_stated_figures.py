"""The figures the README, the docs, the CLI's help and the config's docstring state about
the main job agree with its config and with its committed report."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sdjax.config import load_config

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "results" / "main_job" / "report.md"
FRACTIONS = {"quarter": 0.25, "half": 0.5, "third": 1 / 3}


def _texts() -> dict[str, str]:
    import sdjax.configs.synthetic_small as small
    from sdjax.cli import build_parser

    demo = next(a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "demo")[1]
    return {"README.md": (ROOT / "README.md").read_text(), "docs/results.md": (ROOT / "docs" / "results.md").read_text(),
            "docs/getting_started.md": (ROOT / "docs" / "getting_started.md").read_text(),
            "synthetic_small's docstring": small.__doc__, "sdjax demo --help": demo.description}


def _measured_minutes() -> float:
    return float(re.search(r"Trained to step \d+ \(final loss [\d.]+\) in ([\d.]+) min", REPORT.read_text()).group(1))


def test_the_size_batch_and_steps_stated_are_the_configs():
    c = load_config("synthetic_small")
    found = 0
    for where, text in _texts().items():
        for h, w, batch, steps in re.findall(r"(\d+) ?x ?(\d+), batch (\d+), (\d+) steps", text):
            assert (int(h), int(w), int(batch), int(steps)) == (c.height, c.width, c.batch_size, c.steps), where
            found += 1
    assert found >= 2


def test_the_widths_stated_are_the_configs():
    c = load_config("synthetic_small")
    pattern = r"depth network (?:slimmed )?(?:at|to) a (quarter|half|third)\b[^.]*?pose network (?:at|to) (quarter|half|third)"
    found = 0
    for where, text in _texts().items():
        for depth, pose in re.findall(pattern, " ".join(text.split())):
            assert (FRACTIONS[depth], FRACTIONS[pose]) == (c.depth.width, c.pose.width), where
            found += 1
    assert found >= 3


def test_the_training_time_stated_is_the_reports():
    """'about N minutes', or the slow end of 'M-N minutes' (the time by the CPU), wherever the
    main job's time is stated is the committed report's within 25 % (the report's run
    shared the machine for part of its time)."""
    measured = _measured_minutes()
    found = 0
    for where, text in _texts().items():
        for about, slowest in re.findall(r"(?:about (\d+)|\d+-(\d+)) minutes", text):
            stated = about or slowest
            assert abs(int(stated) / measured - 1) <= 0.25, (where, stated, measured)
            found += 1
    assert found >= 3
    # Where the docs give the report's own figure, it is the report's.
    assert f"{measured} min of training" in _texts()["docs/results.md"]
    assert f"{measured} on the AVX2 one that made the tables" in " ".join(_texts()["README.md"].split())


@pytest.mark.parametrize("text, problem", [
    ("64x208, batch 4, 600 steps", "steps"),
    ("the depth network at a half width and the pose network at half", "widths"),
])
def test_a_contradiction_fails(text, problem, monkeypatch):
    import tests.test_stated_figures as me

    texts = me._texts()
    monkeypatch.setattr(me, "_texts", lambda: texts | {"a page": text})
    test = me.test_the_size_batch_and_steps_stated_are_the_configs if problem == "steps" else \
        me.test_the_widths_stated_are_the_configs
    with pytest.raises(AssertionError):
        test()


def test_the_readmes_step_figures_are_the_benchmark_files():
    import json

    perf = ROOT / "docs" / "results" / "performance"
    step = {i: json.loads((perf / f"step_{i}.json").read_text())["results"][0] for i in ("onednn", "fast")}
    readme = " ".join((ROOT / "README.md").read_text().split())
    ratio = step["onednn"]["step_median_s"] / step["fast"]["step_median_s"]
    assert f"takes {step['onednn']['step_median_s']:.2f} s a step" in readme
    assert f"{ratio:.2f}x the time with XLA's own convolutions" in readme
    assert f"{100 * step['onednn']['onednn_share_of_step']:.0f} % of it inside oneDNN's kernels" in readme


def test_the_performance_pages_ratios_are_its_benchmark_files():
    """The ratios performance.md's prose draws from its tables: oneDNN's convolutions and
    weight gradients against XLA's (the layer totals), the step against ``fast``'s, and the
    input pipeline against the two step rates it is set beside."""
    import json

    perf = ROOT / "docs" / "results" / "performance"
    page = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    totals = json.loads((perf / "layers.json").read_text())["totals"]
    step = {i: json.loads((perf / f"step_{i}.json").read_text())["results"][0] for i in ("onednn", "fast")}
    conv = totals["fast"]["total_ms"] / totals["onednn"]["total_ms"]
    dw = totals["fast"]["dw_ms"] / totals["onednn"]["dw_ms"]
    ratio = step["onednn"]["step_median_s"] / step["fast"]["step_median_s"]
    assert (f"convolutions {conv:.1f}x faster than XLA's, weight gradients {dw:.1f}x (the layer table), "
            f"the step {ratio:.2f}x of `fast`'s") in page
    pipeline = json.loads((perf / "pipeline.json").read_text())
    best = max(r["prefetched_snippets_per_s"] for r in pipeline["results"])
    slow, fast = (pipeline["step_consumes_snippets_per_s"][k] for k in ("0.77", "0.1"))
    assert (f"at the paper's GPU step time (0.77 s) {slow:.1f} snippets/s, at an accelerator step of 0.1 s "
            f"{fast:.0f}/s; the pipeline's best here, {best:.1f}/s through the prefetcher, is {best / slow:.1f}x "
            f"the first and {best / fast:.2f}x the second") in page
