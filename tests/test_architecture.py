"""The import picture of docs/architecture.md, checked: each package imports only the
floors below it, and no sdjax import hides inside a function.

Read from the source with ``ast`` (so an import that only runs on some path counts too,
and one under ``if TYPE_CHECKING:`` for annotations counts as well: no upward arrow at all).
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "sdjax"

GROUND = {"_checks", "_native", "_xla_cpu", "errors", "hostmem", "outputs", "semantics", "visual"}
#: What each top-level part of sdjax may import (besides itself): the floors of docs/architecture.md.
ALLOWED = {
    "_checks": set(), "_native": set(), "errors": set(), "hostmem": set(), "semantics": set(), "visual": set(),
    "_xla_cpu": set(),
    "outputs": {"errors"},
    "geometry": {"_checks"},
    "sampling": {"_checks"},
    "losses": {"_checks", "_native", "geometry", "sampling", "semantics"},
    "models": {"_checks", "_native", "errors", "geometry", "semantics"},
    "data": GROUND | {"geometry"},
    "evaluation": GROUND | {"geometry"},
    "config": {"losses", "models", "semantics"},
    "configs": {"config", "losses", "models"},
    "train": GROUND | {"geometry", "sampling", "losses", "models", "data", "config"},
    "jobs": GROUND | {"geometry", "sampling", "losses", "models", "data", "config", "evaluation", "train"},
    "cli": GROUND | {"data", "config", "evaluation", "train", "jobs"},
    "__main__": {"cli"},
    "(root)": {"_xla_cpu"},  # applied on import, before JAX starts its backend
}


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.AST):
    """``(imported sdjax module, inside a function?)`` for every runtime import."""
    def visit(node, in_function):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "sdjax":
            names = [f"sdjax.{a.name}" for a in node.names] if node.module == "sdjax" else [node.module]
            for n in names:
                yield n, in_function
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "sdjax":
                    yield a.name, in_function
        inner = in_function or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for child in ast.iter_child_nodes(node):
            yield from visit(child, inner)

    yield from visit(tree, False)


MODULES = sorted(PACKAGE.rglob("*.py"))
GRAPH = {_module_name(p): list(_imports(ast.parse(p.read_text()))) for p in MODULES}


def test_every_part_is_in_the_table():
    assert {_part(m) for m in GRAPH} <= set(ALLOWED), {_part(m) for m in GRAPH} - set(ALLOWED)


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_follow_the_floors(module):
    own = _part(module)
    bad = sorted({m for m, _ in GRAPH[module] if _part(m) != own and _part(m) not in ALLOWED[own]})
    assert not bad, f"{module} ({own}) imports {bad}; docs/architecture.md allows {sorted(ALLOWED[own])}"


def test_metrics_and_training_do_not_import_each_other():
    for module, imports in GRAPH.items():
        parts = {_part(m) for m, _ in imports}
        if _part(module) == "evaluation":
            assert not parts & {"train", "jobs", "models", "data"}, f"{module} imports {parts}: metrics must stay pure"
        if _part(module) == "train":
            assert not parts & {"evaluation", "jobs"}, f"{module} imports {parts}: training must not use evaluation"


def test_the_networks_know_nothing_of_a_training_run():
    for module, imports in GRAPH.items():
        if _part(module) == "models":
            bad = {m for m, _ in imports if _part(m) in ("config", "train", "losses", "data", "jobs")}
            assert not bad, f"{module} imports {sorted(bad)}: a Model holds its networks' configs only"


#: Code with one home: the JAX calls of multi-device and multi-process work, and the
#: trajectory file formats' readers and writers, are used or defined nowhere else.
DISTRIBUTED_CALLS = {"distributed", "process_index", "process_count", "make_mesh"}
TRAJECTORY_FUNCTIONS = {"read_poses", "read_trajectory", "read_tum", "read_matched", "write_kitti", "write_tum",
                        "trajectory_format"}


def _strays(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "jax" \
                and node.attr in DISTRIBUTED_CALLS:
            found.append(f"jax.{node.attr}")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
            found += [f"import {n}" for n in names if n and "multihost" in n]
        elif isinstance(node, ast.FunctionDef) and node.name in TRAJECTORY_FUNCTIONS:
            found.append(f"def {node.name}")
    return found


def test_trajectories_and_processes_each_have_one_home():
    homes = {"sdjax.train.distributed": "jax.", "sdjax.data.trajectory": "def "}
    strays = []
    for path in MODULES:
        module = _module_name(path)
        strays += [(module, s) for s in _strays(ast.parse(path.read_text()))
                   if not (module in homes and s.startswith(homes[module]) or
                           module == "sdjax.train.distributed" and s.startswith("import"))]
    assert not strays, f"found outside sdjax.train.distributed / sdjax.data.trajectory: {strays}"


def test_the_home_checker_sees_a_stray():
    tree = ast.parse("import jax\nfrom jax.experimental import multihost_utils\nn = jax.process_count()\n"
                     "def write_tum(p, T):\n    pass\n")
    assert sorted(_strays(tree)) == ["def write_tum", "import multihost_utils", "jax.process_count"]


def test_no_sdjax_import_inside_a_function():
    hidden = sorted((module, m) for module, imports in GRAPH.items() for m, inside in imports if inside)
    assert not hidden, f"function-local imports hide the dependency graph: {hidden}"


def test_the_checker_sees_a_forbidden_import():
    tree = ast.parse("from sdjax.train import train\ndef f():\n    import sdjax.jobs\n")
    found = list(_imports(tree))
    assert found == [("sdjax.train", False), ("sdjax.jobs", True)]
    assert "train" not in ALLOWED["evaluation"]


def _layout_block(path: Path, heading: str) -> str:
    text = path.read_text()
    start = text.index(heading)
    return text[start : text.index("```", text.index("```", start) + 3)]


def test_the_architecture_doc_places_and_lists_every_module():
    root = PACKAGE.parent
    layout = _layout_block(root / "docs" / "architecture.md", "## Layout")
    architecture = (root / "docs" / "architecture.md").read_text()
    modules = [p for p in MODULES if p.name != "__init__.py" and p.parent.name != "configs"]
    missing = sorted(str(p.relative_to(root)) for p in modules if p.name not in layout)
    assert not missing, f"docs/architecture.md's Layout does not list {missing}"
    parts = {_part(_module_name(p)) for p in MODULES} - {"(root)", "__main__", "configs"}
    undocumented = sorted(p for p in parts if f"`{p}`" not in architecture and f"{p}/" not in architecture)
    assert not undocumented, f"docs/architecture.md does not place {undocumented}"


def test_importing_sdjax_does_not_import_torch():
    """Where torch is installed (the ``bench`` extra), importing it costs seconds and
    hundreds of MB and brings its own libgomp into the process; only writing TensorBoard
    events needs it (``sdjax.train.loop._summary_writer``). Every attempt to import torch is recorded, whether or not torch
    is installed here, so the test checks the same thing on either machine."""
    code = (
        "import sys\n"
        "asked = []\n"
        "class Recorder:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch':\n"
        "            asked.append(name)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Recorder())\n"
        "import sdjax, sdjax.cli, sdjax.jobs, sdjax.train, sdjax.train.loop, sdjax.models\n"
        "print('torch imports:', sorted(set(asked)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=PACKAGE.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "torch imports: []" in done.stdout, done.stdout


def test_ci_scripts_import_names_that_exist():
    """The wheel smoke test (.ci/*.sh) runs only after the whole suite: a name it imports
    that a refactor moved would fail CI an hour in. Every ``from sdjax... import ...`` in
    those scripts must resolve now."""
    import importlib
    import re

    found = 0
    for script in sorted((PACKAGE.parent / ".ci").glob("*.sh")):
        for line in script.read_text().splitlines():
            m = re.match(r"\s*from (sdjax[\w.]*) import (.+)$", line)
            if not m:
                continue
            module = importlib.import_module(m.group(1))
            for name in (n.strip() for n in m.group(2).split(",")):
                found += 1
                assert hasattr(module, name), f"{script.name}: {m.group(1)} has no {name!r}: {line.strip()}"
    assert found >= 5, f"only {found} sdjax imports found in .ci/*.sh: the pattern no longer matches"
