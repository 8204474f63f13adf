"""Structured FMI variable names (FMI 2.0 `variableNamingConvention="structured"`), 1-based.

The one place that writes and reads `name[i]` and `name[i,j]`: the variable tables, the glue,
the orchestrator and the scenario and sweep files all go through these functions.
"""

from __future__ import annotations

import itertools
import re
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

_NAME = re.compile(r"^(?P<base>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>[^\]]*)\])?$")


class BadNameError(ValueError):
    """A string is not a structured variable name."""


def element(base: str, index: Sequence[int]) -> str:
    """`base` for index (), `base[i]` or `base[i,j]` for 1-based indices."""
    if not index:
        return base
    return f"{base}[{','.join(str(i) for i in index)}]"


def split(name: str) -> tuple[str, tuple[int, ...]]:
    """("Gamma", (1, 2)) for "Gamma[1,2]", ("w_norm", ()) for "w_norm".

    Indices are 1-based whole numbers; spaces around them are allowed ("Gamma[1, 2]").
    Raises BadNameError for anything else.
    """
    m = _NAME.match(name.strip())
    if m is None:
        raise BadNameError(f"{name!r} is not a variable name (base or base[i] or base[i,j])")
    raw = m.group("index")
    if raw is None:
        return m.group("base"), ()
    parts = [p.strip() for p in raw.split(",")]
    if not all(p.isdigit() for p in parts):
        raise BadNameError(f"{name!r}: indices must be whole numbers from 1, as in base[1]")
    index = tuple(int(p) for p in parts)
    if min(index) < 1:
        raise BadNameError(f"{name!r}: indices start at 1")
    return m.group("base"), index


def elements(base: str, shape: Sequence[int]) -> tuple[str, ...]:
    """Every element name of an array variable in row-major order: base[1], …, base[n] or
    base[1,1], base[1,2], …; `base` itself for shape ()."""
    ranges = [range(1, s + 1) for s in shape]
    return tuple(element(base, idx) for idx in itertools.product(*ranges))


def indexed(base: str, n: int) -> tuple[str, ...]:
    """base[1], …, base[n]."""
    return elements(base, (n,))


def sort_key(name: str) -> tuple[str, tuple[int, ...]]:
    """Order names by base, then numerically by index (theta[10] after theta[9])."""
    return split(name)
