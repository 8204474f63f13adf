"""Parameter specs: one declaration per FMU parameter, with its type, default, unit, meaning and
bounds. The FMU glue registers the parameters from them, the FMUs check every parameter against
them at initialisation, and the scenario and sweep file models take their field types and
bounds from them, so a bound is written once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from fmus.common.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

Scalar = float | int | str | bool

_KIND_WORDS = {float: "a real number", int: "an integer", str: "a string", bool: "true or false"}


@dataclass(frozen=True)
class ParamSpec:
    """One FMU parameter.

    `shape` names the sizes of an array parameter: () for a scalar, ("n",) for one value per
    agent (FMI names `name[i]`), ("n", "n") for a matrix (`name[i,j]`). `default` is the
    default of every element, or a function of the sizes giving the whole default array.
    Bounds are inclusive (`ge`, `le`) or strict (`gt`, `lt`); `allow_inf` admits +∞ (a limit
    that is off); `choices` lists the admitted strings.
    """

    name: str
    default: Scalar | Callable[[Mapping[str, int]], Any]
    description: str
    unit: str = ""
    meaning: str = ""
    shape: tuple[str, ...] = ()
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    allow_inf: bool = False
    choices: tuple[str, ...] = ()
    #: the README's meaning column (Markdown); the description when empty
    doc: str = ""
    #: a rule that involves other parameters, for the README's range column (e.g. "2ε < l")
    rule: str = ""

    @property
    def kind(self) -> type:
        """float, int, str or bool: the type of every element."""
        if callable(self.default):
            return float
        return type(self.default)

    @property
    def what(self) -> str:
        """The parameter as messages name it."""
        return self.meaning or f"the parameter {self.name}"

    def bounds_text(self) -> str:
        """The admitted range in words, e.g. '> 0', '>= 1 and <= 1000000', 'one of …'."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = [
            f"{op} {_g(v)}"
            for op, v in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
            if v is not None
        ]
        if self.kind is int and self.ge is not None and self.le is not None:
            parts = [f"in {_g(self.ge)}..{_g(self.le)}"]
        text = " and ".join(parts) if parts else "finite"
        return text + (" (∞ allowed)" if self.allow_inf else "")

    def check_type(self, value: Any, key: str) -> Scalar:
        """value converted to the parameter's type, or ConfigError naming `key`."""
        kind = self.kind
        if kind is bool:
            if isinstance(value, bool):
                return value
        elif kind is float:
            if isinstance(value, int | float) and not isinstance(value, bool):
                return float(value)
        elif kind is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
        elif kind is str and isinstance(value, str):
            return value
        raise ConfigError(key, f"= {value!r} has the wrong type: it must be {_KIND_WORDS[kind]}")

    def check(self, value: Any, key: str | None = None) -> Scalar:
        """value with its type and bounds checked; ConfigError naming `key` (default the name)."""
        key = key or self.name
        v = self.check_type(value, key)
        if self.choices:
            if v not in self.choices:
                listed = ", ".join(repr(c) for c in self.choices)
                raise ConfigError(key, f"unknown value {v!r}; valid values are {listed}")
            return v
        if isinstance(v, bool | str):
            return v
        if math.isnan(v) or (math.isinf(v) and not (self.allow_inf and v > 0)):
            if self.allow_inf:
                raise ConfigError(
                    key, f"= {v} is invalid: {self.what} must be {self.bounds_text()}"
                )
            raise ConfigError(key, f"= {v} is not finite; a finite real number is required")
        if self.kind is int and self.ge is not None and self.le is not None:
            if not self.ge <= v <= self.le:
                raise ConfigError(
                    key, f"= {v} is invalid: {self.what} must be in {_g(self.ge)}..{_g(self.le)}"
                )
            return v
        for ok, op, bound in (
            (self.gt is None or v > self.gt, ">", self.gt),
            (self.ge is None or v >= self.ge, ">=", self.ge),
            (self.lt is None or v < self.lt, "<", self.lt),
            (self.le is None or v <= self.le, "<=", self.le),
        ):
            if not ok:
                raise ConfigError(
                    key, f"= {_g(v)} is invalid: {self.what} must be {op} {_g(bound)}"
                )
        return v

    def default_array(self, sizes: Mapping[str, int]) -> Any:
        """The default as the parameter's shape: a scalar, or nested lists for arrays."""
        if callable(self.default):
            return self.default(sizes)
        if not self.shape:
            return self.default
        dims = [sizes[s] for s in self.shape]
        if len(dims) == 1:
            return [self.default] * dims[0]
        return [[self.default] * dims[1] for _ in range(dims[0])]


def _g(x: float | None) -> str:
    if x is not None and math.isinf(x):
        return "∞"
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    return f"{x:g}"


def structured(
    q: Mapping[str, Any], specs: tuple[ParamSpec, ...], sizes: Mapping[str, int]
) -> dict[str, Any]:
    """{spec name: value} from a flat mapping by FMI name, every element checked against its
    spec: a scalar, a tuple per agent (name[i]) or a tuple of rows (name[i,j])."""
    from fmus.common import names

    out: dict[str, Any] = {}
    for spec in specs:
        dims = tuple(sizes[s] for s in spec.shape)
        values = [spec.check(q[e], e) for e in names.elements(spec.name, dims)]
        if not dims:
            out[spec.name] = values[0]
        elif len(dims) == 1:
            out[spec.name] = tuple(values)
        else:
            out[spec.name] = tuple(
                tuple(values[i * dims[1] : (i + 1) * dims[1]]) for i in range(dims[0])
            )
    return out


#: The suffix of the Integer twin of a choice parameter (law → law_code).
CODE_SUFFIX = "_code"


def code_spec(choice: ParamSpec) -> ParamSpec:
    """The Integer twin of a choice (String) parameter: its choices numbered from 1, for the
    tools that drop String parameters. Setting either sets both; they always read the same."""
    listed = ", ".join(f"{k + 1} {c}" for k, c in enumerate(choice.choices))
    return ParamSpec(
        choice.name + CODE_SUFFIX,
        choice.choices.index(str(choice.default)) + 1,
        f"{choice.name} as a number: {listed}",
        meaning=f"the code of {choice.name}",
        ge=1,
        le=len(choice.choices),
        doc=f"`{choice.name}` as a number ({listed}); setting either sets both",
    )


def work_limit_spec(default: int, steps: str) -> ParamSpec:
    """`max_internal_steps`, the bound on one fmi2DoStep's work that both models have: a step
    h needing more than this many `steps` (⌈h/dt_max⌉ or more) is refused with fmi2Error."""
    return ParamSpec(
        "max_internal_steps", default,
        f"refuse a communication step of more {steps} (about a second at the defaults)",
        meaning="the limit of internal steps per communication step", ge=1, le=2**31 - 1,
        doc=f"a step h needing more than this many {steps} ⌈h/dt_max⌉ is refused (fmi2Error)",
    )  # fmt: skip


def spec_table(specs: tuple[ParamSpec, ...]) -> dict[str, ParamSpec]:
    """{name: spec}, refusing a name declared twice."""
    table: dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in table:
            raise ValueError(f"parameter {s.name!r} is declared twice")
        table[s.name] = s
    return table
