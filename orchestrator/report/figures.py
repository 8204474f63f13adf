"""Draw a run's figures — for the paper's scenario its Figs. 1–5 — and an agents' GIF from a run
directory of `results.csv` files.

A run directory holds one folder per case, ``RUN/<case>/results.csv``, written by
`fmpy.util.write_csv` with the columns ``time, y[i], w_minus[i], w_plus[i], w_norm,
w_profile[k], theta[i], theta_dot[i], u[i], f[i]``. Which cases each figure draws, their
labels and styles come from the scenario's [report] table (`Report`, scenarios/paper.toml);
without one every case's ‖w(t)‖ is drawn. Missing or unreadable cases are skipped;
`draw_figures` returns the figures it actually wrote.

Only `matplotlib.figure.Figure` objects with an Agg canvas are used, never pyplot, so the
functions are safe to call repeatedly and from non-GUI processes.
"""

from __future__ import annotations

import json
import logging
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import PIL.Image
from fmpy.util import read_csv
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator
from matplotlib.transforms import blended_transform_factory

from fmus.common import names
from orchestrator.config.report import Report
from orchestrator.files import atomic_path, remove_stale, write_figure

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    from matplotlib.axes import Axes

log = logging.getLogger(__name__)

DPI = 120
MAX_SURFACE_TIMES = 150
MAX_SURFACE_POINTS = 81
GIF_FRAMES = 90
GIF_FPS = 15
GIF_NAME = "agents.gif"
AGENT_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:olive")
TIME_COLOURS = ("black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def load_case(run_dir: Path, case: str) -> np.ndarray | None:
    """Return the structured results array of one case, or None when it is missing or unreadable."""
    path = Path(run_dir) / case / "results.csv"
    if not path.is_file():
        return None
    try:
        results = read_csv(path)
    except (OSError, ValueError, IndexError, UnicodeDecodeError) as exc:
        log.warning("skipping case %s: cannot read %s: %s", case, path, exc)
        return None
    if results.dtype.names is None or "time" not in results.dtype.names or len(results) == 0:
        log.warning("skipping case %s: %s has no time column or no rows", case, path)
        return None
    return results


def indexed_columns(results: np.ndarray, base: str) -> np.ndarray | None:
    """Stack the 1-based columns ``base[1]``, ``base[2]``, … into a (rows, count) array, or None."""
    found: dict[int, str] = {}
    for name in results.dtype.names or ():
        try:
            got, index = names.split(name)
        except names.BadNameError:
            continue
        if got == base and len(index) == 1:
            found[index[0]] = name
    if not found:
        return None
    columns = [found[k] for k in sorted(found)]
    return np.column_stack([np.asarray(results[c], dtype=float) for c in columns])


def nearest_rows(results: np.ndarray, times: Sequence[float]) -> list[int]:
    """Return the distinct row indices whose time is nearest to each requested time, in order."""
    t = np.asarray(results["time"], dtype=float)
    rows: list[int] = []
    for target in times:
        row = int(np.argmin(np.abs(t - target)))
        if row not in rows:
            rows.append(row)
    return rows


def profile_grid(results: np.ndarray, l: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Return x (K+2 points incl. the Dirichlet ends) and w (rows, K+2) with zero boundaries."""
    inner = indexed_columns(results, "w_profile")
    if inner is None:
        return None
    k = inner.shape[1]
    x = np.arange(k + 2) * l / (k + 1)
    zeros = np.zeros((inner.shape[0], 1))
    return x, np.hstack([zeros, inner, zeros])


def _subsample(count: int, limit: int) -> np.ndarray:
    """Return at most `limit` evenly spaced indices of range(count), always keeping both ends."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(int))


def _new_figure(width: float, height: float) -> Figure:
    """Create a pyplot-free figure attached to an Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    """Write the figure as PNG, atomically, and return its path."""
    return write_figure(fig, path, dpi=DPI)


def surface_azimuth(results: np.ndarray, l: float) -> float:
    """Return a view azimuth that puts the side of Ω where |w| is larger at the back."""
    grid = profile_grid(results, l)
    if grid is None:
        return 35.0
    x, w = grid
    weight = np.nansum(np.abs(w), axis=0)
    total = float(weight.sum())
    centroid = float((x * weight).sum() / total) if total > 0 else 0.5 * l
    return -35.0 if centroid > 0.55 * l else 35.0


def draw_surface(
    results: np.ndarray, path: Path, title: str, l: float, azim: float | None = None
) -> Path | None:
    """Draw w(t, x) as a 3-D surface (t and x on the ground axes); None without a profile."""
    grid = profile_grid(results, l)
    if grid is None or len(results) < 2:
        return None
    x, w = grid
    t = np.asarray(results["time"], dtype=float)
    rows = _subsample(len(t), MAX_SURFACE_TIMES)
    cols = _subsample(len(x), MAX_SURFACE_POINTS)
    tt, xx = np.meshgrid(t[rows], x[cols], indexing="ij")
    ww = w[np.ix_(rows, cols)]

    fig = _new_figure(7.0, 5.2)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(
        tt,
        xx,
        ww,
        cmap="viridis",
        linewidth=0,
        antialiased=False,
        rcount=len(rows),
        ccount=len(cols),
    )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("x [m]")
    ax.zaxis.set_rotate_label(False)
    ax.set_zlabel("w(t, x)", rotation=90)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(0.0, l)
    ax.view_init(elev=28, azim=surface_azimuth(results, l) if azim is None else azim)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.zaxis.set_major_locator(MaxNLocator(5))
    ax.set_box_aspect(None, zoom=0.9)
    ax.set_title(title)
    return _save(fig, path)


def _draw_surface_at(
    results: np.ndarray, path: Path, *, title: str, l: float, azim: float
) -> Path | None:
    return draw_surface(results, path, title, l, azim)


def draw_norms(cases: dict[str, np.ndarray], path: Path, report: Report) -> Path | None:
    """Draw ‖w(t)‖ against t for every case the report gives a colour (every case when none
    has one) that has a w_norm column; None if there is none."""
    fig = _new_figure(7.5, 4.8)
    ax = fig.add_subplot()
    drawn = 0
    styled = [c for c, st in report.cases.items() if st.color]
    for k, case in enumerate(styled or list(cases)):
        results = cases.get(case)
        if results is None or "w_norm" not in (results.dtype.names or ()):
            continue
        style = report.style(case)
        ax.plot(
            results["time"],
            results["w_norm"],
            color=style.color or f"C{k % 10}",
            linestyle=style.line,
            linewidth=style.width,
            label=report.label(case),
        )
        drawn += 1
    if drawn == 0:
        return None
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖w(t, ·)‖ (L² norm)")
    ax.set_title("L² norm of the state")
    ax.set_ylim(bottom=0.0)
    ax.set_xlim(left=0.0)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncol=min(drawn, 3), fontsize=8.5, frameon=False)
    return _save(fig, path)


def _mark_boxes(ax: Axes, theta_row: np.ndarray, eps: float, colour: str, level: int) -> None:
    """Shade each agent box [θ−ε, θ+ε] lightly and mark it in a band at the axis bottom."""
    band = blended_transform_factory(ax.transData, ax.transAxes)
    for theta in theta_row:
        ax.axvspan(theta - eps, theta + eps, color=colour, alpha=0.08, linewidth=0)
        ax.add_patch(
            Rectangle(
                (theta - eps, 0.01 + 0.035 * level),
                2 * eps,
                0.03,
                transform=band,
                facecolor=colour,
                edgecolor="none",
                alpha=0.8,
            )
        )


def draw_profiles(
    cases: dict[str, np.ndarray], path: Path, l: float, eps: float, report: Report
) -> Path | None:
    """Draw w(t, x) against x at the report's profile times for its profile cases (one panel
    each), the agents' boxes marked."""
    panels = []
    for case in report.profiles:
        results = cases.get(case)
        grid = None if results is None else profile_grid(results, l)
        if grid is not None:
            panels.append((case, results, grid))
    if not panels:
        return None
    fig = _new_figure(6.0 * len(panels), 4.6)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    for ax, (case, results, (x, w)) in zip(axes, panels, strict=True):
        assert results is not None
        theta = indexed_columns(results, "theta")
        t = np.asarray(results["time"], dtype=float)
        for level, row in enumerate(nearest_rows(results, report.profile_times or (0.0,))):
            colour = TIME_COLOURS[level % len(TIME_COLOURS)]
            ax.plot(x, w[row], color=colour, linewidth=1.6, label=f"t = {t[row]:g} s")
            if theta is not None:
                _mark_boxes(ax, theta[row], eps, colour, level)
        ax.set_xlim(0.0, l)
        ax.set_xlabel("x [m]")
        ax.set_title(report.label(case))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("w(t, x)")
    # The time colours are shared by the panels: one legend row below them, clear of the data.
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False)
    lo, hi = axes[0].get_ylim()
    axes[0].set_ylim(lo - 0.12 * (hi - lo), hi)  # room for the box markers at the bottom
    fig.suptitle("Profiles w(t, ·); shaded: agent boxes [θᵢ − ε, θᵢ + ε] at each time")
    return _save(fig, path)


