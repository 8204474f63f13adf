"""The error-controlled communication step: rollback, the controller, the output grid, and the
FMUs it refuses."""

from __future__ import annotations

import dataclasses
import math
import zipfile
from ctypes import byref, c_size_t, create_string_buffer

import numpy as np
import pytest
from helpers import PAPER, cli

from fmus.common.errors import ConfigError
from fmus.plant.core import mode_growth_rate
from orchestrator.config.scenario import MasterSettings, StepControl, load_scenario
from orchestrator.run import control as control_module
from orchestrator.run.control import StepController
from orchestrator.run.runner import INTERPOLATED, run_case


def controlled(case, stop_time: float | None = None, **control):
    master = dataclasses.replace(
        case.master,
        step_control=control or {"tol": 1e-3},
        **({} if stop_time is None else {"stop_time": stop_time}),
    )
    return dataclasses.replace(case, master=master)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


# -- settings ----------------------------------------------------------------------------------
def test_a_tolerance_alone_gets_bounds_from_the_output_interval():
    m = MasterSettings(step=0.01, stop_time=20.0, step_control={"tol": 1e-4})
    assert m.step_control == StepControl(tol=1e-4, h_min=0.01 / 64, h_max=2.0)
    assert m.step_control.variables == ("w_norm", "theta", "u")


