"""The communication step under error control, with rollback.

Each step from t to t + h runs the execution's algorithm as a fixed step would. Its error is
estimated on the named variables (by default ‖w‖, θ and u) as the defect of their linear
extrapolation: e = v(t + h) − [v(t) + h·(v(t) − v(t − h'))/h'] over the last two step ends.
For the plant's inputs this is exactly the error of what the plant integrated with — the
master extrapolates u from the same two values — and for every variable it is O(h²), the
order of the coupling error of a step with input derivatives; over a step of h it makes a
local error of about (h/step)·e. The step is accepted when

    err = (h/step) · max_i |e_i| / (atol_i + tol·|v_i(t + h)|) ≤ 1

(atol_i = atol, or tol × the largest |v_i| so far when atol = 0). A rejected step is rolled
back — both FMUs to the states they had at t (fmi2GetFMUstate/fmi2SetFMUstate), and the
master's memory of the last exchanges — and retried smaller. The next step comes from a PI
controller, as in ECCO and the classic ODE codes (Gustafsson):

    h_new = h · clip(safety · err^(−k_I) · (err_prev / err)^(k_P), 1/5, 5),
    k_I = 0.3/3, k_P = 0.4/3;   after a rejection h_new = h · max(1/5, safety · err^(−1/3)),

the exponents of a local error of order 3.

Time counts ticks, t = t0 + K·tick with tick = step / 1024 (`step` is the output interval),
and the steps the controller asks for are rounded down to a ladder (`StepLadder`): below the
output interval step/2^j, starting where such a step fits (so every output point is a step's
end), above it 1, 2, 3, 4, 6, 8, 12, … output intervals. A few step sizes recur, so the FMUs'
per-step-size work (the plant's stage factors, the vehicles' propagators) is cached, not
redone every step; the PI controller keeps the step it wanted, unrounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.errors import CoSimError

if TYPE_CHECKING:
    from collections.abc import Mapping

    from fmus.common.model import Layout
    from orchestrator.config.scenario import StepControl
    from orchestrator.run.master import Execution

#: Ticks per output interval: the grid every step lives on.
TICKS = 1024
SAFETY = 0.9
ORDER = 3
K_I = 0.3 / ORDER
K_P = 0.4 / ORDER
GROW_MAX = 5.0
SHRINK_MAX = 0.2


@dataclass
class StepStats:
    """What the controller did: accepted and rejected steps, the smallest and largest h."""

    accepted: int = 0
    rejected: int = 0
    h_min_used: float = math.inf
    h_max_used: float = 0.0
    #: (t, h) of every accepted step
    steps: list[tuple[float, float]] = field(default_factory=list)

    @classmethod
    def fixed(cls, n: int, h: float) -> StepStats:
        """n fixed steps of h (their times are not kept)."""
        if n <= 0:
            return cls()
        return cls(accepted=n, h_min_used=h, h_max_used=h)

    def accept(self, t: float, h: float) -> None:
        self.accepted += 1
        self.h_min_used = min(self.h_min_used, h)
        self.h_max_used = max(self.h_max_used, h)
        self.steps.append((t, h))

    def summary(self) -> dict[str, float | int]:
        """The summary's fields (h_min_used and h_max_used are 0 before any step)."""
        return {
            "accepted_steps": self.accepted,
            "rejected_steps": self.rejected,
            "h_min_used": self.h_min_used if self.accepted else 0.0,
            "h_max_used": self.h_max_used,
        }

    def describe(self) -> str:
        """For the progress bar: 'steps 120 (+3 rejected), h 0.0025–0.31 s'."""
        if not self.accepted:
            return f"steps 0 (+{self.rejected} rejected)"
        return (
            f"steps {self.accepted} (+{self.rejected} rejected), "
            f"h {self.h_min_used:.3g}–{self.h_max_used:.3g} s"
        )


@dataclass
class _Checkpoint:
    """Where the execution was at a step's start: the slaves' states and the links' memory."""

    states: dict[str, Any]
    links: list[tuple[np.ndarray | None, np.ndarray | None]]
    h_previous: float


def error_variables(
    control: StepControl, layouts: Mapping[str, Layout]
) -> list[tuple[str, tuple[str, ...]]]:
    """(slave, element names) of each variable the step's error is measured on."""
    out = []
    for base in control.variables:
        for slave, layout in layouts.items():
            names = tuple(e.name for e in layout.elements if e.var.name == base)
            if names and layout.var(base).causality == "output":
                out.append((slave, names))
                break
        else:
            raise ValueError(f"{base!r} is not an output of the slaves")
    return out


