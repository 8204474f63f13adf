"""The history functions φ(t, x): their closed forms, and the plant's loads a3·M·φ made from the
shapes φ_k of φ = Σ_k a_k(t)·φ_k, each shape's load made once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.plant import core as plant_core
from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore
from fmus.plant.history import ModeHistory, PaperHistory, TableHistory, ZeroHistory
from fmus.plant.space import mass_matvec, padded

X = np.linspace(0.0, 1.0, 41)
TIMES = (-2.0, -1.37, -0.5, 0.0)


def _table() -> TableHistory:
    """Ten rows at t = −2.5 … 0 on positions 0.1 … 0.9 (zero outside them)."""
    times = tuple(np.linspace(-2.5, 0.0, 10))
    xs = tuple(np.linspace(0.1, 0.9, 7))
    rng = np.random.default_rng(7)
    return TableHistory(times=times, xs=xs, values=tuple(map(tuple, rng.normal(size=(10, 7)))))


def test_each_history_is_its_closed_form():
    for t in TIMES:
        paper = 2.0 * np.sin(np.pi * X) * np.exp(-7.0 * X) * (t + 2.0)
        assert np.allclose(PaperHistory()(t, X, 1.0), paper, rtol=1e-15, atol=1e-16)
        mode = 0.7 * math.exp(-0.3 * t) * np.sin(3 * np.pi * X / 2.0)
        assert np.allclose(ModeHistory(0.7, -0.3, 3)(t, X, 2.0), mode, rtol=1e-15, atol=1e-16)
        assert np.array_equal(ZeroHistory()(t, X, 1.0), np.zeros_like(X))


def test_a_table_is_linear_in_time_and_space_and_zero_outside_its_positions():
    table = _table()
    t_rows, v = np.array(table.times), np.array(table.values)
    for t in (-3.0, -2.5, -1.9, -0.01, 0.0, 0.5):  # beyond the rows: the first or last row
        i = min(max(int(np.searchsorted(t_rows, t)) - 1, 0), t_rows.size - 2)
        s = min(max((t - t_rows[i]) / (t_rows[i + 1] - t_rows[i]), 0.0), 1.0)
        row = (1.0 - s) * v[i] + s * v[i + 1]
        want = np.interp(X, table.xs, row, left=0.0, right=0.0)
        assert np.allclose(table(t, X, 1.0), want, rtol=1e-14, atol=1e-15)
    assert np.array_equal(table(-1.0, np.array([0.0, 0.05, 0.95, 1.0]), 1.0), np.zeros(4))


@pytest.mark.parametrize(
    "history", [PaperHistory(), ModeHistory(0.7, -0.3, 2), _table(), ZeroHistory()]
)
def test_the_plants_history_load_is_a3_m_phi_at_every_time(history):
    cfg = PlantConfig(n_cells=60, a3=0.37, history=history)
    core = PlantCore(cfg, t0=0.5)
    for t in np.linspace(-2.0, 0.5, 23):  # absolute times; φ is read at t − t0
        want = padded(cfg.a3 * mass_matvec(history(t - 0.5, core.nodes, cfg.l), cfg.dx))
        got = core._history_load(float(t))
        assert got.shape == want.shape
        assert np.max(np.abs(got - want)) <= 1e-15 * max(1.0, np.max(np.abs(want)))


def test_a_tables_shapes_are_kept_a_few_at_a_time():
    """Walking through a table's ten rows keeps at most the bound of shapes' loads."""
    cfg = PlantConfig(n_cells=60, history=_table())
    core = PlantCore(cfg)
    for t in np.linspace(-2.5, 0.0, 40):
        core._history_load(float(t))
        assert 0 < len(core._history_loads) <= plant_core._MAX_HISTORY_LOADS
