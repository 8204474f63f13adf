"""Bad (and borderline) values: reals, integers, strings, tables, paths, byte strings.

Each generator draws from a random.Random, so a trial's values follow from its seed. `in_spec`
is the fuzzer's own reading of a parameter's declared bounds (the catalogue's), used to decide
that a value must be refused.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import random

NAN, INF = math.nan, math.inf
BIG = 1.7976931348623157e308
INT_MIN, INT_MAX = -(2**31), 2**31 - 1

EXTREME_REALS = (
    NAN, INF, -INF, BIG, -BIG, 1e308, -1e308, 1e200, -1e200, 1e154, -1e154, 1e20, -1e20,
    5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 0.0, -0.0, -1.0, 1.0,
)  # fmt: skip


def _boundary(p: dict[str, Any]) -> list[float]:
    """Values on and just beside each declared bound."""
    out: list[float] = []
    for key in ("gt", "ge", "lt", "le"):
        b = p.get(key)
        if b is None:
            continue
        b = float(b)
        out += [b, math.nextafter(b, -INF), math.nextafter(b, INF)]
    return out


def bad_real(rng: random.Random, p: dict[str, Any] | None = None) -> float:
    """A real near a bound, an extreme, or the default scaled by a random power of ten."""
    r = rng.random()
    edges = _boundary(p) if p else []
    if edges and r < 0.4:
        return rng.choice(edges)
    if r < 0.8:
        return rng.choice(EXTREME_REALS)
    default = float(p["start"]) if p and p.get("start") is not None else 1.0
    if not math.isfinite(default) or default == 0.0:
        default = 1.0
    return default * 10.0 ** rng.uniform(-30.0, 30.0) * rng.choice((1.0, -1.0))


def bad_int(rng: random.Random, p: dict[str, Any]) -> int:
    """An integer on or beside its bounds, an extreme, or a random one (fmi2Integer range)."""
    lo, hi = p.get("ge"), p.get("le")
    pool = [0, -1, 1, INT_MIN, INT_MAX, rng.randint(-(10**6), 10**7)]
    for b in (lo, hi):
        if b is not None:
            pool += [int(b) - 1, int(b), int(b) + 1]
    return max(INT_MIN, min(INT_MAX, rng.choice(pool)))


def in_spec(p: dict[str, Any], value: Any) -> bool:
    """Is value admitted by the parameter's declared type and bounds?"""
    if p["choices"]:
        return value in p["choices"]
    if p["type"] == "String":
        return True
    x = float(value)
    if math.isnan(x):
        return False
    if math.isinf(x):
        return bool(p["allow_inf"]) and x > 0
    for key, ok in (
        ("gt", lambda b: x > b),
        ("ge", lambda b: x >= b),
        ("lt", lambda b: x < b),
        ("le", lambda b: x <= b),
    ):
        b = p.get(key)
        if b is not None and not ok(float(b)):
            return False
    return True


def bounds_text(p: dict[str, Any]) -> str:
    if p["choices"]:
        return "one of " + ", ".join(p["choices"])
    parts = [
        f"{op} {p[k]}"
        for k, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
        if p.get(k) is not None
    ]
    return (" and ".join(parts) or "finite") + (" (∞ allowed)" if p["allow_inf"] else "")


# -- strings ---------------------------------------------------------------------------------------
ODD_UTF8 = (
    "",
    " ",
    "\t\n",
    "κόσμε",
    "🦆🦆",
    "\u202eevil\u202c",
    "e\u0301",
    "\ufeffconstant",
    "\u2028",
    "a" * 70000,
    "%s%n%x",
    "'; DROP TABLE x; --",
    "\\x00",
)


def bad_choice(rng: random.Random, choices: list[str]) -> str:
    c = rng.choice(choices)
    return rng.choice(
        [c, c.upper(), c + " ", " " + c, c[:-1], c + c, "x" * rng.randint(1, 40), *ODD_UTF8]
    )


_NUMBERS = (
    "nan", "inf", "-inf", "1e999", "-1e999", "1e-400", "-0", "0x10", "1_000", "", "abc", "1e308",
    "-1e308", "5e-324", "2", "0", "-1", "0.5", "+3", ".", "--1",
)  # fmt: skip


def table_text(rng: random.Random) -> str:
    """A tau_table: well-formed or not, monotone or not, with slopes below, at and above 1."""
    r = rng.random()
    if r < 0.35:  # well-formed pairs with random values
        n = rng.choice((1, 2, 3, 5, 40, 3000))
        t = rng.uniform(-5.0, 0.0)
        pairs = []
        for _ in range(n):
            t += rng.choice((rng.uniform(0.01, 2.0), 0.0, -0.5))
            pairs.append(f"{t!r}:{rng.choice((rng.uniform(0.0, 3.0), -0.1, 0.0, 1e6))!r}")
        return rng.choice((", ", ";", ",")).join(pairs)
    if r < 0.55:  # slope at the limit
        s = rng.choice((0.999999, 1.0, 1.0000001, -5.0))
        return f"0:0.5, 1:{0.5 + s!r}"
    if r < 0.85:  # malformed tokens
        parts = []
        for _ in range(rng.randint(1, 4)):
            a, b = rng.choice(_NUMBERS), rng.choice(_NUMBERS)
            parts.append(
                rng.choice((f"{a}:{b}", f"{a} {b}", f"{a}:{b}:{a}", f"{a}", ":", f"{a}::{b}"))
            )
        return rng.choice((",", ";", "\n", ", ,")).join(parts)
    return rng.choice(ODD_UTF8)


