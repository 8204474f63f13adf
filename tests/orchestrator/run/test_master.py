"""The master algorithm on the built FMUs, against the direct engine and closed forms."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import PAPER, observed_order

from fmus.plant.core import mode_growth_rate
from orchestrator.config.scenario import load_scenario
from orchestrator.run.coupling import Coupling, layouts_for
from orchestrator.run.direct import direct_slave
from orchestrator.run.master import Execution, GaussSeidel, SetValue
from orchestrator.run.runner import run_case, run_scenario


def with_master(case, **changes):
    return dataclasses.replace(case, master=dataclasses.replace(case.master, **changes))


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def direct(scenario):
    """The direct engine's reference (8 coupling substeps per h) for mobile and fixed."""
    return {name: run_case(scenario.case(name), "direct").result for name in ("mobile", "fixed")}


def rel_errors(result, ref):
    """max_t |Δ‖w‖|/‖w‖ and max_{t,i} |Δθ_i|/|θ_i| at the common times."""
    stride = round((result["time"][1] - result["time"][0]) / (ref["time"][1] - ref["time"][0]))
    ref = ref[::stride]
    assert np.allclose(result["time"], ref["time"], rtol=0, atol=1e-9)
    e_w = float(np.max(np.abs(result["w_norm"] - ref["w_norm"]) / ref["w_norm"]))
    e_t = max(
        float(np.max(np.abs(result[c] - ref[c]) / np.abs(ref[c]))) for c in ("theta[1]", "theta[2]")
    )
    return e_w, e_t


@pytest.mark.parametrize("name", ["mobile", "fixed"])
def test_cosimulation_agrees_with_the_direct_engine(scenario, direct, paper_fmus, name):
    errors = {}
    for h in (0.02, 0.01):
        run = run_case(with_master(scenario.case(name), step=h), "fmi", paper_fmus)
        assert run.ok, run.error
        errors[h] = rel_errors(run.result, direct[name])
    e_w, e_t = errors[0.01]
    print(f"{name}: h = 0.01: ‖w‖ rel {e_w:.2e}, θ rel {e_t:.2e}; h = 0.02: {errors[0.02]}")
    assert e_w < 1e-3 and e_t < 1e-3
    order_w = observed_order([errors[0.02][0], errors[0.01][0]])[0]
    print(f"{name}: observed order of the ‖w‖ difference: {order_w:.2f}")
    assert order_w > 1.0
    if name == "mobile":
        order_t = observed_order([errors[0.02][1], errors[0.01][1]])[0]
        print(f"{name}: observed order of the θ difference: {order_t:.2f}")
        assert order_t > 1.0


def test_schemes_compared_against_the_direct_engine(scenario, direct, paper_fmus):
    """Both schemes, with and without input derivatives; the interpolating ones win by far."""
    table = {}
    for scheme in ("gauss-seidel", "jacobi"):
        for interpolate in (True, False):
            case = with_master(scenario.case("mobile"), scheme=scheme, interpolate=interpolate)
            run = run_case(case, "fmi", paper_fmus)
            assert run.ok, run.error
            table[(scheme, interpolate)] = rel_errors(run.result, direct["mobile"])
    for key, (e_w, e_t) in table.items():
        print(f"mobile, h = 0.01, {key[0]}, interpolate={key[1]}: ‖w‖ {e_w:.2e}, θ {e_t:.2e}")
    best = min(table, key=lambda k: table[k][0])
    print(f"most accurate: {best}")
    for scheme in ("gauss-seidel", "jacobi"):
        assert table[(scheme, True)][0] < 0.1 * table[(scheme, False)][0]
        assert table[(scheme, True)][1] < 0.1 * table[(scheme, False)][1]