@pytest.mark.parametrize(
    ("control", "message"),
    [
        ({"tol": 0.0}, "tol"),
        ({"tol": 2.0}, "tol"),
        ({"atol": -1.0}, "atol"),
        ({"h_min": 0.5, "h_max": 0.1}, "h_min: = 0.5 must be <= h_max = 0.1"),
        ({"h_min": 0.02}, "step: = 0.01 (the first step and the output interval) must lie in"),
        ({"variables": ["w_norm", "nope"]}, "'nope' is not a Real output of the FMUs"),
        ({"variables": []}, "must name at least one variable"),
    ],
)
def test_bad_settings_are_refused_with_their_bound(control, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        MasterSettings(step=0.01, stop_time=1.0, step_control=control)


def test_a_scenario_names_a_bad_step_control_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[master]\nstep_control = { tol = 1e-3, tl = 1 }\n[cases.a]\n")
    res = cli("run", str(path), "--out", str(tmp_path / "out"), "--no-figures", cwd=tmp_path)
    assert res.returncode == 2
    assert "unknown key 'tl' in table [master.step_control]" in res.stderr.replace("\n", " ")
    assert "variables" in res.stderr  # the allowed keys are listed


# -- the run -----------------------------------------------------------------------------------
def test_results_come_out_on_the_output_grid_and_say_which_rows_are_interpolated(
    scenario, paper_fmus
):
    case = controlled(scenario.case("mobile"), stop_time=3.0, tol=1e-3)
    run = run_case(case, "fmi", paper_fmus)
    assert run.ok, run.error
    r, stats = run.result, run.steps
    m = case.master
    np.testing.assert_array_equal(r["time"], m.start_time + np.arange(m.n_steps + 1) * m.step)
    tick = m.step / control_module.TICKS
    ends = {round((t + h) / tick) for t, h in stats.steps}
    exact = [k == 0 or round(t / tick) in ends for k, t in enumerate(r["time"])]
    np.testing.assert_array_equal(r[INTERPOLATED], 1.0 - np.array(exact, dtype=float))
    assert r[INTERPOLATED].any() and not r[INTERPOLATED].all()
    assert stats.accepted == len(stats.steps) and stats.accepted < m.n_steps
    assert stats.h_min_used <= stats.h_max_used <= m.step_control.h_max
    assert sum(h for _, h in stats.steps) == pytest.approx(m.stop_time - m.start_time, abs=1e-12)


def test_the_fmi_and_direct_engines_agree_with_the_same_controller(scenario, paper_fmus):
    case = controlled(scenario.case("mobile_tau_varying"), stop_time=4.0, tol=1e-4)
    fmi = run_case(case, "fmi", paper_fmus)
    direct = run_case(case, "direct")
    assert fmi.ok and direct.ok, (fmi.error, direct.error)
    assert fmi.steps.steps == direct.steps.steps
    assert fmi.steps.rejected == direct.steps.rejected
    for name in fmi.result.dtype.names:
        np.testing.assert_array_equal(fmi.result[name], direct.result[name], err_msg=name)


def _serialized(slave) -> bytes:
    """The FMU's whole state, serialized (fmi2SerializeFMUstate)."""
    fmu = slave.slave
    state = fmu.getFMUstate()
    try:
        size = c_size_t()
        fmu.fmi2SerializedFMUstateSize(fmu.component, state, byref(size))
        buf = create_string_buffer(size.value)
        fmu.fmi2SerializeFMUstate(fmu.component, state, buf, size)
        return buf.raw
    finally:
        fmu.freeFMUstate(state)


def test_a_rejected_step_leaves_both_fmus_exactly_where_they_were(
    scenario, paper_fmus, monkeypatch
):
    """Every rollback restores each FMU bit for bit (its serialized state and every output)
    and the master's memory of the last exchanges."""
    seen = {"rollbacks": 0}
    save, restore = StepController._save, StepController._restore

    def recording_save(self, execution):
        point = save(self, execution)
        point.before = {
            name: (_serialized(s), s.get(tuple(s.names_of_outputs)))
            for name, s in execution.slaves.items()
        }
        return point

    def checking_restore(self, execution, point):
        restore(self, execution, point)
        for name, s in execution.slaves.items():
            state, outputs = point.before[name]
            assert _serialized(s) == state, name
            np.testing.assert_array_equal(s.get(tuple(s.names_of_outputs)), outputs)
        for link, (last, previous) in zip(execution.coupling.links, point.links, strict=True):
            np.testing.assert_array_equal(link.last, last)
            np.testing.assert_array_equal(link.previous, previous)
        seen["rollbacks"] += 1

    monkeypatch.setattr(StepController, "_save", recording_save)
    monkeypatch.setattr(StepController, "_restore", checking_restore)
    from orchestrator.fmu import slave as fmu_slave

    monkeypatch.setattr(
        fmu_slave.FmuSlave,
        "names_of_outputs",
        property(lambda self: [v.name for v in self.md.modelVariables if v.causality == "output"]),
        raising=False,
    )
    # A tight tolerance from a full first step: the first steps are rejected.
    case = controlled(scenario.case("mobile"), stop_time=0.5, tol=1e-7)
    run = run_case(case, "fmi", paper_fmus)
    assert run.ok, run.error
    assert run.steps.rejected > 0 and seen["rollbacks"] == run.steps.rejected


def test_the_controller_keeps_the_error_under_tol_on_the_lambert_w_mode(scenario):
    """The plant started on the exact delayed mode e^{λt} sin(πx) (λ from Lambert W), u = 0:
    ‖w(t)‖ = e^{λt}/√2. With the steps the controller picks — up to h_max — every output
    point, interpolated ones included, stays within tol of it."""
    a1, a2, a3, tau = 0.02, 0.1, 0.4, 0.7
    lam = mode_growth_rate(a1, a2, a3, 1.0, 1, tau).real
    base = scenario.case("uncontrolled")
    plant = {
        **base.plant,
        "a1": a1,
        "a2": a2,
        "a3": a3,
        "tau": tau,
        "history": "mode",
        "history_amp": 1.0,
        "history_lambda": lam,
        "history_k": 1,
        "n_cells": 400,
    }
    tol = 1e-3
    case = controlled(dataclasses.replace(base, plant=plant), stop_time=3.2, tol=tol)
    run = run_case(case, "direct")
    assert run.ok, run.error
    t = run.result["time"]
    exact = np.exp(lam * t) / math.sqrt(2.0)
    err = np.abs(run.result["w_norm"] - exact) / exact
    print(
        f"λ = {lam:.5f}: {run.steps.describe()}; max rel error {err.max():.2e} "
        f"(interpolated rows {int(run.result[INTERPOLATED].sum())} of {t.size})"
    )
    assert run.steps.h_max_used > 2 * case.master.step  # steps past the output points
    assert err.max() <= tol


def _without(fmu, flag: str, tmp_path):
    """A copy of the FMU whose modelDescription says `flag` = false."""
    out = tmp_path / fmu.name
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(f'{flag}="true"'.encode(), f'{flag}="false"'.encode())
            dst.writestr(info, data)
    return out


@pytest.mark.parametrize(
    ("flag", "words"),
    [
        ("canGetAndSetFMUstate", "cannot get and set its state"),
        ("canHandleVariableCommunicationStepSize", "cannot take a variable communication step"),
    ],
)
def test_an_fmu_that_cannot_roll_back_is_refused(scenario, paper_fmus, tmp_path, flag, words):
    fmus = {**paper_fmus, "plant": _without(paper_fmus["plant"], flag, tmp_path)}
    case = controlled(scenario.case("mobile"), stop_time=1.0)
    run = run_case(case, "fmi", fmus)
    assert not run.ok
    assert words in run.error and "plant" in run.error
    assert len(run.result) <= 1  # refused before the first step


# -- limits and the summary ------------------------------------------------------------------
def test_the_step_limit_counts_every_step_as_short_as_h_min(tmp_path):
    from orchestrator.config.scenario import Limits, ScenarioError

    path = tmp_path / "s.toml"
    path.write_text(
        "[master]\nstop_time = 100.0\nstep = 0.01\n"
        "step_control = { tol = 1e-3, h_min = 1e-5 }\n[cases.a]\n"
    )
    with pytest.raises(ScenarioError, match=r"step_control.h_min: the run has up to 1e\+07"):
        load_scenario(path)
    # the same run, with the limit raised on purpose, loads
    load_scenario(path, limits=Limits(max_steps=10**7))
    res = cli("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 2 and "--max-steps raises it" in res.stderr.replace("\n", " ")


def test_the_summary_reports_the_steps_of_each_case(tmp_path):
    import json

    path = tmp_path / "s.toml"
    path.write_text(
        "[master]\nstop_time = 2.0\nstep = 0.01\n"
        "[cases.mobile]\nmaster = { step_control = { tol = 1e-3 } }\n"
        "[cases.fixed_step]\n"
    )
    out = tmp_path / "out"
    res = cli(
        "run", str(path), "--out", str(out), "--no-figures", "--engine", "direct", cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    cases = json.loads((out / "summary.json").read_text())["cases"]
    adaptive, fixed = cases["mobile"], cases["fixed_step"]
    assert 0 < adaptive["accepted_steps"] < 200
    assert adaptive["rejected_steps"] >= 0
    assert 0.01 / 64 <= adaptive["h_min_used"] <= adaptive["h_max_used"] <= 0.2
    assert adaptive["h_max_used"] > 0.01  # it did grow past the output interval
    assert adaptive["step_control"]["tol"] == 1e-3
    assert fixed["step_control"] is None
    # the direct engine exchanges direct_substeps = 8 times per output interval
    assert (fixed["accepted_steps"], fixed["rejected_steps"]) == (200 * 8, 0)
    assert fixed["h_min_used"] == fixed["h_max_used"] == 0.01 / 8
    header = (out / "mobile" / "results.csv").read_text().splitlines()[0]
    assert header.split(",")[-1] == f'"{INTERPOLATED}"'
    assert INTERPOLATED not in (out / "fixed_step" / "results.csv").read_text().splitlines()[0]


def test_the_steps_come_from_a_ladder_and_short_ones_end_on_the_output_points():
    from orchestrator.run.control import TICKS, StepLadder

    ladder = StepLadder.of(h_min=10.0, h_max=37.5 * TICKS)
    assert ladder.smallest == 16  # the power of 2 at or above h_min
    assert [m // TICKS for m in ladder.multiples] == [1, 2, 3, 4, 6, 8, 12, 16, 24, 32]
    rungs = {*ladder.multiples, *(TICKS >> j for j in range(7))}
    rng = np.random.default_rng(7)
    k, end, sizes = 0, 200 * TICKS, set()
    while k < end:
        wanted = float(
            rng.uniform(1.0, 40.0 * TICKS) if rng.random() < 0.5 else rng.uniform(1, 900)
        )
        n = ladder.step(wanted, k, end)
        assert n in rungs and n <= max(wanted, ladder.smallest)
        if n < TICKS:  # a short step starts on its own grid: it ends by the next output point
            assert k % n == 0 and (k + n) // TICKS == k // TICKS + ((k + n) % TICKS == 0)
        else:  # a long one spans whole output intervals
            assert k % TICKS == 0 and n % TICKS == 0
        sizes.add(n)
        k += n
    assert k == end and len(sizes) <= len(rungs)


def test_the_stats_say_what_the_progress_bar_and_the_summary_show():
    from orchestrator.run.control import StepStats

    stats = StepStats()
    assert stats.summary() == {
        "accepted_steps": 0,
        "rejected_steps": 0,
        "h_min_used": 0.0,
        "h_max_used": 0.0,
    }
    stats.accept(0.0, 0.01)
    stats.accept(0.01, 0.04)
    stats.rejected += 2
    assert stats.describe() == "steps 2 (+2 rejected), h 0.01–0.04 s"
    assert stats.summary()["h_min_used"] == 0.01 and stats.summary()["h_max_used"] == 0.04
    assert StepStats.fixed(5, 0.01).summary() == {
        "accepted_steps": 5,
        "rejected_steps": 0,
        "h_min_used": 0.01,
        "h_max_used": 0.01,
    }
