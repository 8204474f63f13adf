"""The run summary: metrics per case, ratios to `fixed`, and the claims, all computed from the
recorded results (never typed in)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.observers import write_text_atomic
from orchestrator.runner import CaseRun, value_at

REPORT_TIMES = (0.0, 5.0, 10.0, 15.0, 20.0)

#: The cases whose agents move by a guidance law, and the law each uses.
MOBILE_CASES = {
    "mobile": "theorem1",
    "mobile_as_printed": "theorem1_as_printed",
    "corollary1": "corollary1",
    "mobile_tau_varying": "theorem1",
}


def _columns(result: np.ndarray, base: str) -> list[str]:
    return sorted(
        (c for c in result.dtype.names if c.startswith(base + "[")),
        key=lambda c: int(c[len(base) + 1 : -1]),
    )


def _num(x: float) -> float | None:
    """JSON has no NaN: missing values are null."""
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass(frozen=True)
class CaseMetrics:
    """What the summary reports of one case."""

    name: str
    description: str
    law: str
    status: str
    error: str | None
    wall_seconds: float
    t_end: float
    w_norm_at: dict[float, float]
    theta_at: dict[float, list[float]]
    int_w2: float
    int_u2: float
    mean_distance_to_centre: float

    @classmethod
    def of(cls, run: CaseRun) -> CaseMetrics:
        """Metrics of a run (NaN where the run stopped before a time)."""
        r = run.result
        t = r["time"] if r.size else np.zeros(0)
        thetas = _columns(r, "theta")
        us = _columns(r, "u")
        if r.size >= 2:
            int_w2 = float(np.trapezoid(r["w_norm"] ** 2, t))
            int_u2 = float(np.trapezoid(sum(r[c] ** 2 for c in us), t))
            half = run.case.agents["l"] / 2.0
            dist = float(np.mean([np.mean(np.abs(r[c] - half)) for c in thetas]))
        else:
            int_w2 = int_u2 = dist = math.nan
        return cls(
            name=run.case.name,
            description=run.case.description,
            law=run.case.agents["law"],
            status="ok" if run.ok else "failed",
            error=run.error,
            wall_seconds=run.wall_seconds,
            t_end=float(t[-1]) if t.size else math.nan,
            w_norm_at={tt: value_at(r, "w_norm", tt) for tt in REPORT_TIMES} if r.size else {},
            theta_at={tt: [value_at(r, c, tt) for c in thetas] for tt in REPORT_TIMES}
            if r.size
            else {},
            int_w2=int_w2,
            int_u2=int_u2,
            mean_distance_to_centre=dist,
        )


def ratios(m: CaseMetrics, ref: CaseMetrics | None) -> dict[str, float]:
    """m's ∫‖w‖², ∫|u|² and final ‖w‖ over the reference case's."""
    if ref is None:
        return {}

    def over(a: float, b: float) -> float:
        return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else math.nan

    end = max(REPORT_TIMES)
    return {
        "int_w2": over(m.int_w2, ref.int_w2),
        "int_u2": over(m.int_u2, ref.int_u2),
        "w_norm_end": over(m.w_norm_at.get(end, math.nan), ref.w_norm_at.get(end, math.nan)),
    }


def claims(metrics: dict[str, CaseMetrics]) -> dict[str, Any]:
    """Which guidance laws reproduce the paper's Fig. 3 (mobile agents beat fixed ones), and why,
    from the numbers: ∫‖w‖² and ‖w(T)‖ against `fixed`, and how close the agents keep to l/2,
    where the slowest mode sin(πx/l) peaks."""
    fixed = metrics.get("fixed")
    out: dict[str, Any] = {"reference": "fixed", "laws": {}}
    if fixed is None or fixed.status != "ok":
        out["verdict"] = "The fixed-agent case did not run, so no law can be compared with it."
        return out
    for name, law in MOBILE_CASES.items():
        m = metrics.get(name)
        if m is None or m.status != "ok":
            continue
        r = ratios(m, fixed)
        beats = r["int_w2"] < 1.0 and r["w_norm_end"] < 1.0
        out["laws"][name] = {
            "law": law,
            "beats_fixed": bool(beats),
            "int_w2_ratio": r["int_w2"],
            "w_norm_end_ratio": r["w_norm_end"],
            "mean_distance_to_centre": m.mean_distance_to_centre,
        }
    out["fixed_mean_distance_to_centre"] = fixed.mean_distance_to_centre
    out["verdict"] = verdict(out)
    return out


def verdict(c: dict[str, Any]) -> str:
    """A paragraph stating, from the computed claims, which law reproduces the paper and why."""
    laws = c["laws"]
    if "mobile" not in laws or "mobile_as_printed" not in laws:
        return "The `mobile` and `mobile_as_printed` cases are needed to decide between the signs."
    a, b = laws["mobile"], laws["mobile_as_printed"]
    d_fixed = c["fixed_mean_distance_to_centre"]

    def describe(name: str, x: dict[str, Any]) -> str:
        word = "reproduces" if x["beats_fixed"] else "does not reproduce"
        return (
            f"`{name}` (law `{x['law']}`) {word} the paper's claim that mobile agents beat fixed "
            f"ones: its ∫‖w‖² dt is {x['int_w2_ratio']:.2f}× and its ‖w(T)‖ "
            f"{x['w_norm_end_ratio']:.2f}× the fixed agents'"
        )

    lines = [describe("mobile", a) + ".", describe("mobile_as_printed", b) + "."]
    winners = [n for n, x in (("mobile", a), ("mobile_as_printed", b)) if x["beats_fixed"]]
    if len(winners) == 1:
        win, lose = (a, b) if winners == ["mobile"] else (b, a)
        lines.append(
            f"Why: on average the `{winners[0]}` agents keep {win['mean_distance_to_centre']:.3f} "
            f"from l/2, where the slowest mode sin(πx/l) peaks, against "
            f"{lose['mean_distance_to_centre']:.3f} for the other sign and {d_fixed:.3f} for the "
            "fixed agents, so their actuation reaches the mode that decays last."
        )
        if winners == ["mobile"]:
            lines.append(
                "This is also the sign the Lyapunov argument needs: d/dθ ∫ b w dx = "
                "w(θ+ε) − w(θ−ε) cancels the cross term of dV/dt; the printed sign doubles it."
            )
    elif not winners:
        lines.append("Neither sign beats the fixed agents in this run.")
    else:
        lines.append("Both signs beat the fixed agents in this run.")
    return " ".join(lines)


def summary_dict(scenario: str, engine: str, runs: list[CaseRun]) -> dict[str, Any]:
    """The JSON-able summary of a run of several cases."""
    metrics = {r.case.name: CaseMetrics.of(r) for r in runs}
    fixed = metrics.get("fixed")
    fixed = fixed if fixed is not None and fixed.status == "ok" else None
    cases = {}
    for run in runs:
        m = metrics[run.case.name]
        cases[m.name] = {
            "description": m.description,
            "law": m.law,
            "status": m.status,
            "error": m.error,
            "wall_seconds": m.wall_seconds,
            "slave_call_seconds": run.slave_call_seconds,
            "t_end": _num(m.t_end),
            "step": run.case.master.step,
            "scheme": run.case.master.scheme,
            "interpolate": run.case.master.interpolate,
            "w_norm_at": {f"{t:g}": _num(v) for t, v in m.w_norm_at.items()},
            "theta_at": {f"{t:g}": [_num(v) for v in vs] for t, vs in m.theta_at.items()},
            "int_w_norm_sq": _num(m.int_w2),
            "int_u_sq": _num(m.int_u2),
            "ratios_to_fixed": {k: _num(v) for k, v in ratios(m, fixed).items()},
        }
    c = claims(metrics)
    c["laws"] = {
        k: {kk: (_num(vv) if isinstance(vv, float) else vv) for kk, vv in v.items()}
        for k, v in c["laws"].items()
    }
    if "fixed_mean_distance_to_centre" in c:
        c["fixed_mean_distance_to_centre"] = _num(c["fixed_mean_distance_to_centre"])
    return {"scenario": scenario, "engine": engine, "cases": cases, "claims": c}


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "–" if x is None else format(x, spec)


def summary_markdown(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table plus the verdict."""
    head = (
        "| case | law | status | ‖w(0)‖ | ‖w(5)‖ | ‖w(10)‖ | ‖w(15)‖ | ‖w(20)‖ | θ(20) | "
        "∫‖w‖² dt | ∫\\|u\\|² dt | ∫‖w‖²/fixed | ∫\\|u\\|²/fixed | wall [s] |"
    )
    rows = [head, "|" + "---|" * 14]
    for name, c in summary["cases"].items():
        w = c["w_norm_at"]
        th = c["theta_at"].get("20") or []
        theta = ", ".join(_fmt(v, ".3f") for v in th) if th else "–"
        r = c["ratios_to_fixed"]
        rows.append(
            f"| `{name}` | `{c['law']}` | {c['status']} | "
            + " | ".join(_fmt(w.get(k)) for k in ("0", "5", "10", "15", "20"))
            + f" | {theta} | {_fmt(c['int_w_norm_sq'], '.5f')} | {_fmt(c['int_u_sq'], '.4f')} | "
            f"{_fmt(r.get('int_w2'), '.3f')} | {_fmt(r.get('int_u2'), '.3f')} | "
            f"{c['wall_seconds']:.1f} |"
        )
    failed = [(n, c["error"]) for n, c in summary["cases"].items() if c["status"] != "ok"]
    text = "\n".join(rows) + "\n"
    for name, err in failed:
        text += f"\n- `{name}` failed: {err}\n"
    text += f"\n{summary['claims']['verdict']}\n"
    return text


def write_summary(out_dir: Path, summary: dict[str, Any]) -> tuple[Path, Path]:
    """DIR/summary.json and DIR/summary.md, each written atomically."""
    js = out_dir / "summary.json"
    md = out_dir / "summary.md"
    write_text_atomic(js, json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    title = f"# Summary: scenario `{summary['scenario']}`, engine `{summary['engine']}`\n\n"
    write_text_atomic(md, title + summary_markdown(summary))
    return js, md