class StepController:
    """Runs an execution's steps under error control (`Execution.control`), measuring the
    error on `where`: (slave, element names) per variable (`error_variables`)."""

    def __init__(self, control: StepControl, where: list[tuple[str, tuple[str, ...]]]) -> None:
        self.control = control
        self.stats = StepStats()
        self._where = where
        self._scale: np.ndarray | None = None

    def values(self, execution: Execution) -> np.ndarray:
        """The error variables now, in one vector."""
        return np.concatenate([execution.read(s, n) for s, n in self._where])

    def error(self, predicted: np.ndarray, actual: np.ndarray) -> float:
        """max_i |actual − predicted| / (atol_i + tol·|actual|) (the step's normalised error)."""
        assert self._scale is not None
        c = self.control
        atol = c.atol if c.atol > 0.0 else c.tol * self._scale
        scale = atol + c.tol * np.abs(actual)
        defect = np.abs(actual - predicted)
        # A variable that has been exactly zero all along (u of idle agents) has no scale: it
        # counts only if it moves.
        ratio = np.divide(defect, scale, out=np.where(defect > 0.0, np.inf, 0.0), where=scale > 0.0)
        return float(np.max(ratio))

    # -- rollback --------------------------------------------------------------------------------
    def _save(self, execution: Execution) -> _Checkpoint:
        return _Checkpoint(
            states={name: s.get_state() for name, s in execution.slaves.items()},
            links=[
                (
                    None if k.last is None else k.last.copy(),
                    None if k.previous is None else k.previous.copy(),
                )
                for k in execution.coupling.links
            ],
            h_previous=execution.h_previous,
        )

    def _restore(self, execution: Execution, point: _Checkpoint) -> None:
        for name, s in execution.slaves.items():
            s.set_state(point.states[name])
        for link, (last, previous) in zip(execution.coupling.links, point.links, strict=True):
            link.last = None if last is None else last.copy()
            link.previous = None if previous is None else previous.copy()
        execution.h_previous = point.h_previous

    def _free(self, execution: Execution, point: _Checkpoint) -> None:
        for name, s in execution.slaves.items():
            s.free_state(point.states[name])

    # -- the loop ----------------------------------------------------------------------------------
    def check(self, execution: Execution) -> None:
        """CoSimError unless every slave can roll back and take a variable step."""
        for name, s in execution.slaves.items():
            if not s.can_rollback:
                raise CoSimError(
                    name,
                    "step control",
                    3,
                    [
                        f"{name} cannot get and set its state (canGetAndSetFMUstate is false): "
                        "step control rolls rejected steps back; run with a fixed step"
                    ],
                )
            if not s.can_vary_step:
                raise CoSimError(
                    name,
                    "step control",
                    3,
                    [
                        f"{name} cannot take a variable communication step "
                        "(canHandleVariableCommunicationStepSize is false); run with a fixed step"
                    ],
                )

    def run(self, execution: Execution) -> None:
        """Step from t0 to the stop time; observers see each accepted step."""
        self.check(execution)
        c = self.control
        tick = execution.step_size / TICKS
        t0 = execution.start_time
        end = execution.n_steps * TICKS
        ladder = StepLadder.of(c.h_min / tick, c.h_max / tick)
        v_now = self.values(execution)
        self._scale = np.abs(v_now)
        v_before: np.ndarray | None = None  # at the end of the step before the last
        h_last = 0.0  # the last accepted step
        err_last = 1.0
        wanted = float(TICKS)  # the PI controller's step, in ticks: first one output interval
        k = 0  # ticks done
        attempts_left = 2 * math.ceil(end / ladder.smallest) + 100
        while k < end:
            n = ladder.step(wanted, k, end)
            t, h = t0 + k * tick, n * tick
            point = self._save(execution)
            while True:
                attempts_left -= 1
                if attempts_left < 0:
                    raise CoSimError(
                        "master", "step control", 3, ["too many attempts: the steps do not settle"]
                    )
                execution.attempt(t, h)
                v_new = self.values(execution)
                # The linear extrapolation of the last two step ends (the first step: held).
                slope = 0.0 if v_before is None else (v_now - v_before) / h_last
                predicted = v_now + h * slope
                self._scale = np.maximum(self._scale, np.abs(v_new))
                err = self.error(predicted, v_new) * (h / execution.step_size)
                if not math.isfinite(err):
                    err = math.inf
                if err <= 1.0 or n <= ladder.smallest:
                    break
                # Rejected: back to t, and again with a smaller step.
                self.stats.rejected += 1
                self._restore(execution, point)
                shrink = (
                    max(SHRINK_MAX, SAFETY * err ** (-1 / ORDER)) if math.isfinite(err) else 0.0
                )
                wanted = max(ladder.smallest, min(n - 1, n * shrink))
                n = ladder.step(wanted, k, end)
                t, h = t0 + k * tick, n * tick
            self._free(execution, point)
            k += n
            self.stats.accept(t, h)
            v_before, v_now, h_last = v_now, v_new, h
            execution.accept(self.stats.accepted, t0 + k * tick, h)
            # PI control of the next step, from the error the wanted step would have made
            # (the step taken may be shorter: rounded down to the ladder, or cut at the end).
            e = max(err * (wanted / n) ** ORDER, 1e-10)
            factor = SAFETY * e**-K_I * (err_last / e) ** K_P
            wanted = min(wanted * min(GROW_MAX, max(SHRINK_MAX, factor)), float(ladder.largest))
            err_last = e


