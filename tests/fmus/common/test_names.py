"""Structured variable names: the one parser of name[i] and name[i,j]."""

from __future__ import annotations

import pytest

from fmus.common import names


@pytest.mark.parametrize(
    ("text", "parsed"),
    [
        ("w_norm", ("w_norm", ())),
        ("theta[2]", ("theta", (2,))),
        ("Gamma[1, 12]", ("Gamma", (1, 12))),
    ],
)
def test_split_and_element_are_inverse(text, parsed):
    assert names.split(text) == parsed
    assert names.split(names.element(*parsed)) == parsed


@pytest.mark.parametrize("bad", ["theta[0]", "theta[-1]", "theta[x]", "2theta", "a.b", "theta[1"])
def test_anything_else_is_refused_with_the_name(bad):
    with pytest.raises(names.BadNameError) as err:
        names.split(bad)
    assert repr(bad) in str(err.value)


def test_elements_are_row_major_and_sort_numerically():
    assert names.elements("G", (2, 2)) == ("G[1,1]", "G[1,2]", "G[2,1]", "G[2,2]")
    assert sorted(["x[10]", "x[9]", "x[1]"], key=names.sort_key) == ["x[1]", "x[9]", "x[10]"]
