"""Tests for orchestrator.report.figures on a synthetic run directory with analytic fields."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import write_csv
from helpers import PAPER
from matplotlib.image import imread
from PIL import Image

from orchestrator.config.scenario import load_scenario
from orchestrator.report.figures import draw_figures, indexed_columns, load_case, nearest_rows

N_AGENTS = 2
K = 21
ROWS = 401
T_END = 20.0
EPS = 0.035
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: the paper's [report] table: which cases each figure draws, their labels and styles
REPORT = load_scenario(PAPER).report
PNGS = (
    "fig1_uncontrolled_surface.png",
    "fig2_mobile_surface.png",
    "fig3_norms.png",
    "fig4_profiles.png",
    "fig5_trajectories.png",
)
# case -> (decay time of w in s, how far the agents travel toward the centre in m)
CASES = {
    "uncontrolled": (40.0, 0.0),
    "fixed": (10.0, 0.0),
    "mobile": (4.0, 0.25),
    "mobile_as_printed": (6.0, 0.15),
    "corollary1": (5.0, 0.2),
    "mobile_tau_varying": (4.5, 0.25),
}


def synthetic_results(decay: float, travel: float) -> np.ndarray:
    """Build a results array with w = e^{−t/decay} sin(πx) and agents drifting to the centre."""
    t = np.linspace(0.0, T_END, ROWS)
    x = np.arange(1, K + 1) / (K + 1)
    w = np.exp(-t / decay)[:, None] * np.sin(np.pi * x)[None, :]
    approach = travel * (1.0 - np.exp(-t / 3.0))
    theta = np.column_stack([0.2 + approach, 0.8 - approach])
    theta_dot = np.gradient(theta, t, axis=0)

    def field(s: np.ndarray) -> np.ndarray:
        return np.exp(-t / decay)[:, None] * np.sin(np.pi * s)

    w_minus, w_plus = field(theta - EPS), field(theta + EPS)
    y = EPS * (w_minus + w_plus)
    columns: dict[str, np.ndarray] = {"time": t}
    for base, values in (("y", y), ("w_minus", w_minus), ("w_plus", w_plus)):
        columns |= {f"{base}[{i + 1}]": values[:, i] for i in range(N_AGENTS)}
    columns["w_norm"] = np.exp(-t / decay) / np.sqrt(2.0)
    columns |= {f"w_profile[{k + 1}]": w[:, k] for k in range(K)}
    for base, values in (
        ("theta", theta),
        ("theta_dot", theta_dot),
        ("u", -20.0 * y),
        ("f", -0.5 * theta_dot),
    ):
        columns |= {f"{base}[{i + 1}]": values[:, i] for i in range(N_AGENTS)}
    result = np.zeros(ROWS, dtype=[(name, np.float64) for name in columns])
    for name, values in columns.items():
        result[name] = values
    return result


@pytest.fixture(scope="module")
def run_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run directory with all six cases, written once per module."""
    run = tmp_path_factory.mktemp("run")
    for case, (decay, travel) in CASES.items():
        (run / case).mkdir()
        write_csv(run / case / "results.csv", synthetic_results(decay, travel))
    return run


@pytest.fixture
def run_dir(run_template: Path, tmp_path: Path) -> Path:
    """A private copy of the full run directory that a test may modify."""
    return Path(shutil.copytree(run_template, tmp_path / "run"))


def assert_png(path: Path) -> None:
    """The file is a PNG of a plausible figure size."""
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    image = imread(path)
    height, width = image.shape[:2]
    assert 300 <= width <= 3000 and 200 <= height <= 3000, (path, image.shape)
    assert path.stat().st_size > 10_000, path
    assert np.ptp(image[..., :3]) > 0.5, f"{path} looks blank"


def test_all_figures_written(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "figures"
    written = draw_figures(run_dir, out, eps=EPS, report=REPORT)
    assert {p.name for p in written} == {*PNGS, "agents.gif"}
    for name in PNGS:
        assert_png(out / name)
    gif = out / "agents.gif"
    assert gif.read_bytes()[:6] == b"GIF89a"
    assert 0 < gif.stat().st_size <= 2_000_000
    with Image.open(gif) as image:
        assert image.n_frames > 1


def test_missing_mobile_skips_fig2_and_gif(run_dir: Path, tmp_path: Path) -> None:
    shutil.rmtree(run_dir / "mobile")
    out = tmp_path / "figures"
    written = draw_figures(run_dir, out, eps=EPS, report=REPORT)
    names = {p.name for p in written}
    assert names == set(PNGS) - {"fig2_mobile_surface.png"}
    assert not (out / "fig2_mobile_surface.png").exists()
    assert not (out / "agents.gif").exists()
    for name in names:
        assert_png(out / name)


def test_gif_can_be_disabled_and_calls_repeat(run_dir: Path, tmp_path: Path) -> None:
    for _ in range(2):
        written = draw_figures(run_dir, tmp_path / "figures", eps=EPS, gif=False, report=REPORT)
        assert {p.name for p in written} == set(PNGS)


def test_unreadable_case_is_skipped(run_dir: Path, tmp_path: Path) -> None:
    (run_dir / "uncontrolled" / "results.csv").write_text('"time"\n')
    written = draw_figures(run_dir, tmp_path / "figures", eps=EPS, gif=False, report=REPORT)
    assert "fig1_uncontrolled_surface.png" not in {p.name for p in written}
    assert "fig3_norms.png" in {p.name for p in written}


def test_empty_run_dir_returns_nothing(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    assert draw_figures(tmp_path / "run", tmp_path / "figures", report=REPORT) == []
    assert draw_figures(tmp_path / "does-not-exist", tmp_path / "figures", report=REPORT) == []
    assert not (tmp_path / "figures").exists()


def test_helpers(run_template: Path) -> None:
    results = load_case(run_template, "mobile")
    assert results is not None
    theta = indexed_columns(results, "theta")
    assert theta is not None and theta.shape == (ROWS, N_AGENTS)
    profile = indexed_columns(results, "w_profile")
    assert profile is not None and profile.shape == (ROWS, K)
    assert indexed_columns(results, "nothing") is None
    rows = nearest_rows(results, [0.0, 5.0, 5.01, 10.0, 99.0])
    assert rows == [0, 100, 200, ROWS - 1]
    assert load_case(run_template, "no_such_case") is None
