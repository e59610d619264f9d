"""One number, one source: every table of measured numbers in the README and the docs is
the rendering of the results file that its command writes.

A table is the run of ``|`` lines after a marker line ``<!-- table: NAME -->``; ``RENDER``
maps each NAME to the function that renders it from its file (the same function the
command uses to write its own report). A table with a cell of numbers alone (``MEASURED``) and
no marker fails, as does a marked table that differs from its file by one character.
Tables quoted from the paper (``<!-- table: paper -->``) are checked against the paper's
LaTeX source instead, row by row.
"""

from __future__ import annotations

import json
import re
from functools import cache
from pathlib import Path

import pytest

from tests.experiments.scripts import load_script as _load_script

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
load_script = cache(_load_script)  # each experiment script executed once per process
PAPER = ROOT.parent / "shared" / "paper" / "semantics_driven_depth.tex"
MARKER = re.compile(r"^<!-- table: ([\w-]+) -->$")
#: A cell that is a measurement: numbers only (with ±, /, %, signs, units of none), one of
#: them with decimals. Tables of definitions (functions, equations) have words in their cells.
MEASURED = re.compile(r"^[-+±/%(),;x ]*\d*\.\d+[-+±/%(),;x \d.]*$")


def pages() -> list[Path]:
    """The README and the docs' pages (not the results files under ``docs/``, nor the build)."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def tables(text: str) -> list[tuple[int, str | None, str]]:
    """``text``'s markdown tables: (first line number, marker name or None, the table)."""
    lines, found, i = text.splitlines(), [], 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and re.match(r"^\|\s*:?-", lines[i + 1]):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            k = i - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            mark = MARKER.match(lines[k]) if k >= 0 else None
            found.append((i + 1, mark.group(1) if mark else None, "\n".join(lines[i:j])))
            i = j
        else:
            i += 1
    return found


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def _split(markdown: str) -> list[str]:
    return [t for _, _, t in tables(markdown)]


def _main_job() -> dict[str, str]:
    from sdjax.jobs.demo import report_tables

    folder = RESULTS / "main_job"
    return report_tables(*(_json(folder / f"{name}.json") for name in ("eval_depth", "eval_pose", "baselines")))


def _semantics() -> list[str]:
    return _split(load_script("semantics").render(_json(RESULTS / "semantics.json")))


def _real_clips() -> str:
    (table,) = _split((ROOT / "docs" / "real_clips" / "real_clips.md").read_text())
    return table


def _parameters() -> str:
    """The networks' parameter counts, counted on abstract networks (no results file: the
    code is the source)."""
    from flax import nnx

    from sdjax.models import DepthNet, DepthNetConfig, PoseNet, PoseNetConfig, count_params

    def count(build):
        return f"{count_params(nnx.eval_shape(lambda: build(nnx.Rngs(0)))):,}"

    single = count(lambda r: DepthNet(DepthNetConfig(semantic_encoder=False), rngs=r))
    return "\n".join(["| network | parameters |", "|---|---|",
                      f"| DispNetS (one encoder, width 1) | {single} (= SfMLearner's, tested) |",
                      f"| the paper's dual-encoder DepthNet (width 1) | {count(lambda r: DepthNet(DepthNetConfig(), rngs=r))} |",
                      f"| PoseNet (width 1) | {count(lambda r: PoseNet(PoseNetConfig(), rngs=r))} |"])


PERF = RESULTS / "performance"


def _bench(script: str, *files: str):
    return load_script(script).markdown([_json(PERF / f) for f in files])


