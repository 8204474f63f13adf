"""The run summary: metrics per case, ratios to the reference case, and the claims, all computed
from the recorded results (never typed in). Which case is the reference and which two the
verdict compares is the scenario's [report] table (`Report`)."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fmus.agents.config import MOBILE_LAWS
from fmus.common import names
from orchestrator.config.report import Report
from orchestrator.files import write_text
from orchestrator.run.runner import CaseRun, value_at

if TYPE_CHECKING:
    from pathlib import Path


def _columns(result: np.ndarray, base: str) -> list[str]:
    fields = result.dtype.names or ()
    return sorted((c for c in fields if c.startswith(base + "[")), key=names.sort_key)


def _num(x: float | None) -> float | None:
    """JSON has no NaN: missing values are null."""
    return None if x is None or not math.isfinite(x) else float(x)


def report_times(report: Report, run: CaseRun) -> tuple[float, ...]:
    """The times the summary reports: the report's, else the case's start and stop."""
    if report.times:
        return tuple(float(t) for t in report.times)
    return (run.case.master.start_time, run.case.master.stop_time)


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
    def of(cls, run: CaseRun, times: tuple[float, ...] = ()) -> CaseMetrics:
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
            w_norm_at={tt: value_at(r, "w_norm", tt) for tt in times} if r.size else {},
            theta_at={tt: [value_at(r, c, tt) for c in thetas] for tt in times} if r.size else {},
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

    end = max(m.w_norm_at) if m.w_norm_at else math.nan
    return {
        "int_w2": over(m.int_w2, ref.int_w2),
        "int_u2": over(m.int_u2, ref.int_u2),
        "w_norm_end": over(m.w_norm_at.get(end, math.nan), ref.w_norm_at.get(end, math.nan)),
    }


def claims(metrics: dict[str, CaseMetrics], report: Report) -> dict[str, Any]:
    """Which guidance laws beat the reference case (for the paper: mobile agents beat fixed
    ones, its Fig. 3), and why, from the numbers: ∫‖w‖² and ‖w(T)‖ against the reference,
    and how close the agents keep to l/2, where the slowest mode sin(πx/l) peaks."""
    name = report.reference
    ref = metrics.get(name) if name else None
    out: dict[str, Any] = {"reference": name, "laws": {}}
    if ref is None or ref.status != "ok":
        out["verdict"] = (
            f"The reference case {name!r} did not run, so no law can be compared with it."
            if name
            else "The scenario names no reference case ([report] reference)."
        )
        return out
    for case, m in metrics.items():
        if m.status != "ok" or m.law not in MOBILE_LAWS:
            continue
        r = ratios(m, ref)
        beats = r["int_w2"] < 1.0 and r["w_norm_end"] < 1.0
        out["laws"][case] = {
            "law": m.law,
            "beats_fixed": bool(beats),
            "int_w2_ratio": r["int_w2"],
            "w_norm_end_ratio": r["w_norm_end"],
            "mean_distance_to_centre": m.mean_distance_to_centre,
        }
    out["fixed_mean_distance_to_centre"] = ref.mean_distance_to_centre
    out["verdict"] = verdict(out, report)
    return out


def verdict(c: dict[str, Any], report: Report) -> str:
    """A paragraph stating, from the computed claims, which law reproduces the paper and why."""
    laws = c["laws"]
    pair = tuple(report.compare)
    if len(pair) != 2 or not all(p in laws for p in pair):
        shown = " and ".join(f"`{p}`" for p in pair) or "two cases ([report] compare)"
        return f"The {shown} cases are needed to decide between the signs."
    a, b = laws[pair[0]], laws[pair[1]]
    d_ref = c["fixed_mean_distance_to_centre"]

    def describe(name: str, x: dict[str, Any]) -> str:
        word = "reproduces" if x["beats_fixed"] else "does not reproduce"
        return (
            f"`{name}` (law `{x['law']}`) {word} the paper's claim that mobile agents beat fixed "
            f"ones: its ∫‖w‖² dt is {x['int_w2_ratio']:.2f}× and its ‖w(T)‖ "
            f"{x['w_norm_end_ratio']:.2f}× the fixed agents'"
        )

    lines = [describe(pair[0], a) + ".", describe(pair[1], b) + "."]
    winners = [n for n, x in ((pair[0], a), (pair[1], b)) if x["beats_fixed"]]
    if len(winners) == 1:
        win, lose = (a, b) if winners == [pair[0]] else (b, a)
        lines.append(
            f"Why: on average the `{winners[0]}` agents keep {win['mean_distance_to_centre']:.3f} "
            f"from l/2, where the slowest mode sin(πx/l) peaks, against "
            f"{lose['mean_distance_to_centre']:.3f} for the other sign and {d_ref:.3f} for the "
            "fixed agents, so their actuation reaches the mode that decays last."
        )
        if win["law"] == "theorem1":
            lines.append(
                "This is also the sign the Lyapunov argument needs: d/dθ ∫ b w dx = "
                "w(θ+ε) − w(θ−ε) cancels the cross term of dV/dt; the printed sign doubles it."
            )
    elif not winners:
        lines.append("Neither sign beats the fixed agents in this run.")
    else:
        lines.append("Both signs beat the fixed agents in this run.")
    return " ".join(lines)


def summary_dict(
    scenario: str, engine: str, runs: list[CaseRun], report: Report | None = None
) -> dict[str, Any]:
    """The JSON-able summary of a run of several cases."""
    report = Report.of(report)
    metrics = {r.case.name: CaseMetrics.of(r, report_times(report, r)) for r in runs}
    ref = metrics.get(report.reference) if report.reference else None
    ref = ref if ref is not None and ref.status == "ok" else None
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
            "step_control": (
                None
                if run.case.master.step_control is None
                else dataclasses.asdict(run.case.master.step_control)
            ),
            **run.steps.summary(),
            "w_norm_at": {f"{t:g}": _num(v) for t, v in m.w_norm_at.items()},
            "theta_at": {f"{t:g}": [_num(v) for v in vs] for t, vs in m.theta_at.items()},
            "int_w_norm_sq": _num(m.int_w2),
            "int_u_sq": _num(m.int_u2),
            "ratios_to_fixed": {k: _num(v) for k, v in ratios(m, ref).items()},
        }
    c = claims(metrics, report)
    c["laws"] = {
        k: {kk: (_num(vv) if isinstance(vv, float) else vv) for kk, vv in v.items()}
        for k, v in c["laws"].items()
    }
    if "fixed_mean_distance_to_centre" in c:
        c["fixed_mean_distance_to_centre"] = _num(c["fixed_mean_distance_to_centre"])
    return {
        "scenario": scenario,
        "engine": engine,
        "cases": cases,
        "claims": c,
        "report": report.model_dump(mode="json"),
    }


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "–" if x is None else format(x, spec)


def report_columns(summary: dict[str, Any]) -> tuple[list[str], str]:
    """(the report times as the summary keys them, the reference case's name): what the
    summary's tables head their columns with."""
    first: dict[str, Any] = next(iter(summary["cases"].values()), {})
    return list(first.get("w_norm_at", {})), summary["claims"].get("reference") or "reference"


def summary_markdown(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table plus the verdict."""
    times, ref = report_columns(summary)
    head = (
        "| case | law | status | "
        + " | ".join(f"‖w({t})‖" for t in times)
        + f" | θ({times[-1] if times else 'T'}) | ∫‖w‖² dt | ∫\\|u\\|² dt | ∫‖w‖²/{ref} | "
        f"∫\\|u\\|²/{ref} | wall [s] |"
    )
    rows = [head, "|" + "---|" * (len(times) + 9)]
    for name, c in summary["cases"].items():
        w = c["w_norm_at"]
        th = c["theta_at"].get(times[-1]) if times else None
        theta = ", ".join(_fmt(v, ".3f") for v in th) if th else "–"
        r = c["ratios_to_fixed"]
        rows.append(
            f"| `{name}` | `{c['law']}` | {c['status']} | "
            + " | ".join(_fmt(w.get(k)) for k in times)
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
    write_text(js, json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    title = f"# Summary: scenario `{summary['scenario']}`, engine `{summary['engine']}`\n\n"
    write_text(md, title + summary_markdown(summary))
    return js, md
