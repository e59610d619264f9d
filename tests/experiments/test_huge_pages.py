"""The experiment scripts that train restart themselves with the huge-page tunable
(``sdjax.hostmem.reexec``), as the ``sdjax`` command does, when run as commands, and
before any work; called from Python with an argument list they never restart."""

import sys

import pytest

from tests.experiments.scripts import load_script


class Restarted(Exception):
    """Stands in for the process being replaced."""


@pytest.mark.parametrize("name", ["demo_seeds", "semantics", "real_clips", "ablation"])
def test_a_training_script_restarts_with_huge_pages_before_any_work(name, tmp_path, monkeypatch):
    script = load_script(name)
    calls = []

    def restart():
        calls.append(name)
        raise Restarted

    monkeypatch.setattr(script.hostmem, "reexec", restart)
    workdir = tmp_path / "w"
    monkeypatch.setattr(sys, "argv", [f"{name}.py", "--workdir", str(workdir)])
    with pytest.raises(Restarted):
        script.main()
    assert calls == [name]
    assert not workdir.exists()
