"""The exported FMUs in third-party masters — libcosim (libcosimpy) and ecos (ecospy's C++
command line and library) — against our master on the same case and step.

What the hosts do, read in their sources:

- libcosim, `src/cosim/algorithm/fixed_step_algorithm.cpp` (`do_step`, `calculate_and_transfer`)
  and `src/cosim/slave_simulator.cpp` (`do_step`): every slave steps (in a thread pool); each
  sets the inputs cached since the last transfer, calls fmi2DoStep and reads all its exposed
  variables at once. Only after all have stepped are the outputs read copied into the
  connected inputs' caches, which reach the FMUs just before their next fmi2DoStep. Its
  observers see the values read right after fmi2DoStep. It never calls
  fmi2SetRealInputDerivatives.
- ecos, `src/ecos/algorithm/fixed_step_algorithm.cpp` and `src/ecos/simulation.cpp`
  (`simulation::step`): the same for each instance (apply_sets, step, apply_gets), then every
  connection transfers, then every instance sets the transferred inputs and reads its outputs
  again. Its CSV writer and `get_real` report those re-read values.

Both are Jacobi schemes, but their exchange reads every output *before* it sets any input.
Ours (`orchestrator.master.Jacobi`) exchanges in the order of the direct feedthroughs: θ first,
then y and w± read at the new θ, then u read from the new y. So by design the hosts differ from
our Jacobi, and from our Gauss–Seidel even more: the plant gets u(t+h) = −Γ y(t) one step late,
and the agents get y, w± taken at the plant's own end-of-step box position θ + θ'h instead
of the agents' θ(t+h). `HostJacobi` below is the hosts' exchange in our master's terms. With it
our master (run_case, the fmi engine) must match every host to 1e-9, and the test also checks
the one-step shift in the hosts' own data.

The FMUs get no special environment: each master runs with PATH=/usr/bin:/bin and no
virtual environment activated, so the gateway finds the build's libpython by itself.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING
from unittest import mock

import numpy as np
import pytest
from helpers import ROOT

from orchestrator.config.scenario import load_scenario
from orchestrator.export.systems import export_case
from orchestrator.run import runner

if TYPE_CHECKING:
    from orchestrator.run.master import Execution

HOSTS = Path(__file__).with_name("third_party_hosts.py")
STOP_TIME = 1.0  # 100 steps: ecos' command line divides by numSteps // 10 (SIGFPE below 10)
TOL = 1e-9
#: std::to_string(double) in ecos' CSV writer prints six decimals: half a unit of the sixth.
CSV_ROUNDING = 5e-7
N = 2
PLANT_OUT = ("w_norm", *(f"{v}[{i}]" for v in ("y", "w_minus", "w_plus") for i in (1, 2)))
AGENTS_OUT = tuple(f"{v}[{i}]" for v in ("theta", "theta_dot", "u", "f") for i in (1, 2))
#: Compared with our master: every output of both FMUs but the profile (recorded as is).
COMPARED = (*(f"plant.{v}" for v in PLANT_OUT), *(f"agents.{v}" for v in AGENTS_OUT))
#: Also recorded from the hosts: inputs, for the shift checks.
INPUTS = tuple(f"plant.u[{i}]" for i in (1, 2))
HOST_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}


class HostJacobi:
    """libcosim's and ecos's fixed-step algorithm in our master's terms.

    Both FMUs step from the inputs set so far; right after, every connected output is read,
    and only then are the inputs set (so y is read before θ changes and u before y changes).
    `sets_now`: set the inputs at the end of the step, before the observers read (ecos); else
    keep them until just before the next fmi2DoStep (libcosim's set cache), so the observers
    see the outputs as read after fmi2DoStep. The FMUs receive the same calls either way.
    """

    name = "host-jacobi"

    def __init__(self, sets_now: bool) -> None:
        self.sets_now = sets_now
        self.pending: list | None = None

    def _set_pending(self, execution: Execution) -> None:
        for link, values in self.pending or []:
            execution.slaves[link.dst].set(link.dst_names, values)
        self.pending = None

    def step(self, execution: Execution, k: int) -> None:
        t, h = execution.time(k), execution.step_size
        slaves = execution.slaves
        # Before step 0 our initialisation has set every input already, to the values the
        # hosts' initialisation transfers (they agree when leaving initialisation mode does not
        # change the outputs, as here).
        self._set_pending(execution)
        slaves["plant"].do_step(t, h)
        slaves["agents"].do_step(t, h)
        links = execution.coupling.links  # positions, sensing, actuation
        self.pending = [(link, slaves[link.src].get(link.src_names)) for link in links]
        if self.sets_now:
            self._set_pending(execution)


def short_case(scheme: str = "jacobi"):
    case = load_scenario(ROOT / "scenarios" / "paper.toml").case("mobile")
    master = dataclasses.replace(case.master, stop_time=STOP_TIME, scheme=scheme, interpolate=False)
    return dataclasses.replace(case, master=master)


def ours(case, fmus, algorithm=None) -> np.ndarray:
    """Our master on the case; with `algorithm`, that one instead of the case's scheme."""
    if algorithm is None:
        run = runner.run_case(case, "fmi", fmus)
    else:
        with mock.patch.object(runner, "make_algorithm", return_value=algorithm):
            run = runner.run_case(case, "fmi", fmus)
    assert run.ok, run.error
    return run.result


def read_host_csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {name: np.asarray(data[name], dtype=float) for name in data.dtype.names}


def worst(host: dict[str, np.ndarray], result: np.ndarray, rows: slice) -> tuple[float, str]:
    """Largest |host − ours| over the compared outputs, and where."""
    diffs = {
        col: float(np.max(np.abs(host[col] - result[col.split(".", 1)[1]][rows])))
        for col in COMPARED
    }
    col = max(diffs, key=diffs.get)
    return diffs[col], col


def run_host(*args: str) -> None:
    res = subprocess.run(
        [sys.executable, str(HOSTS), *args],
        env=HOST_ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"


@pytest.fixture(scope="module")
def case():
    return short_case()


@pytest.fixture(scope="module")
def exported(case, paper_fmus, tmp_path_factory):
    return export_case(case, paper_fmus, tmp_path_factory.mktemp("export"))


@pytest.fixture(scope="module")
def gamma(case) -> np.ndarray:
    return np.array([[case.agents[f"Gamma[{i},{j}]"] for j in (1, 2)] for i in (1, 2)])


@pytest.fixture(scope="module")
def ours_libcosim(case, paper_fmus):
    """Our master with the hosts' exchange, observed as libcosim observes (before the sets)."""
    return ours(case, paper_fmus, HostJacobi(sets_now=False))


@pytest.fixture(scope="module")
def ours_ecos(case, paper_fmus):
    """Our master with the hosts' exchange, observed as ecos observes (after the sets)."""
    return ours(case, paper_fmus, HostJacobi(sets_now=True))


@pytest.fixture(scope="module")
def ours_jacobi(case, paper_fmus):
    return ours(case, paper_fmus)


@pytest.mark.parametrize("system", ["osp", "ssp"])
def test_libcosim_matches_our_master_with_the_hosts_exchange(
    system, case, exported, gamma, ours_libcosim, ours_jacobi, tmp_path
):
    path = exported.osp if system == "osp" else exported.flat_ssp
    out = tmp_path / "libcosim.csv"
    n = case.master.n_steps
    run_host("libcosim", str(path), str(out), str(n), *COMPARED, *INPUTS)
    host = read_host_csv(out)
    # libcosim initialises in its first step: rows are t1..tN.
    np.testing.assert_allclose(host["time"], ours_libcosim["time"][1:], rtol=0, atol=1e-12)
    got, where = worst(host, ours_libcosim, slice(1, None))
    print(
        f"\nlibcosim ({system}): largest |libcosim − our master (host exchange)| = {got:.3e} ({where})"
    )
    assert got <= TOL

    # The expected difference from our Jacobi: the actuation arrives one step late. In the
    # host's own records, the plant's input u at t_k is the agents' output at t_(k−1), and the
    # agents' u at t_k is −Γ y with the plant's y at t_(k−1) (law theorem1, R = ∞).
    u = np.column_stack([host[f"agents.u[{i}]"] for i in (1, 2)])
    u_plant = np.column_stack([host[f"plant.u[{i}]"] for i in (1, 2)])
    y = np.column_stack([host[f"plant.y[{i}]"] for i in (1, 2)])
    assert np.array_equal(u_plant[1:], u[:-1])
    np.testing.assert_allclose(u[1:], -(y[:-1] @ gamma.T), rtol=0, atol=1e-12)
    off, where = worst(host, ours_jacobi, slice(1, None))
    w_off = float(np.max(np.abs(host["plant.w_norm"] - ours_jacobi["w_norm"][1:])))
    print(
        f"libcosim ({system}): largest |libcosim − our Jacobi| = {off:.3e} ({where}); "
        f"in ‖w‖ {w_off:.3e}, as expected"
    )
    assert off > 1e3 * TOL


def test_ecos_library_matches_our_master_with_the_hosts_exchange(
    case, exported, ours_ecos, tmp_path
):
    """ecospy's library is the engine of the `ecos` command line, read at full precision."""
    out = tmp_path / "ecos.csv"
    m = case.master
    run_host(
        "ecos", str(exported.flat_ssp), str(out), str(m.n_steps), repr(m.step), case.name, *COMPARED
    )
    host = read_host_csv(out)
    assert len(host["time"]) == m.n_steps + 1  # t0 included
    # ecos sums its clock step by step; ours is t0 + k h.
    np.testing.assert_allclose(host["time"], ours_ecos["time"], rtol=0, atol=1e-12)
    got, where = worst(host, ours_ecos, slice(None))
    print(f"\necos (library): largest |ecos − our master (host exchange)| = {got:.3e} ({where})")
    assert got <= TOL


@pytest.fixture(scope="module")
def ecos_cli(tmp_path_factory) -> Path:
    """The `ecos` executable of the ecospy wheel (shipped without its exec bit: copied)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        pytest.fail("ecospy is not installed (pip install -e '.[test]')")
    shipped = Path(spec.origin).parent / "binaries" / "ecos"
    exe = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copyfile(shipped, exe)
    exe.chmod(0o755)
    return exe


def test_ecos_command_line_runs_the_ssp(case, exported, ours_ecos, ecos_cli, tmp_path):
    m = case.master
    res = subprocess.run(
        [
            str(ecos_cli),
            "simulate",
            "--path",
            str(exported.flat_ssp),
            "--stepSize",
            repr(m.step),
            # ecos steps while t + h <= stop with t summed in floating point (0.99000000000000066
            # + 0.01 > 1): half a step more gives every step.
            "--stopTime",
            repr(m.stop_time + m.step / 2),
            "--parameterSet",
            case.name,
            "--logLevel",
            "warn",
        ],
        cwd=tmp_path,
        env=HOST_ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if "libtbb.so.12" in res.stderr:
        pytest.fail(f"ecos needs Debian's libtbb12 (make test installs it): {res.stderr}")
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"
    # The CSV is <ssp stem>.csv in the working folder; ", " separates (names hold commas).
    lines = (tmp_path / f"{exported.flat_ssp.stem}.csv").read_text().splitlines()
    header = lines[0].split(", ")
    rows = [dict(zip(header, line.split(", "), strict=True)) for line in lines[1:]]
    assert [int(r["iterations"]) for r in rows] == list(range(m.n_steps + 1))
    # The SSP's parameter set reached the FMUs with its types.
    last = rows[-1]
    assert last["agents::law[STR]"] == "theorem1"
    assert last["plant::n_cells[INT]"] == str(case.plant["n_cells"])
    assert float(last["agents::R[REAL]"]) == sys.float_info.max  # ∞ in the SSD: see export.py
    assert float(last["plant::a1[REAL]"]) == 0.003
    got = 0.0
    for col in COMPARED:
        component, var = col.split(".", 1)
        printed = np.array([float(r[f"{component}::{var}[REAL]"]) for r in rows])
        assert np.all(np.isfinite(printed)), col
        got = max(got, float(np.max(np.abs(printed - ours_ecos[var]))))
    print(f"\necos (command line): largest |CSV − our master (host exchange)| = {got:.3e}")
    assert got <= CSV_ROUNDING + TOL
