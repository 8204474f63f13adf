"""Exceptions raised by the pure numerics; the FMU glue turns them into FMI errors."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable


class ConfigError(ValueError):
    """A configuration value is out of its allowed range; `key` names the parameter."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.reason = message


class InputError(ValueError):
    """An input value given to a step is unusable (NaN, inf, wrong length)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.reason = message


def require_finite(key: str, value: float) -> float:
    """Return float(value), or raise ConfigError when it is NaN or infinite."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(key, f"{value!r} is not a number") from exc
    if not math.isfinite(v):
        raise ConfigError(key, f"= {v} is not finite; a finite real number is required")
    return v


def require_positive(key: str, value: float, meaning: str) -> float:
    """Return value when finite and > 0, else raise ConfigError naming the bound."""
    v = require_finite(key, value)
    if v <= 0.0:
        raise ConfigError(key, f"= {v:g} is invalid: {meaning} must be > 0")
    return v


def require_nonnegative(key: str, value: float, meaning: str) -> float:
    """Return value when finite and >= 0, else raise ConfigError naming the bound."""
    v = require_finite(key, value)
    if v < 0.0:
        raise ConfigError(key, f"= {v:g} is invalid: {meaning} must be >= 0")
    return v


def require_one_of(key: str, value: str, allowed: Iterable[str]) -> str:
    """Return value when it is one of `allowed`, else raise ConfigError listing them."""
    options = tuple(allowed)
    if value not in options:
        listed = ", ".join(repr(o) for o in options)
        raise ConfigError(key, f"unknown value {value!r}; valid values are {listed}")
    return value


#: zero vectors by length, for all_finite (a few lengths recur: one per checked block)
_ZEROS: dict[int, np.ndarray] = {}


def all_finite(x: np.ndarray) -> bool:
    """Every element of the array x is finite: x·0 is ±0 for every finite element and NaN
    for a NaN or ±inf, so one dot product with zeros decides, exactly and without overflow
    (a few times faster than np.isfinite(x).all() on the small blocks checked every step).
    np.vdot, unlike np.dot and @, reports no floating-point flag: inf·0 stays silent."""
    size = x.size
    zeros = _ZEROS.get(size)
    if zeros is None:
        if len(_ZEROS) >= 32:
            _ZEROS.clear()
        zeros = _ZEROS[size] = np.zeros(size)
        zeros.flags.writeable = False
    return not math.isnan(np.vdot(x, zeros))


_FLOAT = np.dtype(float)


def finite_rows(arrays: tuple[object, ...], n: int) -> np.ndarray | None:
    """The arrays as the rows of one (k, n) float array, when each already is a float array
    of shape (n,) and every element is finite; None otherwise (the caller's slow path then
    converts them and names the culprit). One concatenate and one check for them all."""
    for a in arrays:
        if not (type(a) is np.ndarray and a.dtype == _FLOAT and a.shape == (n,)):
            return None
    stack: np.ndarray = np.concatenate(arrays).reshape(len(arrays), n)  # type: ignore[arg-type]
    return stack if all_finite(stack) else None


def finite_inputs(key: str, values: object, n: int) -> np.ndarray:
    """values as a float array of shape (n,); InputError naming key[i] if one is not finite."""
    v = np.asarray(values, dtype=float)
    if v.shape != (n,):
        raise InputError(key, f"has shape {v.shape}, expected ({n},)")
    if not all_finite(v):
        i = int(np.flatnonzero(~np.isfinite(v))[0])
        raise InputError(f"{key}[{i + 1}]", f"= {v[i]} is not finite; the step is refused")
    return v