def test_lambert_w_mode_through_the_whole_cosimulation(scenario, paper_fmus):
    """u = 0, τ = 2, history A e^{λt} sin(πx): ‖w(t)‖ = A e^{λt} √(l/2) through both FMUs."""
    lam = mode_growth_rate(0.003, 0.01, 0.01, 1.0, 1, 2.0).real
    base = scenario.case("uncontrolled")
    case = dataclasses.replace(
        with_master(base, stop_time=10.0),
        plant={**base.plant, "history": "mode", "history_amp": 0.8, "history_lambda": lam},
    )
    run = run_case(case, "fmi", paper_fmus)
    assert run.ok, run.error
    t = run.result["time"]
    exact = 0.8 * np.exp(lam * t) * math.sqrt(0.5)
    err = float(np.max(np.abs(run.result["w_norm"] - exact) / exact))
    print(f"Lambert-W mode through the co-simulation: λ = {lam:.6f}, max rel error {err:.2e}")
    assert err < 1e-4


def test_initial_outputs_are_consistent(scenario, paper_fmus):
    """y(0) is taken at θ0, and u(0) = −Γ y(0)."""
    case = with_master(scenario.case("mobile"), stop_time=0.05)
    run = run_case(case, "fmi", paper_fmus)
    row = run.result[0]
    ref = run_case(case, "direct").result[0]
    assert row["theta[1]"] == 0.2 and row["theta[2]"] == 0.8
    assert row["y[1]"] == ref["y[1]"] and row["y[2]"] == ref["y[2]"]
    g = np.array([[20.0, 10.0], [10.0, 20.0]])
    assert np.allclose([row["u[1]"], row["u[2]"]], -g @ [row["y[1]"], row["y[2]"]], rtol=1e-14)


def test_the_fmi_and_direct_engines_agree_bit_for_bit_on_one_coupling(scenario, paper_fmus):
    case = with_master(scenario.case("mobile"), stop_time=2.0)
    fmi = run_case(case, "fmi", paper_fmus).result
    direct = run_case(case, "direct", direct_substeps=1).result
    for col in ("w_norm", "theta[1]", "u[2]", "f[1]", "w_profile[50]"):
        assert np.array_equal(fmi[col], direct[col]), col


def test_gauss_seidel_calls_the_plant_first():
    calls = []

    class Spy:
        def __init__(self, inner, name):
            self.inner, self.name = inner, name
            self.n_agents, self.call_seconds = inner.n_agents, 0.0
            self.can_interpolate = inner.can_interpolate

        def __getattr__(self, attr):
            fn = getattr(self.inner, attr)

            def wrapped(*args):
                calls.append((self.name, attr))
                return fn(*args)

            return wrapped

    slaves = {
        "plant": Spy(direct_slave("plant", 2, 5), "plant"),
        "agents": Spy(direct_slave("agents", 2), "agents"),
    }
    ex = Execution(
        slaves=slaves,
        coupling=Coupling.of(layouts_for(2, 5)),
        start_time=0.0,
        step_size=0.01,
        n_steps=2,
        algorithm=GaussSeidel(interpolate=False),
    )
    assert ex.run() is None
    steps = [c for c in calls if c[1] == "do_step"]
    assert steps == [("plant", "do_step"), ("agents", "do_step")] * 2
    # Between the plant's and the agents' step the agents get the plant's fresh outputs.
    i = calls.index(("plant", "do_step"))
    j = calls.index(("agents", "do_step"))
    assert ("plant", "get") in calls[i:j] and ("agents", "set") in calls[i:j]


def test_the_recorded_values_come_with_the_exchange_and_equal_a_get_after_it():
    """Watched outputs are read in the exchange's own gets: two gets fewer per step, and the
    records are those of gets after the exchange, bit for bit."""
    from orchestrator.run.coupling import recorded_variables
    from orchestrator.run.observers import Recorder

    def run(watched: bool):
        gets = []
        slaves = {name: direct_slave(name, 2, 5) for name in ("plant", "agents")}
        for name, slave in slaves.items():
            inner = slave.get
            slave.get = lambda names, inner=inner, name=name: gets.append(name) or inner(names)
        layouts = layouts_for(2, 5)
        recorder = Recorder(recorded_variables(layouts))
        ex = Execution(
            slaves=slaves,
            coupling=Coupling.of(layouts),
            start_time=0.0,
            step_size=0.01,
            n_steps=20,
            algorithm=GaussSeidel(),
            observers=[recorder],
            watched=recorder.variables if watched else {},
        )
        assert ex.run() is None
        return recorder.result(), len(gets)

    (fused, n_fused), (plain, n_plain) = run(True), run(False)
    assert n_plain - n_fused == 2 * 21  # at t0 and after each of the 20 steps
    assert fused.tobytes() == plain.tobytes()


