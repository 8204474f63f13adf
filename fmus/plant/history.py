"""History functions φ(t, x) that give w on [−τ_max, 0] before the simulation starts."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmus.common.errors import ConfigError, require_finite

#: Names accepted by the FMU parameter `history`.
HISTORY_KINDS = ("paper", "zero", "mode", "table")


class _Terms:
    """φ(t, x) = Σ_k a_k(t)·φ_k(x) over a few fixed shapes φ_k: `terms(t)` gives the pairs
    (k, a_k(t)) and `shape(k, x, l)` gives φ_k. A user of φ at many times (the plant's loads
    for t < τ) keeps what it derives from each φ_k, linear in φ, and combines it per time."""

    def terms(self, t: float) -> tuple[tuple[int, float], ...]:
        raise NotImplementedError

    def shape(self, k: int, x: np.ndarray, l: float) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, t: float, x: np.ndarray, l: float) -> np.ndarray:
        """φ(t, x) at the points x [m]."""
        out = np.zeros_like(x, dtype=float)
        for k, a in self.terms(t):
            out += a * self.shape(k, x, l)
        return out


@dataclass(frozen=True)
class PaperHistory(_Terms):
    """φ(t, x) = 2·sin(πx/l)·e^{−7x}·(t + 2): the paper's history (w(0,·) peaks near 0.64)."""

    def terms(self, t: float) -> tuple[tuple[int, float], ...]:
        """One shape, times (t + 2)."""
        return ((0, t + 2.0),)

    def shape(self, k: int, x: np.ndarray, l: float) -> np.ndarray:
        """2·sin(πx/l)·e^{−7x}."""
        return 2.0 * np.sin(np.pi * x / l) * np.exp(-7.0 * x)


@dataclass(frozen=True)
class ZeroHistory(_Terms):
    """φ ≡ 0."""

    def terms(self, t: float) -> tuple[tuple[int, float], ...]:
        """No term."""
        return ()


@dataclass(frozen=True)
class ModeHistory(_Terms):
    """φ(t, x) = amp·e^{lam·t}·sin(k·π·x/l): a single Dirichlet mode growing at rate lam [1/s]."""

    amp: float = 1.0
    lam: float = 0.0
    k: int = 1

    def __post_init__(self) -> None:
        require_finite("history_amp", self.amp)
        require_finite("history_lambda", self.lam)
        if int(self.k) != self.k or self.k < 1:
            raise ConfigError("history_k", f"= {self.k} is invalid: the mode number must be ≥ 1")

    def terms(self, t: float) -> tuple[tuple[int, float], ...]:
        """One shape, times amp·e^{lam·t}."""
        return ((0, self.amp * math.exp(self.lam * t)),)

    def shape(self, k: int, x: np.ndarray, l: float) -> np.ndarray:
        """sin(k·π·x/l)."""
        return np.sin(self.k * np.pi * x / l)


