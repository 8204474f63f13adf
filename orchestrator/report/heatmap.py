"""DIR/heatmap.png: a cost over two swept parameters, with the best run marked.

Factorial designs draw one cell per pair of values, one panel per combination of the other
swept parameters (up to MAX_PANELS panels, sharing one colour scale; beyond that each cell
shows the lowest cost over the other parameters). Latin hypercube designs bin the two axes
into about √N × √N cells, show the lowest cost in each and the samples themselves as dots.
Failed runs are grey cells marked "failed". Only Figure objects on an Agg canvas are used.
"""

from __future__ import annotations

import itertools
import math
import textwrap
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from orchestrator.config.sweep import COSTS, Param, format_value, short_value
from orchestrator.files import write_figure

if TYPE_CHECKING:
    from pathlib import Path

    from orchestrator.sweep.design import Sweep
    from orchestrator.sweep.manifest import Row

MAX_PANELS = 6
MAX_ANNOTATED_CELLS = 150
DPI = 120


def heatmap_axes(sweep: Sweep) -> tuple[str, ...]:
    """The file's `heatmap` axes, else the first two numeric swept parameters (then strings)."""
    if sweep.heatmap:
        return sweep.heatmap
    scalars = [p for p in sweep.params if p.scalar]
    ordered = [p.path for p in scalars if p.numeric] + [p.path for p in scalars if not p.numeric]
    return tuple(ordered[:2])


def best_row(rows: list[Row], cost: str) -> Row | None:
    """The ok run of lowest cost (the first in design order on a tie), or None."""
    ok = [r for r in rows if r.status == "ok" and math.isfinite(r.metrics[cost])]
    return min(ok, key=lambda r: (r.metrics[cost], r.index)) if ok else None


def _levels(p: Param) -> list:
    return sorted(p.values) if p.numeric else list(p.values)


def _cmap():
    return colormaps["viridis"].with_extremes(bad="0.85")


def _norm(values: list[float]) -> Normalize:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return Normalize(0.0, 1.0)
    lo, hi = min(finite), max(finite)
    if lo == hi:
        lo, hi = lo - 0.5 * abs(lo or 1.0), hi + 0.5 * abs(hi or 1.0)
    return Normalize(lo, hi)


def _describe(row: Row, cost: str, width: int) -> str:
    values = ", ".join(f"{k} = {short_value(v)}" for k, v in row.values.items())
    head = f"red box: lowest {COSTS[cost]} = {row.metrics[cost]:.4g}, run {row.run_id}"
    return head + "\n" + textwrap.fill(values, width=width)


def _mark(ax, xi: float, yi: float, w: float = 1.0, h: float = 1.0) -> None:
    ax.add_patch(
        Rectangle(
            (xi - w / 2, yi - h / 2), w, h, fill=False, edgecolor="red", linewidth=2.8, zorder=5
        )
    )


def _factorial(fig: Figure, sweep: Sweep, rows: list[Row], cost: str, axes: tuple[str, ...]):
    xp = sweep.param(axes[0])
    yp = sweep.param(axes[1]) if len(axes) > 1 else None
    xs = [format_value(v) for v in _levels(xp)]
    ys = [format_value(v) for v in _levels(yp)] if yp else [""]
    others = [p for p in sweep.params if p.path not in axes and len(p.values) > 1]
    combos = [
        tuple(format_value(v) for v in c) for c in itertools.product(*(p.values for p in others))
    ]
    aggregate = len(combos) > MAX_PANELS
    if aggregate or not others:
        titles = [f"lowest over {', '.join(p.path for p in others)}"] if others else [""]
        combos = [()]
    else:
        titles = [
            ", ".join(f"{p.path} = {v}" for p, v in zip(others, c, strict=True)) for c in combos
        ]
    grids = [np.full((len(ys), len(xs)), np.nan) for _ in combos]
    failed = [np.zeros((len(ys), len(xs)), dtype=int) for _ in combos]
    seen = [np.zeros((len(ys), len(xs)), dtype=int) for _ in combos]
    where: dict[str, tuple[int, int, int]] = {}
    for r in rows:
        xi = xs.index(format_value(r.values[xp.path]))
        yi = ys.index(format_value(r.values[yp.path])) if yp else 0
        k = (
            0
            if len(combos) == 1
            else combos.index(tuple(format_value(r.values[p.path]) for p in others))
        )
        where[r.run_id] = (k, xi, yi)
        if r.status == "failed":
            failed[k][yi, xi] += 1
        if r.status != "pending":
            seen[k][yi, xi] += 1
        v = r.metrics[cost] if r.status == "ok" else math.nan
        if math.isfinite(v):
            g = grids[k]
            g[yi, xi] = v if math.isnan(g[yi, xi]) else min(g[yi, xi], v)
    norm = _norm([v for g in grids for v in g.ravel()])
    cmap = _cmap()
    ncols = min(3, len(combos))
    nrows = math.ceil(len(combos) / ncols)
    w = max(3.6, 0.62 * len(xs) + 1.8)
    h = max(3.0, 0.48 * len(ys) + 1.6)
    fig.set_size_inches(min(ncols * w + 1.2, 20), min(nrows * h + 1.0, 16))
    axs = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    image = None
    for k, ax in enumerate(axs):
        if k >= len(combos):
            ax.set_visible(False)
            continue
        g = grids[k]
        image = ax.imshow(
            np.ma.masked_invalid(g), cmap=cmap, norm=norm, origin="lower", aspect="auto"
        )
        ax.set_xticks(range(len(xs)), xs, rotation=45 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), ys)
        ax.set_xlabel(xp.path)
        if yp:
            ax.set_ylabel(yp.path)
        ax.set_title(titles[k], fontsize=9)
        if len(xs) * len(ys) <= MAX_ANNOTATED_CELLS:
            for yi, xi in itertools.product(range(len(ys)), range(len(xs))):
                v = g[yi, xi]
                if math.isfinite(v):
                    text, colour = f"{v:.3g}", "white" if norm(v) < 0.55 else "black"
                elif failed[k][yi, xi]:
                    text, colour = "failed", "tab:red"
                else:
                    text, colour = ("–" if not seen[k][yi, xi] else ""), "0.3"
                ax.text(xi, yi, text, ha="center", va="center", fontsize=7.5, color=colour)
    best = best_row(rows, cost)
    if best is not None:
        k, xi, yi = where[best.run_id]
        _mark(axs[k], xi, yi)
    return image, axs[: len(combos)], best


