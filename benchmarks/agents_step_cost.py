"""Agents cost per communication step at n = 2 and n = 64 agents (the mobile law), in one run.

The paper's closed loop with both numerics cores in-process (no master, no FMI): the plant at
its default resolution, n agents spread evenly on [0.2, 0.8] with the paper's Γ pattern (20 on
the diagonal, 10 beside it), law `theorem1`, Gauss–Seidel order with the readings ramped over
each step as the master does with input derivatives. It prints, per n, the agents core's time
per step (AgentsCore.outputs + .step, in µs), the plant core's (PlantCore.step + .outputs) and
their sum, and the ratios 64 / 2 (the issue's target for the whole loop: ≤ 3). Each time is the
best of several blocks of steps. Usage:
.venv/bin/python benchmarks/agents_step_cost.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from fmus.agents.config import AgentsConfig, paper_gamma
from fmus.agents.core import AgentsCore
from fmus.common.paper import paper_positions
from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore

H = 0.01
SIZES = (2, 64)


def cores(n: int) -> tuple[PlantCore, AgentsCore]:
    """The paper's plant and n mobile agents (per-agent values as in the paper)."""
    agents = AgentsConfig(
        n_agents=n,
        law="theorem1",
        m=(1.0,) * n,
        k=(0.002,) * n,
        d=(0.5,) * n,
        r=(20.0,) * n,
        theta0=tuple(paper_positions(n)),
        theta_dot0=(0.0,) * n,
        gamma=paper_gamma(n),
    )
    return PlantCore(PlantConfig(n_agents=n)), AgentsCore(agents)


def time_loop(n: int, steps: int, repeats: int) -> tuple[float, float, float]:
    """(agents, plant, theta spread) per step [s], the best block of each."""
    plant, agents = cores(n)
    out = plant.outputs()
    a = agents.outputs(out.y, out.w_minus, out.w_plus)
    last_u = a.u
    state = {"k": 0, "out": out, "a": a, "u": last_u}
    best_a = best_p = math.inf

    def step() -> tuple[float, float]:
        k, out, a = state["k"], state["out"], state["a"]
        t0 = time.perf_counter()
        plant.step(k * H, H, a.theta, a.theta_dot, a.u, (a.u - state["u"]) / H)
        new = plant.outputs()
        t1 = time.perf_counter()
        rates = tuple(
            (q - p) / H
            for p, q in zip(
                (out.y, out.w_minus, out.w_plus), (new.y, new.w_minus, new.w_plus), strict=True
            )
        )
        agents.step(H, out.y, out.w_minus, out.w_plus, rates)
        nxt = agents.outputs(new.y, new.w_minus, new.w_plus)
        t2 = time.perf_counter()
        state.update(k=k + 1, out=new, a=nxt, u=a.u)
        return t2 - t1, t1 - t0

    for _ in range(round(2.0 / H) + 5):  # past the delay's start-up and the history's wrap
        step()
    for _ in range(repeats):
        ta = tp = 0.0
        for _ in range(steps):
            da, dp = step()
            ta += da
            tp += dp
        best_a, best_p = min(best_a, ta / steps), min(best_p, tp / steps)
    return best_a, best_p, float(np.ptp(agents.theta))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rows = {n: time_loop(n, args.steps, args.repeats) for n in SIZES}
    print(
        f"cost per communication step, h = {H} s, law theorem1, plant n_cells = "
        f"{PlantConfig().n_cells}, dt_max = {PlantConfig().dt_max} s (in-process cores, no FMI)"
    )
    print(f"{'agents':>7} {'agents µs':>10} {'plant µs':>9} {'both µs':>9}")
    for n, (ta, tp, _) in rows.items():
        print(f"{n:>7} {ta * 1e6:>10.1f} {tp * 1e6:>9.1f} {(ta + tp) * 1e6:>9.1f}")
    (a2, p2, _), (a64, p64, _) = rows[2], rows[64]
    print(
        f"64 / 2 agents: agents core {a64 / a2:.2f}, plant core {p64 / p2:.2f}, both "
        f"{(a64 + p64) / (a2 + p2):.2f} (target for the whole loop: ≤ 3)"
    )


if __name__ == "__main__":
    main()