def draw_trajectories(
    cases: dict[str, np.ndarray], path: Path, l: float, report: Report
) -> Path | None:
    """Draw θᵢ(t) of every agent for the report's trajectory cases; None if none has theta."""
    fig = _new_figure(7.5, 4.8)
    ax = fig.add_subplot()
    drawn = 0
    for case in report.trajectories:
        style = report.style(case).trajectory
        results = cases.get(case)
        theta = None if results is None else indexed_columns(results, "theta")
        if results is None or theta is None:
            continue
        for i in range(theta.shape[1]):
            ax.plot(
                results["time"],
                theta[:, i],
                color=AGENT_COLOURS[i % len(AGENT_COLOURS)],
                linestyle=style,
                linewidth=1.6,
                label=f"θ{i + 1}, {report.label(case)}",
            )
        drawn += 1
    if drawn == 0:
        return None
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θᵢ(t) [m]")
    ax.set_xlim(left=0.0)
    ax.set_ylim(0.0, l)
    ax.set_title("Agent trajectories")
    ax.grid(alpha=0.3)
    # One legend column per case, one row per agent, below the axes and clear of the data.
    fig.legend(loc="outside lower center", ncol=drawn, fontsize=8, frameon=False)
    return _save(fig, path)


def draw_gif(results: np.ndarray, path: Path, l: float, eps: float, label: str) -> Path | None:
    """Animate the profile and the agent boxes of one case into a GIF; None without profile."""
    grid = profile_grid(results, l)
    if grid is None:
        return None
    x, w = grid
    theta = indexed_columns(results, "theta")
    t = np.asarray(results["time"], dtype=float)
    frames = _subsample(len(t), GIF_FRAMES)

    fig = Figure(figsize=(5.0, 3.0), dpi=80, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    finite = w[np.isfinite(w)]
    lo = min(float(finite.min()), 0.0) if finite.size else -1.0
    hi = max(float(finite.max()), 0.0) if finite.size else 1.0
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    ax.set_xlim(0.0, l)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("w(t, x)")
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.grid(alpha=0.3)
    (line,) = ax.plot(x, w[frames[0]], color="black", linewidth=1.6)
    band = blended_transform_factory(ax.transData, ax.transAxes)
    boxes: list[Rectangle] = []
    if theta is not None:
        for i in range(theta.shape[1]):
            box = Rectangle(
                (theta[frames[0], i] - eps, 0.0),
                2 * eps,
                1.0,
                transform=band,
                facecolor=AGENT_COLOURS[i % len(AGENT_COLOURS)],
                alpha=0.3,
                edgecolor="none",
                label=f"agent {i + 1}",
            )
            ax.add_patch(box)
            boxes.append(box)
        ax.legend(loc="upper right", fontsize=8)
    title = ax.set_title(f"{label}, t = {t[frames[-1]]:5.2f} s")
    # Lay out once with the widest title, then freeze it: re-running the layout per frame
    # would make the axes jitter. The axes, ticks and legend are drawn once; each frame
    # restores that background and draws only what moves (blitting), then all frames share
    # the first frame's palette (no flicker between frames, and one quantisation to learn).
    moving = [*boxes, line, title]  # in z-order: the boxes under the curve
    for artist in moving:
        artist.set_animated(True)
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    canvas.draw()
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for row in frames:
        line.set_ydata(w[row])
        for i, box in enumerate(boxes):
            assert theta is not None  # boxes exist only with theta
            box.set_x(theta[row, i] - eps)
        title.set_text(f"{label}, t = {t[row]:5.2f} s")
        canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        images.append(PIL.Image.fromarray(np.ascontiguousarray(rgb)))
    palette = images[0].quantize(colors=256, dither=PIL.Image.Dither.NONE)
    indexed = [palette] + [
        im.quantize(palette=palette, dither=PIL.Image.Dither.NONE) for im in images[1:]
    ]
    with atomic_path(path) as tmp:
        indexed[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=indexed[1:],
            duration=round(1000 / GIF_FPS),
            loop=0,
        )
    return path


def case_names(run_dir: Path) -> list[str]:
    """The cases of a run directory: in summary.json's order when there is one, else by name."""
    summary = Path(run_dir) / "summary.json"
    if summary.is_file():
        try:
            return list(json.loads(summary.read_text(encoding="utf-8"))["cases"])
        except (ValueError, KeyError, TypeError):
            pass
    return sorted(p.parent.name for p in Path(run_dir).glob("*/results.csv"))


def draw_figures(
    run_dir: Path,
    out_dir: Path,
    *,
    report: Report | Mapping[str, object] | None = None,
    l: float = 1.0,
    eps: float = 0.035,
    gif: bool = True,
    seconds: dict[str, float] | None = None,
) -> list[Path]:
    """Draw every figure the report asks for and the cases present in `run_dir` allow into
    `out_dir`; return their paths. `seconds`, when given, gets each figure's drawing time by
    file name."""
    report = Report.of(report)
    run_dir = Path(run_dir)
    out_dir = Path(out_dir)
    remove_stale(out_dir)  # what a killed drawing left
    wanted = dict.fromkeys([*case_names(run_dir), *report.drawn_cases()])
    cases = {c: r for c in wanted if (r := load_case(run_dir, c)) is not None}
    if not cases:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path | None] = []
    clock = seconds if seconds is not None else {}

    def timed(name: str, draw: Callable[[Path], Path | None]) -> None:
        t0 = time.perf_counter()
        written.append(draw(out_dir / name))
        clock[name] = time.perf_counter() - t0

    # The surfaces share one view, taken from the first surface case present.
    surfaces = [c for c in report.surfaces if c in cases]
    azim = surface_azimuth(cases[surfaces[0]], l) if surfaces else 35.0
    for k, case in enumerate(surfaces):
        title = f"w(t, x): {report.label(case)}"
        timed(
            f"fig{k + 1}_{case}_surface.png",
            partial(_draw_surface_at, cases[case], title=title, l=l, azim=azim),
        )
    timed("fig3_norms.png", lambda p: draw_norms(cases, p, report))
    timed("fig4_profiles.png", lambda p: draw_profiles(cases, p, l, eps, report))
    timed("fig5_trajectories.png", lambda p: draw_trajectories(cases, p, l, report))
    if gif and report.animate in cases:
        animated = cases[report.animate]
        label = report.label(report.animate)
        timed(GIF_NAME, lambda p: draw_gif(animated, p, l, eps, label))
    return [p for p in written if p is not None]
