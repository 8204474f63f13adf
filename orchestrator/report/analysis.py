"""Stability analysis of the closed loop on the plant's own P1 discretisation.

(a) Theorem 1's certificate: λ0(θ) is the smallest eigenvalue of −A1 + B(θ)ΓB*(θ), i.e. of the
    pencil (a1 S + G Γ Gᵀ, M) with G = [g(θ1) … g(θn)] the exact box loads; the condition is
    λ0² > 2 a2² + 2 a3²/(1 − η). Diffusion alone gives λ0 ≥ a1 π²/l², so when the condition holds
    with Γ = 0 it certifies nothing about the agents — this is said plainly.
(b) The frozen-position decay rate, exact for this system: with θ fixed and τ constant, a2 and
    a3 multiply the identity, so the delayed loop decouples in the M-orthogonal eigenbasis of
    Ac = −a1 S + a2 M − G Γ Gᵀ. Each eigenvalue μ gives the rightmost root
    λ = μ + W0(a3 τ e^{−μτ})/τ of λ = μ + a3 e^{−λτ}; α(θ) is the largest real part.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla
from scipy.special import lambertw

from fmus.plant.delay import ConstantDelay
from fmus.plant.space import box_load, mass_and_stiffness
from orchestrator.files import write_figure, write_text

if TYPE_CHECKING:
    from pathlib import Path

    from fmus.agents.config import AgentsConfig
    from fmus.plant.config import PlantConfig
    from orchestrator.config.scenario import Case
    from orchestrator.run.runner import CaseRun


@dataclass(frozen=True)
class Operators:
    """Dense P1 matrices of a plant configuration (analysis sizes are small)."""

    mass: np.ndarray
    stiffness: np.ndarray
    cfg: PlantConfig

    @classmethod
    def of(cls, cfg: PlantConfig) -> Operators:
        """M and S on the interior nodes of cfg's grid."""
        m, s = mass_and_stiffness(cfg.n_unknowns, cfg.dx)
        return cls(m.toarray(), s.toarray(), cfg)

    def loads(self, theta: np.ndarray) -> np.ndarray:
        """G = [g(θ1) … g(θn)], the exact box loads as columns."""
        g = np.zeros((self.cfg.n_unknowns, len(theta)))
        for i, th in enumerate(theta):
            lo, vals = box_load(float(th), self.cfg.eps, self.cfg.dx, self.cfg.n_cells)
            g[lo : lo + vals.size, i] = vals
        return g

    def feedback(self, theta: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        """G Γ Gᵀ: the discrete B(θ) Γ B*(θ)."""
        g = self.loads(theta)
        return g @ gamma @ g.T


def lambda0(ops: Operators, theta: np.ndarray, gamma: np.ndarray) -> float:
    """Smallest eigenvalue of −A1 + B(θ)ΓB*(θ) (the pencil (a1 S + GΓGᵀ, M))."""
    a = ops.cfg.a1 * ops.stiffness + ops.feedback(theta, gamma)
    return float(sla.eigh(a, ops.mass, eigvals_only=True, subset_by_index=[0, 0])[0])


def certificate_margin(cfg: PlantConfig, lam0: float) -> float:
    """λ0² − 2 a2² − 2 a3²/(1 − η): Theorem 1 holds when it is > 0."""
    eta = cfg.delay.eta
    return lam0**2 - 2.0 * cfg.a2**2 - 2.0 * cfg.a3**2 / (1.0 - eta)


def frozen_decay_rate(ops: Operators, theta: np.ndarray, gamma: np.ndarray, tau: float) -> float:
    """α(θ) = max over the eigenvalues μ of Ac of Re[μ + W0(a3 τ e^{−μτ})/τ] [1/s]."""
    cfg = ops.cfg
    ac = -cfg.a1 * ops.stiffness + cfg.a2 * ops.mass - ops.feedback(theta, gamma)
    mu = sla.eigh(ac, ops.mass, eigvals_only=True)
    return float(np.max([rightmost_root(m, cfg.a3, tau) for m in mu]))


def rightmost_root(mu: float, a3: float, tau: float) -> float:
    """Re λ of the rightmost root of λ = μ + a3 e^{−λτ}."""
    if a3 == 0.0:
        return mu
    if tau == 0.0:
        return mu + a3
    # W0(z)/τ with z = a3 τ e^{−μτ}; for large −μτ the exponent overflows: the root is then μ.
    x = -mu * tau
    if x > 700.0:
        return mu
    return float((mu + lambertw(a3 * tau * math.exp(x), 0) / tau).real)


@dataclass(frozen=True)
class Certificate:
    """Theorem 1 along a trajectory."""

    times: np.ndarray
    lambda0: np.ndarray
    margin: np.ndarray
    lambda0_without_gamma: float
    margin_without_gamma: float
    eta: float

    @property
    def holds(self) -> bool:
        """True when the margin is positive at every time."""
        return bool(np.all(self.margin > 0))

    @property
    def holds_without_gamma(self) -> bool:
        """True when diffusion alone already satisfies the condition."""
        return self.margin_without_gamma > 0

    def verdict(self) -> str:
        """The certificate in words, with the numbers."""
        lo = float(np.min(self.margin))
        text = (
            f"Theorem 1: λ0² − 2a2² − 2a3²/(1−η) (η = {self.eta:g}) is {lo:.3e} at its smallest "
            f"along the trajectory, so the condition {'holds' if self.holds else 'fails'}."
        )
        if self.holds_without_gamma:
            text += (
                f" It already holds with Γ = 0 (λ0 = {self.lambda0_without_gamma:.4g} from "
                f"diffusion alone, margin {self.margin_without_gamma:.3e}): here the condition "
                "certifies nothing about the agents or their guidance."
            )
        else:
            text += (
                f" With Γ = 0 it would fail (margin {self.margin_without_gamma:.3e}): the "
                "feedback is what the certificate rests on."
            )
        return text


def certificate_along(
    plant: PlantConfig, agents: AgentsConfig, times: np.ndarray, thetas: np.ndarray
) -> Certificate:
    """λ0(θ(t)) and the margin at each recorded time; thetas has shape (len(times), n)."""
    ops = Operators.of(plant)
    gamma = agents.gamma_matrix
    lam = np.array([lambda0(ops, th, gamma) for th in thetas])
    margins = np.array([certificate_margin(plant, x) for x in lam])
    lam_free = lambda0(ops, thetas[0], np.zeros_like(gamma))
    return Certificate(
        times, lam, margins, lam_free, certificate_margin(plant, lam_free), plant.delay.eta
    )


def decay_map(plant: PlantConfig, agents: AgentsConfig, grid: np.ndarray, tau: float) -> np.ndarray:
    """α(θ1, θ2) for two agents on grid × grid (rows θ1, columns θ2) [1/s]."""
    if agents.n_agents != 2:
        raise ValueError(f"the decay map needs two agents, not {agents.n_agents}")
    ops = Operators.of(plant)
    gamma = agents.gamma_matrix
    out = np.empty((grid.size, grid.size))
    for i, t1 in enumerate(grid):
        for j, t2 in enumerate(grid):
            out[i, j] = frozen_decay_rate(ops, np.array([t1, t2]), gamma, tau)
    return out


def draw_certificate(cert: Certificate, path: Path) -> Path:
    """λ0(θ(t)) and the margin along the trajectory, with the Γ = 0 values for reference."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5.5), dpi=110)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(cert.times, cert.lambda0, label="λ0(θ(t)) with Γ")
    ax1.axhline(cert.lambda0_without_gamma, color="0.4", ls="--", label="Γ = 0 (diffusion only)")
    ax1.set_ylabel("λ0 [1/s]")
    ax1.legend(loc="best")
    ax1.grid(alpha=0.3)
    ax2.plot(cert.times, cert.margin, label="λ0² − 2a2² − 2a3²/(1−η)")
    ax2.axhline(cert.margin_without_gamma, color="0.4", ls="--", label="Γ = 0")
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("margin [1/s²]")
    ax2.legend(loc="best")
    ax2.grid(alpha=0.3)
    fig.suptitle("Theorem 1 along the trajectory")
    fig.tight_layout()
    return write_figure(fig, path)


def draw_decay_map(
    grid: np.ndarray,
    alpha: np.ndarray,
    path: Path,
    trajectories: dict[str, np.ndarray],
    best: tuple[float, float],
) -> Path:
    """α(θ1, θ2) as a colour map, the best fixed placement, and the agents' trajectories."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.4), dpi=110)
    ax = fig.subplots()
    mesh = ax.pcolormesh(grid, grid, alpha.T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="α(θ) [1/s] (frozen positions, rightmost root)")
    for label, th in trajectories.items():
        if th.shape[0] > 1 and np.ptp(th, axis=0).max() > 0:
            ax.plot(th[:, 0], th[:, 1], lw=2, label=label)
            ax.plot(th[-1, 0], th[-1, 1], "o", ms=4, color=ax.lines[-1].get_color())
        else:
            ax.plot(th[0, 0], th[0, 1], "s", ms=7, mfc="none", mew=2, label=label)
    ax.plot(*best, "*", ms=14, color="red", label=f"best fixed ({best[0]:.3f}, {best[1]:.3f})")
    ax.set_xlabel("θ1 [m]")
    ax.set_ylabel("θ2 [m]")
    ax.set_title("Decay rate of the frozen-position closed loop")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return write_figure(fig, path)


def analyze_case(
    case: Case,
    thetas_run: CaseRun,
    out_dir: Path,
    grid_points: int = 25,
) -> dict[str, Any]:
    """Certificate along the run's trajectory and, for two agents, the decay map; writes
    DIR/analysis.json and the two figures; returns the JSON-able report."""
    n = case.master.n_agents
    plant, agents = case.plant_config, case.agents_config
    r = thetas_run.result
    cols = [f"theta[{i + 1}]" for i in range(n)]
    stride = max(1, r.size // 200)
    times = r["time"][::stride]
    thetas = np.column_stack([r[c][::stride] for c in cols])
    cert = certificate_along(plant, agents, times, thetas)
    out_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "case": case.name,
        "law": case.agents["law"],
        "certificate": {
            "eta": cert.eta,
            "lambda0_min": float(cert.lambda0.min()),
            "lambda0_max": float(cert.lambda0.max()),
            "margin_min": float(cert.margin.min()),
            "holds": cert.holds,
            "lambda0_without_gamma": cert.lambda0_without_gamma,
            "margin_without_gamma": cert.margin_without_gamma,
            "holds_without_gamma": cert.holds_without_gamma,
            "verdict": cert.verdict(),
        },
        "figures": [str(draw_certificate(cert, out_dir / "certificate.png"))],
    }
    tau = plant.delay.tau_max if isinstance(plant.delay, ConstantDelay) else None
    ops = Operators.of(plant)
    theta0 = np.asarray(agents.theta0)
    if tau is None:
        report["decay"] = {"note": "the frozen-position rate needs a constant delay"}
    else:
        report["decay"] = {
            "tau": tau,
            "alpha_at_theta0": frozen_decay_rate(ops, theta0, agents.gamma_matrix, tau),
        }
        if n == 2:
            grid = np.linspace(plant.eps, plant.l - plant.eps, grid_points)
            alpha = decay_map(plant, agents, grid, tau)
            i, j = np.unravel_index(int(np.argmin(alpha)), alpha.shape)
            best = (float(grid[i]), float(grid[j]))
            report["decay"].update(
                {
                    "grid": grid.tolist(),
                    "alpha": alpha.tolist(),
                    "best_fixed_placement": list(best),
                    "alpha_best": float(alpha[i, j]),
                }
            )
            trajectories = {
                f"{case.name} ({case.agents['law']})": thetas,
                "fixed at θ0": theta0[None, :],
            }
            report["figures"].append(
                str(draw_decay_map(grid, alpha, out_dir / "decay_map.png", trajectories, best))
            )
    write_text(out_dir / "analysis.json", json.dumps(report, indent=2) + "\n")
    return report