@dataclass(frozen=True)
class StepLadder:
    """The step sizes, in ticks (TICKS per output interval), the controller may take: below
    the output interval TICKS/2^j, at or above it TICKS·{1, 2, 3, 4, 6, 8, 12, …}, all within
    [smallest, largest]."""

    smallest: int
    largest: int
    #: the multiples of TICKS (ascending)
    multiples: tuple[int, ...]

    @classmethod
    def of(cls, h_min: float, h_max: float) -> StepLadder:
        """The ladder within [h_min, h_max] (in ticks, h_min ≤ TICKS ≤ h_max): the smallest
        rung is the power of 2 at or above h_min."""
        smallest = min(TICKS, 1 << max(0, math.ceil(math.log2(max(h_min, 1.0)) - 1e-12)))
        top = max(1, math.floor(h_max / TICKS + 1e-9))
        multiples: list[int] = []
        j = 0
        while True:
            m = (1 << (j // 2)) * (3 if j % 2 else 2) // 2  # 1, 1·1.5… → 1, 1, 2, 3, 4, 6, …
            j += 1
            if m > top:
                break
            if not multiples or m > multiples[-1]:
                multiples.append(m)
        return cls(smallest, TICKS * multiples[-1], tuple(TICKS * m for m in multiples))

    def step(self, wanted: float, k: int, end: int) -> int:
        """The step to take at tick k towards `end`: the largest rung ≤ wanted that fits —
        below TICKS one that k is a multiple of (it ends on the grid of its size, so on the
        next output point at the latest), above it one that ends by `end`."""
        wanted = min(wanted, end - k)
        if k % TICKS == 0 and wanted >= TICKS:
            return max(m for m in self.multiples if m <= wanted)
        n = TICKS
        while n > self.smallest and (n > wanted or k % n):
            n //= 2
        return n


def resample(
    times: np.ndarray, rows: np.ndarray, grid: np.ndarray, tick: float
) -> tuple[np.ndarray, np.ndarray]:
    """The recorded rows (at accepted step ends `times`) on the output `grid`: a row where a
    step ended there, else quadratic interpolation through the three nearest step ends.
    Returns (values on the grid, 1.0 where interpolated else 0.0)."""
    out = np.empty((grid.size, rows.shape[1]))
    flag = np.zeros(grid.size)
    j = np.searchsorted(times, grid - 0.5 * tick)
    for i, (t, jj) in enumerate(zip(grid, j, strict=True)):
        if jj < times.size and abs(times[jj] - t) <= 0.5 * tick:
            out[i] = rows[jj]
            continue
        flag[i] = 1.0
        lo = int(min(max(jj - 2, 0), max(times.size - 3, 0)))
        idx = np.arange(lo, min(lo + 3, times.size))
        ts = times[idx]
        if idx.size < 3:  # too few steps yet: linear (or constant)
            out[i] = rows[idx].mean(axis=0) if idx.size == 1 else _linear(ts, rows[idx], t)
            continue
        # Lagrange weights of the three points at t.
        w = np.array(
            [
                (t - ts[1]) * (t - ts[2]) / ((ts[0] - ts[1]) * (ts[0] - ts[2])),
                (t - ts[0]) * (t - ts[2]) / ((ts[1] - ts[0]) * (ts[1] - ts[2])),
                (t - ts[0]) * (t - ts[1]) / ((ts[2] - ts[0]) * (ts[2] - ts[1])),
            ]
        )
        out[i] = w @ rows[idx]
    return out, flag


def _linear(ts: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    r = (t - ts[0]) / (ts[1] - ts[0])
    return (1.0 - r) * rows[0] + r * rows[1]