def _lhs(fig: Figure, sweep: Sweep, rows: list[Row], cost: str, axes: tuple[str, ...]):
    xp = sweep.param(axes[0])
    yp = sweep.param(axes[1]) if len(axes) > 1 else None
    nb = int(min(20, max(2, round(math.sqrt(len(rows))))))
    xlo, xhi = (float(v) for v in xp.values)
    ylo, yhi = (float(v) for v in yp.values) if yp else (0.0, 1.0)
    nby = nb if yp else 1
    grid = np.full((nby, nb), np.nan)

    def cell(r: Row) -> tuple[int, int, float, float]:
        x = float(r.values[xp.path])
        y = float(r.values[yp.path]) if yp else 0.5
        xi = min(nb - 1, int((x - xlo) / (xhi - xlo) * nb))
        yi = min(nby - 1, int((y - ylo) / (yhi - ylo) * nby))
        return xi, yi, x, y

    for r in rows:
        v = r.metrics[cost] if r.status == "ok" else math.nan
        if math.isfinite(v):
            xi, yi, _, _ = cell(r)
            grid[yi, xi] = v if math.isnan(grid[yi, xi]) else min(grid[yi, xi], v)
    # The dots show every sample, so the scale spans them all, not only the bins' minima.
    norm = _norm([r.metrics[cost] for r in rows if r.status == "ok"])
    fig.set_size_inches(6.8, 5.2 if yp else 2.8)
    ax = fig.subplots()
    image = ax.imshow(
        np.ma.masked_invalid(grid),
        cmap=_cmap(),
        norm=norm,
        origin="lower",
        aspect="auto",
        extent=(xlo, xhi, ylo, yhi),
    )
    ok = [r for r in rows if r.status == "ok" and math.isfinite(r.metrics[cost])]
    bad = [r for r in rows if r.status == "failed"]
    if ok:
        pts = np.array([cell(r)[2:] for r in ok])
        ax.scatter(
            pts[:, 0],
            pts[:, 1],
            c=[r.metrics[cost] for r in ok],
            cmap=_cmap(),
            norm=norm,
            edgecolors="black",
            linewidths=0.6,
            s=26,
            zorder=3,
        )
    if bad:
        pts = np.array([cell(r)[2:] for r in bad])
        ax.scatter(
            pts[:, 0], pts[:, 1], marker="x", color="tab:red", s=30, zorder=3, label="failed"
        )
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(xp.path)
    if yp:
        ax.set_ylabel(yp.path)
    else:
        ax.set_yticks([])
    ax.set_title(f"{len(rows)} Latin hypercube samples; cells: lowest cost in the bin", fontsize=9)
    best = best_row(rows, cost)
    if best is not None:
        xi, yi, x, y = cell(best)
        dx, dy = (xhi - xlo) / nb, (yhi - ylo) / nby
        _mark(ax, xlo + (xi + 0.5) * dx, ylo + (yi + 0.5) * dy, dx, dy)
        ax.plot(x, y, marker="*", color="red", markeredgecolor="white", markersize=15, zorder=6)
    return image, [ax], best


def draw_heatmap(sweep: Sweep, rows: list[Row], cost: str, path: Path) -> Path | None:
    """Write the heat map of `cost` to `path`; None when no parameter can be an axis."""
    axes = heatmap_axes(sweep)
    if not axes:
        return None
    fig = Figure(dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    draw = _lhs if sweep.design == "lhs" else _factorial
    image, axs, best = draw(fig, sweep, rows, cost, axes)
    if image is not None:
        fig.colorbar(image, ax=list(axs), label=COSTS[cost], shrink=0.9)
    width = max(40, int(fig.get_size_inches()[0] * 13))
    subtitle = _describe(best, cost, width) if best is not None else "no run succeeded"
    fig.suptitle(f"sweep {sweep.name}: {COSTS[cost]}\n{subtitle}", fontsize=9.5)
    return write_figure(fig, path, dpi=DPI)