def test_an_fmu_error_mid_run_stops_it_and_keeps_the_results(scenario, paper_fmus, tmp_path):
    case = with_master(scenario.case("mobile"), stop_time=3.0)
    nan = SetValue("plant", "u[1]", math.nan, at_time=1.0)
    seen = []
    run = run_case(case, "fmi", paper_fmus, manipulators=[nan], sink=seen.append)
    assert not run.ok
    assert "plant" in run.error and "u[1]: = nan is not finite" in run.error
    assert "fmi2Error" in run.error
    assert any("not finite" in r.message and r.status == 3 for r in seen)  # reached the user
    t = run.result["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and len(t) == 101
    from orchestrator.run.runner import write_case

    path = write_case(run, tmp_path)
    assert path.read_text().count("\n") == 102  # header + the 101 rows recorded
    assert [p.name for p in path.parent.iterdir()] == ["results.csv"]  # no temporary left


def test_eps_and_n_mismatch_are_refused_before_stepping(scenario, paper_fmus, tmp_path):
    bad_eps = dataclasses.replace(
        scenario.case("mobile"), agents={**scenario.case("mobile").agents, "eps": 0.04}
    )
    run = run_case(bad_eps, "fmi", paper_fmus)
    assert not run.ok and "eps = 0.035 and the agents' eps = 0.04 differ" in run.error
    assert run.result.size == 0
    text = (
        PAPER.read_text()
        .replace("n_agents = 2", "n_agents = 3")
        .replace("m = [1.0, 1.0]", "m = 1.0")
        .replace("k = [0.002, 0.002]", "k = 0.002")
        .replace("d = [0.5, 0.5]", "d = 0.5")
        .replace("r = [20.0, 20.0]", "r = 20.0")
        .replace("theta0 = [0.2, 0.8]", "theta0 = [0.2, 0.5, 0.8]")
        .replace("theta_dot0 = [0.0, 0.0]", "theta_dot0 = 0.0")
        .replace(
            "Gamma = [[20.0, 10.0], [10.0, 20.0]]",
            "Gamma = [[20.0, 10.0, 0.0], [10.0, 20.0, 10.0], [0.0, 10.0, 20.0]]",
        )
    )
    p = tmp_path / "three.toml"
    p.write_text(text)
    three = load_scenario(p).case("mobile")
    run = run_case(three, "fmi", paper_fmus)
    assert not run.ok and "has n = 2 agents but the scenario's n_agents = 3" in run.error


def test_a_failing_case_does_not_stop_the_others(scenario, paper_fmus, tmp_path):
    text = PAPER.read_text().replace("stop_time = 20.0", "stop_time = 0.5") + (
        # loads, then fails at its first step: two internal steps against a limit of one
        '\n[cases.broken]\ndescription = "work limit"\n'
        "plant = { max_internal_steps = 1, dt_max = 0.005 }\n"
    )
    p = tmp_path / "s.toml"
    p.write_text(text)
    sc = load_scenario(p)
    fmu_dir = paper_fmus["plant"].parent
    runs = run_scenario(
        sc, ["fixed", "broken", "mobile"], "fmi", tmp_path / "out", fmu_dir=fmu_dir, progress=False
    )
    assert [r.ok for r in runs] == [True, False, True]
    assert (tmp_path / "out" / "broken" / "results.csv").is_file()
    assert (tmp_path / "out" / "mobile" / "results.csv").is_file()
