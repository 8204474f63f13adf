"""pydantic field types made from the FMUs' parameter specs, and pydantic errors in our words.

A spec's type, choices and bounds become the field's annotation (`Literal` choices, strict
types, `Field(gt=…, ge=…)`); per-agent parameters accept one value for every agent or a list,
matrices a nested list. When pydantic refuses a value, the message is the spec's own check of
that value (`ParamSpec.check`), so the file, the FMU and the sweep all say the same thing.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, StrictStr, ValidationError
from pydantic import create_model as _create_model

from fmus.common.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping

    from fmus.common.params import ParamSpec


def element_type(spec: ParamSpec) -> Any:
    """The annotation of one element of the parameter (its type, choices and bounds)."""
    if spec.choices:
        return Literal[spec.choices]
    kind = spec.kind
    if kind is bool:
        return StrictBool
    if kind is str:
        return StrictStr
    bounds = {k: getattr(spec, k) for k in ("gt", "ge", "lt", "le") if getattr(spec, k) is not None}
    if kind is int:
        return Annotated[StrictInt, Field(**bounds)]
    # Strict: a TOML integer is a real (1 means 1.0), a boolean or a string is not.
    return Annotated[float, Field(strict=True, allow_inf_nan=spec.allow_inf, **bounds)]


def field_type(spec: ParamSpec) -> Any:
    """The annotation of the whole parameter: an element, or for arrays one element for all or
    a list (per agent), a nested list (matrix)."""
    one = element_type(spec)
    if not spec.shape:
        return one
    if len(spec.shape) == 1:
        return one | list[one]  # type: ignore[valid-type]
    return list[list[one]]  # type: ignore[valid-type]


class Table(BaseModel):
    """A table of a file: unknown keys are refused, values are kept as given."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def table_model(name: str, specs: Iterable[ParamSpec], doc: str) -> type[Table]:
    """A pydantic model with one optional field per spec (unset fields take the FMU default)."""
    fields: dict[str, Any] = {s.name: (field_type(s) | None, None) for s in specs}
    model = _create_model(name, __base__=Table, __doc__=doc, **fields)
    model.specs = {s.name: s for s in specs}  # type: ignore[attr-defined]
    return model


def explain(
    error: ValidationError,
    locate: Callable[[tuple[Any, ...]], tuple[str, str, tuple[Any, ...]]],
    specs: Mapping[str, Mapping[str, ParamSpec]],
    allowed: Mapping[str, Iterable[str]],
) -> str:
    """The first error of a validation in our words: the table, the key and the rule.

    `locate(loc)` splits an error location into (the table as the file writes it, e.g.
    "cases.a.plant"; the table's kind, e.g. "plant"; the rest: key, union member, indices).
    `specs` maps a table kind to its parameter specs, `allowed` to the keys it allows.
    """
    errors = error.errors(include_url=False)
    table, kind, rest = locate(errors[0]["loc"])
    if errors[0]["type"] == "extra_forbidden":
        keys = list(allowed.get(kind, ()))
        extra = f"; allowed keys: {', '.join(keys)}" if keys else ""
        return f"unknown key {rest[0]!r} in table [{table or 'top level'}]{extra}"
    key = str(rest[0]) if rest else ""
    same = [
        e
        for e in errors
        if locate(e["loc"])[:2] == (table, kind) and locate(e["loc"])[2][:1] == rest[:1]
    ]
    spec = specs.get(kind, {}).get(key)
    if spec is None:
        return f"[{table or 'top level'}] {key}: {_plain(errors[0])}"
    # A per-agent parameter is a union (one value, or a list): report the member the value is.
    listed = [e for e in same if any(isinstance(p, int) for p in locate(e["loc"])[2])]
    err = listed[0] if listed and isinstance(_raw(errors, same), list) else same[0]
    indices = [p for p in locate(err["loc"])[2] if isinstance(p, int)]
    name = key + (f"[{','.join(str(i + 1) for i in indices)}]" if indices else "")
    try:
        spec.check(err.get("input"), name)
    except ConfigError as exc:
        return f"[{table}] {exc}"
    return f"[{table}] {name}: = {err.get('input')!r} has the wrong shape: {_shape_words(spec)}"


def _raw(errors: list[Any], same: list[Any]) -> Any:
    """The value the file gave for the key (the input of its union's scalar member)."""
    for e in same:
        if not any(isinstance(p, int) for p in e["loc"]):
            return e.get("input")
    return None


def _shape_words(spec: ParamSpec) -> str:
    if len(spec.shape) == 2:
        return "it must be a nested list (a matrix) of numbers"
    if spec.shape:
        return "it must be one value for every agent or a list of one value per agent"
    return "it must be a single value"


def _plain(err: Mapping[str, Any]) -> str:
    """pydantic's own message, with the value."""
    value = err.get("input")
    msg = str(err["msg"])
    shown = "nan" if isinstance(value, float) and math.isnan(value) else repr(value)
    return f"= {shown}: {msg[0].lower()}{msg[1:]}"
