"""The benchmarks refuse a bad ``--config`` or ``--set`` by name, before they measure."""

import sys

import pytest

from tests.experiments.scripts import load_script


@pytest.mark.parametrize("name", ["bench", "bench_compile"])
@pytest.mark.parametrize("args, message", [
    (["--set", "loss.scales=0"], "--config / --set: ObjectiveConfig.scales: must be a whole number of scales >= 1"),
    (["--set", "nope=1"], "--config / --set: config override nope: unknown key 'nope'"),
    (["--config", "nosuch"], "--config / --set: config 'nosuch': no such config file"),
])
def test_a_bad_config_is_refused_by_name(name, args, message, monkeypatch, capsys):
    script = load_script(name)
    if hasattr(script, "hostmem"):  # bench.py restarts itself with huge pages: not before the check
        monkeypatch.setattr(script.hostmem, "reexec", lambda: pytest.fail("restarted before checking"))
    monkeypatch.setattr(sys, "argv", [f"{name}.py", *args])
    with pytest.raises(SystemExit) as e:
        script.main()
    assert e.value.code == 2 and message in capsys.readouterr().err
