"""ArgumentError: one raise, told in the library's parameter names or in the CLI's flags."""

import pytest

from sdjax.errors import ArgumentError


def test_library_names_and_flags_from_one_template():
    e = ArgumentError("{pred_disps} holds 2 maps but {gt} holds 3; {gt:name} must match", pred_disps="a.npy",
                      gt="b.npz")
    assert str(e) == "pred_disps=a.npy holds 2 maps but gt=b.npz holds 3; `gt` must match"
    assert e.render({"pred_disps": "--pred-disps", "gt": "--gt"}) == (
        "--pred-disps a.npy holds 2 maps but --gt b.npz holds 3; --gt must match")
    assert isinstance(e, ValueError)


def test_other_braces_survive():
    e = ArgumentError("{checkpoint}: bad ({'a': 1} and {unknown})", checkpoint="/x")
    assert str(e) == "checkpoint=/x: bad ({'a': 1} and {unknown})"
    assert ArgumentError("no fields {here}").render({}) == "no fields {here}"


def test_cli_reports_library_errors_in_flags(capsys):
    from sdjax.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["eval", "pose", "--pred", "p.txt"])
    assert exit_.value.code == 2
    assert "--pred needs --gt" in capsys.readouterr().err