#: Files the worker writes into the plant's extracted resources (a user may place tables there).
TABLE_FILES = {
    "fuzz_ok.csv": b"t, 0.25, 0.5, 0.75\n-3, 0.1, 0.2, 0.1\n0, 0.3, 0.1, 0.0\n",
    "fuzz_huge.csv": b"t, 0.25, 0.75\n-3, 1e308, -1e308\n0, 1e308, 1e308\n",
    "fuzz_nan.csv": b"t, 0.25, 0.75\n-3, nan, 0.1\n0, 0.1, 0.1\n",
    "fuzz_latin1.csv": b"t, 0.5\n-3, caf\xe9\n0, 1\n",
    "fuzz_ragged.csv": b"t, 0.25, 0.75\n-3, 0.1\n0, 0.1, 0.2, 0.3\n",
    "fuzz_short.csv": b"t, 0.25, 0.75\n-1, 0.1, 0.1\n0, 0.1, 0.1\n",
    "fuzz_unsorted.csv": b"t, 0.75, 0.25\n0, 0.1, 0.1\n-3, 0.1, 0.1\n",
    "fuzz_empty.csv": b"",
    "fuzz_big.csv": b"t, 0.5\n" + b"0, 0.1\n" * 200000,
}

TABLE_PATHS = (
    "",
    "missing.csv",
    *TABLE_FILES,
    "fuzz_link_out.csv",
    "fuzz_fifo.csv",
    "fuzz_dir",
    "../modelDescription.xml",
    "/etc/passwd",
    "/dev/zero",
    "/proc/self/mem",
    "dps_build.json",
    "slavemodule.txt",
    ".",
    "a" * 300,
    "b" * 5000,
    "x/" * 3000,
    "été.csv",
    " fuzz_ok.csv",
)


def table_path(rng: random.Random) -> str:
    return rng.choice(TABLE_PATHS)


def string_value(rng: random.Random, p: dict[str, Any]) -> str:
    if p["choices"]:
        return bad_choice(rng, p["choices"])
    if p["base"] == "tau_table":
        return table_text(rng)
    if p["base"] == "history_table":
        return table_path(rng)
    return rng.choice(ODD_UTF8)


NON_UTF8 = (
    b"\xff",
    b"\xfe\xff",
    b"caf\xe9",
    b"\xc3(",
    b"\xa0\xa1",
    b"\xe2\x28\xa1",
    b"\xf0\x28\x8c\xbc",
    b"\xc0\xaf",
    b"\xe0\x80\xaf",
    b"\xed\xa0\x80",
    b"\xf8\x88\x80\x80\x80",
    b"\xf4\x90\x80\x80",
    b"constant\xc3",
    b"0:2, 1:\x80",
)


def non_utf8(rng: random.Random) -> bytes:
    """Bytes (without NUL) that are not UTF-8."""
    if rng.random() < 0.6:
        return rng.choice(NON_UTF8)
    body = bytes(rng.randint(1, 255) for _ in range(rng.randint(1, 64)))
    try:
        body.decode("utf-8")
    except UnicodeDecodeError:
        return body
    return body + b"\xff"


def value_for(rng: random.Random, p: dict[str, Any]) -> Any:
    """A bad or borderline value of the parameter's own type."""
    if p["type"] == "Real":
        return bad_real(rng, p)
    if p["type"] == "Integer":
        return bad_int(rng, p)
    if p["type"] == "Boolean":
        return rng.random() < 0.5
    return string_value(rng, p)


def bad_input(rng: random.Random, i: dict[str, Any]) -> float:
    """A bad value for an input: extreme, non-finite, or out of its domain."""
    lo, hi = i["nominal"]
    r = rng.random()
    if r < 0.15:
        return rng.uniform(lo, hi)  # a nominal one, for contrast
    if r < 0.35:
        span = hi - lo
        return rng.choice((lo - 10 * span, hi + 10 * span, lo - 1e3, hi + 1e6, -span, 2 * hi))
    return rng.choice(EXTREME_REALS)


def plausible(rng: random.Random, p: dict[str, Any]) -> Any:
    """A value inside the parameter's declared bounds (or its default, where the draw falls
    outside them): the default scaled by up to six powers of ten either way, a bound's
    neighbour, or one of its choices. What a user sweeping parameters may well set."""
    default = p.get("start")
    if p["choices"]:
        return rng.choice(p["choices"])
    if p["type"] == "String":
        return default
    if p["type"] == "Boolean":
        return rng.random() < 0.5
    if p["type"] == "Integer":
        lo = int(p["ge"]) if p.get("ge") is not None else 0
        hi = int(p["le"]) if p.get("le") is not None else max(lo + 1, 10 * int(default or 1))
        value: Any = rng.choice(
            (lo, hi, int(float(default or 1) * 10.0 ** rng.uniform(-2.0, 3.0)), rng.randint(lo, hi))
        )
        return value if in_spec(p, value) else default
    base = float(default) if default is not None and math.isfinite(float(default)) else 1.0
    base = base if base != 0.0 else rng.choice((1e-3, 1.0))
    r = rng.random()
    if r < 0.15 and p["allow_inf"]:
        value = INF
    elif r < 0.3 and _boundary(p):
        value = rng.choice(_boundary(p))
    else:
        sign = -1.0 if rng.random() < 0.2 else 1.0
        value = sign * base * 10.0 ** rng.uniform(-6.0, 6.0)
    return value if in_spec(p, value) else default
