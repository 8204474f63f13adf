"""DIR/manifest.csv: one row per run of a sweep, rewritten atomically after every run."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from orchestrator.config.sweep import format_value
from orchestrator.files import write_text

if TYPE_CHECKING:
    from pathlib import Path

    from orchestrator.sweep.design import Sample
    from orchestrator.sweep.worker import Outcome

METRICS = ("w_norm_end", "int_w2", "int_u2", "t_end", "wall_seconds")
STATUSES = ("ok", "failed", "pending")


@dataclass
class Row:
    """A run's line of the manifest: its values, how it ended and its metrics."""

    run_id: str
    index: int
    values: dict[str, Any]
    status: str = "pending"
    error: str | None = None
    metrics: dict[str, float] = field(default_factory=lambda: dict.fromkeys(METRICS, math.nan))
    worker: str = ""

    @classmethod
    def of(cls, sample: Sample) -> Row:
        """A pending row, or a failed one when the sample's values do not resolve."""
        row = cls(sample.run_id, sample.index, dict(sample.values))
        if sample.error is not None:
            row.status, row.error = "failed", sample.error
        return row

    def record(self, outcome: Outcome) -> None:
        """Take a worker's outcome."""
        self.status, self.error, self.worker = outcome.status, outcome.error, outcome.worker
        self.metrics = {k: float(getattr(outcome, k)) for k in METRICS}


def columns(params: list[str]) -> list[str]:
    """run_id, every swept parameter, status, the metrics, the worker and the error."""
    return ["run_id", *params, "status", *METRICS, "worker", "error"]


def write_manifest(path: Path, params: list[str], rows: list[Row]) -> None:
    """Write the manifest atomically (temporary name, then rename)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns(params))
    for r in rows:
        w.writerow(
            [
                r.run_id,
                *(format_value(r.values[p]) for p in params),
                r.status,
                *(repr(r.metrics[k]) for k in METRICS),
                r.worker,
                r.error or "",
            ]
        )
    write_text(path, buf.getvalue())


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def read_manifest(path: Path) -> dict[str, dict[str, Any]]:
    """{run_id: {"status", "error", "worker", "metrics"}} of an existing manifest ({} if none)."""
    if not path.is_file():
        return {}
    out: dict[str, dict[str, Any]] = {}
    with path.open(newline="", encoding="utf-8") as fh:
        for rec in csv.DictReader(fh):
            if not rec.get("run_id"):
                continue
            out[rec["run_id"]] = {
                "status": rec.get("status", ""),
                "error": rec.get("error") or None,
                "worker": rec.get("worker") or "",
                "metrics": {k: _float(rec.get(k)) for k in METRICS},
            }
    return out
