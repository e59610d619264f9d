"""The experiment scripts that train, run as commands: they restart themselves with the
huge-page tunable (``sdjax.hostmem.reexec``), as the ``sdjax`` command does, before any
work (called from Python with an argument list they never restart), and a stop while a
run trains ends in one line and the signal's exit code, not a traceback."""

import sys

import pytest

from sdjax.train import Interrupted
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


def test_a_stop_while_training_ends_in_one_line_and_the_signals_code(capsys):
    demo_seeds = load_script("demo_seeds")

    def stopped():
        raise Interrupted("SIGTERM at step 7; checkpoint saved in runs/x/checkpoints", 15)

    assert demo_seeds.as_command(stopped, "demo_seeds") == 143
    assert capsys.readouterr().err == ("demo_seeds: SIGTERM at step 7; checkpoint saved in runs/x/checkpoints; "
                                       "the same command resumes from it\n")
    assert demo_seeds.as_command(lambda: 0, "demo_seeds") == 0