#: Marker name -> the table its results file renders to.
RENDER = {
    **{name: (lambda file=file: load_script("demo_seeds").render(_json(RESULTS / file))) for name, file in (
        ("seeds", "seeds.json"),
        ("kitti-motion-seeds", "kitti_motion_seeds.json"),
        ("seeds-avx512", "seeds_avx512.json"),
        ("seeds-1scale", "seeds_1scale.json"),
        ("kitti-motion-seeds-1scale", "kitti_motion_seeds_1scale.json"),
        ("kitti-motion-seeds-offaxis", "kitti_motion_seeds_offaxis4.json"),
        ("kitti-motion-seeds-offaxis-1scale", "kitti_motion_seeds_offaxis1.json"),
        ("kitti-motion-seeds-offaxis-rs03", "kitti_motion_seeds_offaxis_rs03.json"),
        ("kitti-motion-seeds-offaxis-rs03-mean", "kitti_motion_seeds_offaxis_rs03_mean.json"),
        ("kitti-motion-seeds-offaxis-rs03-mean-1900", "kitti_motion_seeds_offaxis_rs03_mean_1900.json"),
        ("seeds-offaxis", "seeds_offaxis.json"))},
    **{name: (lambda file=file: load_script("pose_pairs").markdown(_json(RESULTS / file))) for name, file in (
        ("pose-pairs-kitti", "pose_pairs_kitti.json"), ("pose-pairs-procedural", "pose_pairs_procedural.json"))},
    "real-clips": _real_clips,
    "main-job-depth": lambda: _main_job()["depth"],
    "main-job-moving": lambda: _main_job()["moving objects"],
    "main-job-pose": lambda: _main_job()["pose"],
    "semantics": lambda: _semantics()[0],
    "semantics-differences": lambda: _semantics()[1],
    "motion": lambda: load_script("motion_stats").markdown(_json(RESULTS / "motion_stats.json")),
    "parameters": _parameters,
    "ablation": lambda: load_script("ablation").table(_json(RESULTS / "ablation.json")["runs"]),
    "ablation-differences": lambda: load_script("ablation").paired(_json(RESULTS / "ablation.json")["runs"]),
    "perf-step": lambda: load_script("bench").markdown([_json(PERF / f"step_{i}.json") for i in ("onednn", "fast", "xla")]),
    "perf-loss": lambda: _split(_bench("bench_loss", "loss_xla.json", "loss_native.json"))[0],
    "perf-ssim": lambda: _split(_bench("bench_loss", "loss_native.json"))[1],
    "perf-layers": lambda: load_script("bench_layers").markdown(_json(PERF / "layers.json")),
    "perf-layers-total": lambda: load_script("bench_layers").totals_markdown(_json(PERF / "layers.json")),
    "perf-scaling-batch": lambda: load_script("bench_scaling").markdown(_json(PERF / "scaling.json"))[0],
    "perf-scaling-size": lambda: load_script("bench_scaling").markdown(_json(PERF / "scaling.json"))[1],
    "perf-scaling-model": lambda: load_script("bench_scaling").markdown(_json(PERF / "scaling.json"))[2],
    "perf-render": lambda: load_script("bench_render").markdown(_json(PERF / "render.json")),
    "perf-pipeline": lambda: load_script("bench_pipeline").markdown(_json(PERF / "pipeline.json")),
}


def check(text: str) -> list[str]:
    """What is wrong with ``text``'s tables: unmarked measured tables, unknown markers, and
    marked tables that are not their file's rendering."""
    problems = []
    for line, name, table in tables(text):
        if name is None:
            cells = [c.strip() for row in table.splitlines()[2:] for c in row.strip("|").split("|")]
            if any(MEASURED.match(c) for c in cells):
                problems.append(f"line {line}: a table of measured numbers without a <!-- table: NAME --> marker")
        elif name == "paper":
            problems += [f"line {line}: {p}" for p in check_paper(table)]
        elif name not in RENDER:
            problems.append(f"line {line}: unknown table {name!r} (known: {sorted(RENDER)})")
        elif table != (expected := RENDER[name]().strip()):
            bad = [f"  docs: {a}\n  file: {b}" for a, b in zip(table.splitlines(), expected.splitlines()) if a != b]
            problems.append(f"line {line}: table {name!r} differs from its results file:\n" + "\n".join(bad[:3])
                            if bad else f"line {line}: table {name!r} has another number of rows than its file")
    return problems


def _numbers(text: str) -> list[str]:
    return re.findall(r"\d+\.\d+", text)


@cache
def _paper_rows() -> list[list[str]]:
    return [_numbers(line) for line in PAPER.read_text().splitlines() if "&" in line]


def check_paper(table: str) -> list[str]:
    """Each row's numbers, in order, are one row of one of the paper's tables."""
    if not PAPER.exists():
        return []
    rows = _paper_rows()
    wrong = []
    for row in table.splitlines()[2:]:
        numbers = _numbers(row)
        if numbers and not any(numbers == r[-len(numbers):] for r in rows if len(r) >= len(numbers)):
            wrong.append(f"the paper has no table row ending in {numbers} ({row.split('|')[1].strip()!r})")
    return wrong


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_is_its_results_file(page):
    assert check(page.read_text()) == []


def test_every_renderer_is_used():
    used = {name for page in pages() for _, name, _ in tables(page.read_text())}
    assert set(RENDER) <= used, set(RENDER) - used


def test_a_changed_number_fails():
    """The check sees one digit changed in any marked table, and an unmarked measured one."""
    readme = (ROOT / "README.md").read_text()
    assert check(readme) == []
    seeds_row = next(line for line in readme.splitlines() if line.startswith("| 0 | "))
    cell = seeds_row.split(" | ")[1]
    changed = cell[:-1] + str((int(cell[-1]) + 1) % 10)
    problems = check(readme.replace(seeds_row, seeds_row.replace(cell, changed, 1)))
    assert len(problems) == 1 and "'seeds' differs" in problems[0] and changed in problems[0], problems
    assert any("without a" in p for p in check(readme.replace("<!-- table: seeds -->\n", "")))
    assert any("unknown table" in p for p in check(readme.replace("<!-- table: seeds -->", "<!-- table: seed -->")))


@pytest.mark.skipif(not PAPER.exists(), reason="the paper's source (../shared) is absent")
def test_a_misquoted_paper_number_fails():
    kitti = (ROOT / "docs" / "kitti.md").read_text()
    assert check(kitti) == []
    assert "0.902" in kitti
    problems = check(kitti.replace("| 0.131 | 0.902 |", "| 0.131 | 0.903 |", 1))
    assert len(problems) == 1 and "0.903" in problems[0], problems
