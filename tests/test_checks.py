"""The shape-contract helper behind every public kernel's argument checks."""

import numpy as np
import pytest

from sdjax._checks import Contract


def test_named_dimensions_bind_across_arguments():
    c = Contract("f")
    c.shape("a", np.zeros((4, 5)), "h w")
    c.shape("b", np.zeros((4, 5, 2)), "h w 2")
    with pytest.raises(ValueError, match=r"f: argument `c` must have shape \[h, w\] with h=4 .*got shape \(3, 5\)"):
        c.shape("c", np.zeros((3, 5)), "h w")


def test_leading_ellipsis_and_wildcards():
    c = Contract("f")
    assert c.shape("a", np.zeros((2, 3, 6)), "... 6").shape == (2, 3, 6)
    assert c.shape("b", np.zeros((7, 6)), "_ 6").shape == (7, 6)
    with pytest.raises(ValueError, match=r"got shape \(\)"):
        c.shape("c", np.zeros(()), "... 6")


def test_non_array_and_static_scalars():
    c = Contract("f")
    with pytest.raises(ValueError, match="argument `a` must be an array"):
        c.shape("a", object(), "3")
    with pytest.raises(ValueError, match="argument `n` must be an integer >= 1, got 2.5"):
        c.positive_int("n", 2.5)
    with pytest.raises(ValueError, match="argument `n` must be an integer >= 1, got True"):
        c.positive_int("n", True)
    with pytest.raises(ValueError, match="argument `s` must be a positive finite number, got inf"):
        c.positive_float("s", float("inf"))
