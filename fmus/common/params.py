"""Parameter tables: one list of (name, default, description) per model, used by the FMU glue
(to register variables), by scenario files (to check keys and types) and by the direct engine."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fmus.common.errors import ConfigError


@dataclass(frozen=True)
class ParamSpec:
    """One FMU parameter: its name, its default (whose type is the parameter's), meaning, unit."""

    name: str
    default: float | int | str | bool
    description: str
    unit: str = ""

    @property
    def kind(self) -> type:
        """float, int, str or bool."""
        return type(self.default)

    def check_type(self, value: Any, where: str) -> float | int | str:
        """value converted to the parameter's type, or ConfigError naming `where`."""
        kind = self.kind
        if kind is bool:
            if isinstance(value, bool):
                return value
            raise ConfigError(where, f"= {value!r} has the wrong type: it must be true or false")
        if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if kind is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if kind is str and isinstance(value, str):
            return value
        names = {float: "a real number", int: "an integer", str: "a string"}
        raise ConfigError(where, f"= {value!r} has the wrong type: it must be {names[kind]}")


def defaults(specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """{name: default} of a parameter table."""
    return {s.name: s.default for s in specs}


def merged(specs: tuple[ParamSpec, ...], values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Defaults overridden by `values`; unknown names and wrong types raise ConfigError."""
    table = {s.name: s for s in specs}
    out = defaults(specs)
    for name, value in values.items():
        key = f"{where}.{name}" if where else name
        if name not in table:
            raise ConfigError(key, "is not a known parameter")
        out[name] = table[name].check_type(value, key)
    return out