@dataclass(frozen=True)
class TableHistory(_Terms):
    """φ from a table: values[i, j] = φ(times[i], xs[j]); linear in t and x, zero outside xs."""

    times: tuple[float, ...]
    xs: tuple[float, ...]
    values: tuple[tuple[float, ...], ...]
    _t: np.ndarray = field(init=False, repr=False, compare=False)
    _x: np.ndarray = field(init=False, repr=False, compare=False)
    _v: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        x = np.asarray(self.xs, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if t.ndim != 1 or x.ndim != 1 or v.shape != (t.size, x.size) or t.size == 0 or x.size < 2:
            raise ConfigError(
                "history_table",
                f"needs ≥ 1 time and ≥ 2 positions with values of shape (times, positions); "
                f"got {t.size} times, {x.size} positions, values {v.shape}",
            )
        if not (np.isfinite(t).all() and np.isfinite(x).all() and np.isfinite(v).all()):
            raise ConfigError("history_table", "holds a value that is not finite")
        if np.any(np.diff(t) <= 0.0) or np.any(np.diff(x) <= 0.0):
            raise ConfigError("history_table", "times and positions must increase strictly")
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_x", x)
        object.__setattr__(self, "_v", v)

    @property
    def t_range(self) -> tuple[float, float]:
        """(first, last) table time [s]."""
        return float(self._t[0]), float(self._t[-1])

    @property
    def x_range(self) -> tuple[float, float]:
        """(first, last) table position [m]."""
        return float(self._x[0]), float(self._x[-1])

    def terms(self, t: float) -> tuple[tuple[int, float], ...]:
        """Linear in t between the two rows around t (the first or last row beyond them)."""
        if self._t.size == 1:
            return ((0, 1.0),)
        i = int(np.clip(np.searchsorted(self._t, t) - 1, 0, self._t.size - 2))
        s = (t - self._t[i]) / (self._t[i + 1] - self._t[i])
        s = min(max(s, 0.0), 1.0)
        return ((i, 1.0 - s), (i + 1, s))

    def shape(self, k: int, x: np.ndarray, l: float) -> np.ndarray:
        """Row k, linear in x, zero outside the positions."""
        return np.interp(x, self._x, self._v[k], left=0.0, right=0.0)


History = PaperHistory | ZeroHistory | ModeHistory | TableHistory


#: The largest table read (a guard against /dev/zero and the like).
MAX_TABLE_BYTES = 1 << 20


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True


def load_history_table(path: str | Path, roots: tuple[Path, ...] = ()) -> TableHistory:
    """Read a CSV whose header is `t, x1, x2, …` and whose rows are `t, φ(t,x1), φ(t,x2), …`.

    With `roots`, the file (its links resolved) must lie inside one of them. Errors name the
    file, the line and the column, never the file's content.
    """
    p = Path(path)
    try:
        return _load_table(p, roots)
    except OSError as exc:  # a name too long, a loop of links, …: the path cannot be used
        raise ConfigError(
            "history_table", f"cannot use {str(p)[:200]!r}: {exc.strerror or exc}"
        ) from None


def _load_table(p: Path, roots: tuple[Path, ...]) -> TableHistory:
    if roots and not any(_inside(p, r) for r in roots):
        raise ConfigError(
            "history_table",
            f"{str(p)!r} is outside {', '.join(repr(str(r)) for r in roots)}: a table is read "
            "only from inside the folder it is given in (an FMU: its resources; a scenario: its "
            "own folder or one named with --tables)",
        )
    if not p.is_file():
        raise ConfigError("history_table", f"file {str(p)!r} does not exist or is not a file")
    try:
        with p.open("rb") as fh:
            data = fh.read(MAX_TABLE_BYTES + 1)
    except OSError as exc:
        raise ConfigError("history_table", f"cannot read {str(p)!r}: {exc.strerror}") from None
    if len(data) > MAX_TABLE_BYTES:
        raise ConfigError("history_table", f"{str(p)!r} is larger than 1 MiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        at = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError("history_table", f"{p.name}: line {at} is not UTF-8 text") from None
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip()]
    if len(lines) < 2:
        raise ConfigError("history_table", f"{p.name}: needs a header `t, x1, x2, …` and rows")

    def numbers(number: int, line: str, first: int) -> list[float]:
        out = []
        for col, cell in enumerate(line.split(",")[first:], start=first + 1):
            try:
                out.append(float(cell))
            except ValueError:
                raise ConfigError(
                    "history_table",
                    f"{p.name}: line {number}, column {col}: not a number; expected a CSV "
                    "'t, x1, x2, …' with rows 't, φ(t,x1), …'",
                ) from None
        return out

    head_no, head = lines[0]
    xs = numbers(head_no, head, 1)
    rows = []
    for number, line in lines[1:]:
        row = numbers(number, line, 0)
        if len(row) != len(xs) + 1:
            raise ConfigError(
                "history_table",
                f"{p.name}: line {number} has {len(row)} values, the header {len(xs) + 1}",
            )
        rows.append(row)
    data_ = np.asarray(rows, dtype=float)
    return TableHistory(
        times=tuple(data_[:, 0]), xs=tuple(xs), values=tuple(tuple(r) for r in data_[:, 1:])
    )
