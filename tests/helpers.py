"""Helpers shared by the tests: convergence orders, an independent scalar DDE solve, the CLI."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

#: The project's folder, and the paper's scenario file.
ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
#: The paper scenario's cases, in the file's order.
PAPER_CASES = (
    "uncontrolled",
    "fixed",
    "mobile",
    "mobile_as_printed",
    "corollary1",
    "mobile_tau_varying",
)


def paper_until(stop_time: float) -> str:
    """The paper's scenario text, ending at stop_time instead of 20."""
    text = PAPER.read_text()
    assert "stop_time = 20.0" in text, "the paper scenario no longer ends at 20"
    return text.replace("stop_time = 20.0", f"stop_time = {stop_time}")


def observed_order(errors: list[float], ratio: float = 2.0) -> list[float]:
    """log_ratio(e_k / e_{k+1}) for successive refinements by `ratio`."""
    return [math.log(a / b, ratio) for a, b in itertools.pairwise(errors)]


def scalar_dde(
    mu: float, a3: float, tau, phi, t_end: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Independent solve of q' = mu q + a3 q(t − τ(t)), q = phi on t ≤ 0, by RK4 on a fine grid."""
    n = round(t_end / dt)
    ts = np.arange(n + 1) * dt
    q = np.zeros(n + 1)
    q[0] = phi(0.0)

    def past(s: float, k: int) -> float:
        if s <= 0.0:
            return phi(s)
        # cubic Hermite would be overkill: dt is tiny and the history is smooth.
        j = min(int(s / dt), k - 1) if k > 0 else 0
        j = max(j, 0)
        r = (s - ts[j]) / dt
        return (1 - r) * q[j] + r * q[j + 1] if j + 1 <= k else q[j]

    def rhs(s: float, qs: float, k: int) -> float:
        return mu * qs + a3 * past(s - tau(s), k)

    for k in range(n):
        t = ts[k]
        k1 = rhs(t, q[k], k)
        k2 = rhs(t + dt / 2, q[k] + dt / 2 * k1, k)
        k3 = rhs(t + dt / 2, q[k] + dt / 2 * k2, k)
        k4 = rhs(t + dt, q[k] + dt * k3, k)
        q[k + 1] = q[k] + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ts, q


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run `dps-cosim ARGS` (as python -m orchestrator.cli) in cwd and capture its output."""
    return subprocess.run(
        [sys.executable, "-m", "orchestrator.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def run_direct(scenario: Path, *options: str, cwd: Path) -> subprocess.CompletedProcess:
    """`dps-cosim run SCENARIO --engine direct OPTIONS` in cwd (see cli)."""
    return cli("run", str(scenario), "--engine", "direct", *options, cwd=cwd)
