"""The suite's own settings (``tests/conftest.py``)."""

from tests.conftest import _flags_this_jaxlib_knows


def test_flags_this_jaxlib_does_not_know_fall_back_to_level_1(capsys):
    # XLA aborts a process on an unknown flag: the suite must not start its workers with one.
    assert _flags_this_jaxlib_knows("--xla_sdjax_no_such_flag=1") == "--xla_backend_optimization_level=1"
    assert "refused XLA_FLAGS='--xla_sdjax_no_such_flag=1'" in capsys.readouterr().err

