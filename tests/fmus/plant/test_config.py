"""Configuration refusals name the parameter and its bound; inputs and state are checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.common.errors import ConfigError, InputError
from fmus.plant.buffer import HistoryBuffer
from fmus.plant.config import PlantConfig, history_nbytes
from fmus.plant.core import PlantCore
from fmus.plant.delay import ConstantDelay, SineDelay, TableDelay, parse_table
from fmus.plant.history import ModeHistory, TableHistory, load_history_table


@pytest.mark.parametrize(
    ("kwargs", "key", "phrase"),
    [
        ({"a1": 0.0}, "a1", "> 0"),
        ({"a1": -1.0}, "a1", "> 0"),
        ({"a2": math.nan}, "a2", "not finite"),
        ({"a3": math.inf}, "a3", "not finite"),
        ({"eps": 0.0}, "eps", "> 0"),
        ({"eps": 0.5}, "eps", "2ε < l"),
        ({"n_cells": 20}, "n_cells", "n_cells ≥ 29"),
        ({"dt_max": -0.1}, "dt_max", "> 0"),
        ({"l": math.nan}, "l", "not finite"),
        ({"sensor": "three_point"}, "sensor", "'exact', 'two_point'"),
        # l/ε overflows: the grid it needs is named, not an OverflowError
        ({"l": 1.7976931348623157e308}, "n_cells", "n_cells ≥ l/ε = inf"),
        ({"l": 1e300, "eps": 1e-300}, "n_cells", "beyond the limit 1000000"),
        # φ = A e^(λt) sin(kπx/l) must be a number on [−τ_max, 0]
        ({"history": ModeHistory(1.0, -1e308)}, "history_lambda", "overflow on [−τ_max, 0]"),
        ({"history": ModeHistory(1e308, -1.0)}, "history_amp", "beyond the largest double"),
    ],
)
def test_bad_parameters_are_named(kwargs, key, phrase):
    with pytest.raises(ConfigError) as err:
        PlantConfig(**kwargs)
    assert err.value.key == key
    assert phrase in str(err.value)


@pytest.mark.parametrize(
    ("make", "key", "phrase"),
    [
        (lambda: ConstantDelay(-1.0), "tau", ">= 0"),
        (lambda: SineDelay(2.0, 0.5, 2.0), "tau_omega", "τ'(t) ≤ η < 1"),
        (lambda: SineDelay(0.3, 0.5, 1.0), "tau_amp", "τ(t) ≥ 0"),
        (lambda: TableDelay((0.0, 1.0), (1.0, 2.5)), "tau_table", "τ'(t) ≤ η < 1"),
        (lambda: TableDelay((0.0, 1.0), (1.0, -0.5)), "tau_table", "≥ 0"),
        (lambda: TableDelay((1.0, 0.0), (1.0, 1.0)), "tau_table", "increase"),
    ],
)
def test_bad_delays_name_the_bound(make, key, phrase):
    with pytest.raises(ConfigError) as err:
        make()
    assert err.value.key == key
    assert phrase in str(err.value)


def test_delay_profiles_and_table_parsing():
    d = TableDelay(*parse_table("tau_table", "0:2, 4:3, 8:2.5"))
    assert d(2.0) == pytest.approx(2.5) and d(-1) == 2.0 and d(100) == 2.5
    assert d.tau_max == 3.0 and d.eta == pytest.approx(0.25)
    s = SineDelay(2.0, 0.5, 1.0)
    assert s.tau_max == 2.5 and s.eta == 0.5
    with pytest.raises(ConfigError, match="tau_table"):
        parse_table("tau_table", "0:2, 4")


def test_history_table_must_cover_the_delay():
    hist = TableHistory(times=(-1.0, 0.0), xs=(0.0, 1.0), values=((0, 0), (0, 0)))
    with pytest.raises(ConfigError) as err:
        PlantConfig(history=hist)
    assert err.value.key == "history_table" and "[-2, 0]" in str(err.value)


def test_nan_input_is_refused_and_changes_nothing():
    core = PlantCore(PlantConfig())
    before = core.snapshot()
    for key, args in (
        ("u[2]", (np.array([0.2, 0.8]), np.zeros(2), np.array([0.0, math.nan]))),
        ("theta[1]", (np.array([math.inf, 0.8]), np.zeros(2), np.zeros(2))),
        ("theta_dot[1]", (np.array([0.2, 0.8]), np.array([math.nan, 0]), np.zeros(2))),
    ):
        with pytest.raises(InputError) as err:
            core.step(0.0, 0.01, *args)
        assert err.value.key == key and "not finite" in str(err.value)
    after = core.snapshot()
    for k in before:
        if k == "history":  # a checkpoint: compare the rows it holds
            a, b = before[k].to_arrays(), after[k].to_arrays()
            assert all(np.array_equal(a[p], b[p]) for p in a)
        else:
            assert np.array_equal(before[k], after[k])


def test_a_checkpoint_survives_any_order_of_steps_rollbacks_and_reads():
    """Copy on write: checkpoints taken at different times all roll back bit-exactly, in any
    order, and read out (to_arrays) what a full copy taken then held."""
    core = PlantCore(PlantConfig(delay=SineDelay(1.0, 0.3, 1.0), n_cells=200))
    th, thd, u = np.array([0.2, 0.8]), np.array([0.1, -0.1]), np.array([-1.0, -2.0])
    taken = {}
    for k in range(400):  # past a full turn of the ring (τ_max = 1.3 s, dt = 0.01)
        if k in (50, 200, 390):
            snap = core.snapshot()
            full = core._buffer.ordered_fields().copy(), core._buffer.ordered_times().copy()
            taken[k] = (snap, full, core.field.copy())
        core.step(k * 0.01, 0.01, th, thd, u)
    for k in (200, 50, 390, 50):
        snap, (fields, times), field = taken[k]
        arrays = snap["history"].to_arrays()
        assert np.array_equal(arrays["coefficients"], fields)
        assert np.array_equal(arrays["times"], times)
        core.restore(snap)
        assert np.array_equal(core.field, field)
        for j in range(k, k + 30):  # steps after a rollback journal into the others again
            core.step(j * 0.01, 0.01, th, thd, u)


def test_a_row_computed_into_the_next_slot_is_pushed_as_it_is():
    """next_row hands out the slot after the newest row: a row written there is pushed without
    a copy, a full ring grows first, and a checkpoint that held the slot keeps its row."""
    buf = HistoryBuffer(3, 0.0, 1.0)  # no delay: 4 rows, the oldest dropped as they go
    for k in range(4):
        buf.push(float(k), np.full(3, float(k)))
    cp, held = buf.checkpoint(), buf.ordered_fields()
    for k in range(4, 9):
        row = buf.next_row()
        row[:] = 10.0 * k
        buf.push(float(k), row)
        assert buf.latest is not row and np.array_equal(buf.latest, np.full(3, 10.0 * k))
    buf.next_row()[:] = -1.0  # handed out, then not used: a pushed array is copied
    buf.push(9.0, np.full(3, 90.0))
    assert np.array_equal(buf.latest, np.full(3, 90.0)) and buf.capacity == 4
    buf.rollback(cp)
    assert np.array_equal(buf.ordered_fields(), held)
    full = HistoryBuffer(3, 100.0, 10.0)  # keeps every row: a full ring grows for the slot
    for k in range(full.capacity):
        full.push(float(k), np.full(3, float(k)))
    cap = full.capacity
    row = full.next_row()
    row[:] = 7.0
    full.push(float(cap), row)
    assert full.capacity > cap and np.array_equal(full.latest, np.full(3, 7.0))
    assert np.array_equal(full.ordered_times(), np.arange(cap + 1.0))


def test_snapshot_restore_is_bit_exact():
    core = PlantCore(PlantConfig(delay=SineDelay(1.0, 0.3, 1.0)))
    th, thd, u = np.array([0.2, 0.8]), np.array([0.1, -0.1]), np.array([-1.0, -2.0])
    for k in range(150):
        core.step(k * 0.01, 0.01, th, thd, u)
    snap = core.snapshot()
    for k in range(150, 300):
        core.step(k * 0.01, 0.01, th, thd, u)
    first = core.field.copy()
    core.restore(snap)
    for k in range(150, 300):
        core.step(k * 0.01, 0.01, th, thd, u)
    assert np.array_equal(first, core.field)


def test_buffer_memory_scales_with_cells_times_delay_over_step():
    sizes = {}
    for n_cells, dt in ((200, 0.01), (2000, 0.01), (200, 0.005)):
        buf = HistoryBuffer(n_cells - 1, 2.0, dt)
        sizes[(n_cells, dt)] = buf.capacity * (n_cells - 1)
    assert sizes[(2000, 0.01)] / sizes[(200, 0.01)] == pytest.approx(10, rel=0.01)
    assert sizes[(200, 0.005)] / sizes[(200, 0.01)] == pytest.approx(2, rel=0.02)


def test_buffer_keeps_only_what_the_delay_needs():
    core = PlantCore(PlantConfig())
    zero = np.zeros(2)
    cap = core._buffer.capacity
    for k in range(1000):
        core.step(k * 0.01, 0.01, zero + 0.5, zero, zero)
    times = core._buffer.ordered_times()
    assert core._buffer.capacity == cap
    assert times[0] <= core.t - 2.0 < times[1]


def test_a_history_too_long_to_count_needs_infinitely_many_bytes():
    assert history_nbytes(1199, 2.0, 5e-324) == math.inf  # 2/5e-324 overflows
    assert history_nbytes(1199, 2.0, 1e-300) == pytest.approx(8 * 2e300 * 1200)  # counted
    assert history_nbytes(1199, 2.0, 0.01) == 8 * 203 * 1200


def test_a_history_table_name_the_system_refuses_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r"history_table: cannot use .*File name too long"):
        load_history_table(tmp_path / ("a" * 5000), (tmp_path,))
