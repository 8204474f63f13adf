"""Every case's export in third-party masters — libcosim, ecos (library and command line),
fmu-manipulation-toolbox's container, cofmupy and sofirpy — against our master run with the
same exchange, to 1e-12 relative; and each case runs as itself in each of them.

What the hosts do, read in their sources:

- libcosim, `src/cosim/algorithm/fixed_step_algorithm.cpp` (`do_step`, `calculate_and_transfer`)
  and `src/cosim/slave_simulator.cpp` (`do_step`): every slave steps; each sets the inputs
  cached since the last transfer, calls fmi2DoStep and reads its variables. Only after all
  have stepped are the outputs copied into the connected inputs' caches, which reach the FMUs
  just before their next fmi2DoStep. Its observers see the values read right after
  fmi2DoStep. It never calls fmi2SetRealInputDerivatives.
- ecos, `src/ecos/algorithm/fixed_step_algorithm.cpp` and `src/ecos/simulation.cpp`: the same
  for each instance, then every connection transfers, then every instance sets the transferred
  inputs and reads its outputs again; its CSV and `get_real` report those re-read values.
- fmu-manipulation-toolbox 2.0's container (`container.c`), in its default "parallel" mode:
  every embedded FMU steps from the inputs set so far, then the container reads all their
  outputs and sets the connected inputs before the next step. (`-sequential` is ignored for an
  .ssp.)
- cofmupy 1.0.0 (`DefaultMaster.do_step`, cosim_method "jacobi"): every FMU steps, then the
  outputs are read and kept as the next step's inputs. Every input starts at 0 unless the
  FMU's "initialization" gives it.
- sofirpy 1.0.2 (`Simulator.simulate`): every FMU steps, then the connections are walked in
  the order of `connections_config`, each reading its output and setting its input at once.
  Nothing is exchanged before the first step: the inputs start at their start values.

So the hosts differ from our Jacobi and Gauss–Seidel (`orchestrator.run.master`) by design: the
plant gets u one step late, and the agents get y, w± taken at the plant's own end-of-step box
position. `HostExchange` is each host's exchange in our master's terms: with it our master
(run_case, the fmi engine) must match every host to TOL relative to each output's range.

The FMUs get no special environment: each master runs with PATH=/usr/bin:/bin and no
virtual environment activated, so the FMU runtime finds its Python by itself. Each host is
given only what `dps-cosim export` wrote and what its documentation asks for.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import itertools
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING
from unittest import mock
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from helpers import PAPER, ROOT
from no_python import namespace_refusal, run_without_python

from orchestrator.config.scenario import load_scenario
from orchestrator.export.systems import export_case
from orchestrator.run import runner

if TYPE_CHECKING:
    from orchestrator.run.coupling import Link
    from orchestrator.run.master import Execution

HOSTS = Path(__file__).with_name("third_party_hosts.py")
#: The venv `make test` gives cofmupy (it pins pythonfmu 0.6.3 and fmpy 0.3.20).
COFMUPY_PYTHON = Path(os.environ.get("DPS_COFMUPY_PYTHON", ROOT / ".venv-cofmupy/bin/python"))
STOP_TIME = 0.2  # 20 steps: ecos' command line divides by numSteps // 10 (SIGFPE below 10)
#: Largest |host − ours| relative to the largest |ours| of that output over the run.
TOL = 1e-12
#: std::to_string(double) in ecos' CSV writer prints six decimals: half a unit of the sixth.
CSV_ROUNDING = 5e-7
CASES = tuple(load_scenario(PAPER).cases)
PLANT_OUT = ("w_norm", *(f"{v}[{i}]" for v in ("y", "w_minus", "w_plus") for i in (1, 2)))
AGENTS_OUT = tuple(f"{v}[{i}]" for v in ("theta", "theta_dot", "u", "f") for i in (1, 2))
#: Compared with our master: every output of both FMUs but the profile.
COMPARED = (*(f"plant.{v}" for v in PLANT_OUT), *(f"agents.{v}" for v in AGENTS_OUT))
#: Also recorded from libcosim: the plant's inputs, for the one-step shift check.
INPUTS = tuple(f"plant.u[{i}]" for i in (1, 2))
HOST_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}
#: The largest relative difference seen per host over the cases (printed at the end).
LARGEST: dict[str, tuple[float, str]] = {}


def _role(link: Link) -> str:
    if link.dst == "agents":
        return "sensing"  # y, w± → agents
    return "actuation" if "u[1]" in link.dst_names else "positions"  # u, or θ and θ' → plant


class HostExchange:
    """A third-party master's fixed-step exchange in our master's terms (an `Algorithm`).

    Each step runs `ops` in order: ("step", slave) steps the slave from t_k; ("pull", link)
    reads the link's source outputs now and keeps them for its destination; ("push", slave)
    sets on the slave what was pulled for it; ("xfer", link) reads and sets at once. Links
    are named by their role: positions (θ, θ'), sensing (y, w±), actuation (u). Our
    observers record after the last op. Before step 0 our initialisation has set every input
    to the consistent t0 values, which is what each host starts from too.
    """

    name = "host-exchange"

    def __init__(self, ops: tuple[tuple[str, str], ...]) -> None:
        self.ops = ops
        self.pending: dict[str, list[tuple[Link, np.ndarray]]] = {"plant": [], "agents": []}

    def step(self, execution: Execution, t: float, h: float) -> None:
        slaves = execution.slaves
        links = {_role(link): link for link in execution.coupling.links}
        for op, arg in self.ops:
            if op == "step":
                slaves[arg].do_step(t, h)
            elif op == "push":
                for link, values in self.pending[arg]:
                    slaves[link.dst].set(link.dst_names, values)
                self.pending[arg] = []
            elif op == "pull":
                link = links[arg]
                self.pending[link.dst].append((link, slaves[link.src].get(link.src_names)))
            else:
                link = links[arg]
                slaves[link.dst].set(link.dst_names, slaves[link.src].get(link.src_names))


_PUSH = (("push", "plant"), ("push", "agents"))
_STEP = (("step", "plant"), ("step", "agents"))
_PULL = (("pull", "positions"), ("pull", "sensing"), ("pull", "actuation"))
#: Exchange name -> the ops of one step.
EXCHANGES: dict[str, tuple[tuple[str, str], ...]] = {
    # libcosim, the container's default, cofmupy: observed before the pending sets.
    "jacobi-late": (*_PUSH, *_STEP, *_PULL),
    # ecos: the same, observed after the sets.
    "jacobi-late-set": (*_STEP, *_PULL, *_PUSH),
    # sofirpy: connection by connection, grouped by the input's component (plant first).
    "per-connection": (*_STEP, ("xfer", "positions"), ("xfer", "actuation"), ("xfer", "sensing")),
}


def short_case(name: str):
    case = load_scenario(PAPER).case(name)
    master = dataclasses.replace(case.master, stop_time=STOP_TIME, interpolate=False)
    return dataclasses.replace(case, master=master)


_OURS: dict[tuple[str, str], np.ndarray] = {}


def ours(case, fmus, exchange: str) -> np.ndarray:
    """Our master on the case with a host's exchange ("jacobi": our own Jacobi); cached."""
    key = (case.name, exchange)
    if key not in _OURS:
        if exchange == "jacobi":
            jacobi = dataclasses.replace(
                case, master=dataclasses.replace(case.master, scheme="jacobi")
            )
            run = runner.run_case(jacobi, "fmi", fmus)
        else:
            algorithm = HostExchange(EXCHANGES[exchange])
            with mock.patch.object(runner, "make_algorithm", return_value=algorithm):
                run = runner.run_case(case, "fmi", fmus)
        assert run.ok, run.error
        _OURS[key] = run.result
    return _OURS[key]


def read_host_csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {name: np.atleast_1d(np.asarray(data[name], dtype=float)) for name in data.dtype.names}


def relative(host: np.ndarray, mine: np.ndarray) -> float:
    """max |host − mine| over the largest |mine| (absolute where mine is all zero)."""
    scale = float(np.max(np.abs(mine)))
    return float(np.max(np.abs(host - mine))) / (scale if scale > 0 else 1.0)


def worst(
    host: dict, result: np.ndarray, rows: slice, columns: dict[str, str]
) -> tuple[float, str]:
    """Largest relative |host − ours| over `columns` (host column -> our column), and where."""
    diffs = {col: relative(host[col], result[ours_col][rows]) for col, ours_col in columns.items()}
    col = max(diffs, key=diffs.__getitem__)
    return diffs[col], col


def compared(names=COMPARED) -> dict[str, str]:
    return {name: name.split(".", 1)[1] for name in names}


def note(host: str, case: str, got: float, where: str) -> None:
    print(
        f"\n{host} on {case}: largest |{host} − our master (same exchange)| = {got:.3e} ({where})"
    )
    if got >= LARGEST.get(host, (-1.0, ""))[0]:
        LARGEST[host] = (got, f"{case}: {where}")


def run_host(*args: str, python: Path | str = sys.executable) -> None:
    res = subprocess.run(
        [str(python), str(HOSTS), *args],
        env=HOST_ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"


@pytest.fixture(scope="module", params=CASES)
def case(request):
    return short_case(request.param)


@pytest.fixture(scope="module")
def exported(case, paper_fmus, tmp_path_factory):
    return export_case(case, paper_fmus, tmp_path_factory.mktemp(f"export_{case.name}"))


def test_the_cases_differ_so_each_comparison_tells_them_apart(paper_fmus):
    """A host that ran another case (or the FMUs' defaults) would fail the comparisons below."""
    results = {name: ours(short_case(name), paper_fmus, "jacobi-late") for name in CASES}
    for a, b in itertools.combinations(CASES, 2):
        got, where = worst(
            {f"x.{v}": results[a][v] for v in (*PLANT_OUT, *AGENTS_OUT)},
            results[b],
            slice(None),
            {f"x.{v}": v for v in (*PLANT_OUT, *AGENTS_OUT)},
        )
        assert got > 1e6 * TOL, f"{a} and {b} give the same outputs ({where}: {got:.1e})"


@pytest.mark.parametrize("system", ["osp", "ssp"])
def test_libcosim(system, case, exported, paper_fmus, tmp_path):
    path = exported.osp if system == "osp" else exported.flat_ssp
    out = tmp_path / "libcosim.csv"
    n = case.master.n_steps
    run_host("libcosim", str(path), str(out), str(n), *COMPARED, *INPUTS)
    host = read_host_csv(out)
    mine = ours(case, paper_fmus, "jacobi-late")
    # libcosim initialises in its first step: rows are t1..tN.
    np.testing.assert_allclose(host["time"], mine["time"][1:], rtol=0, atol=1e-12)
    got, where = worst(host, mine, slice(1, None), compared())
    note(f"libcosim ({system})", case.name, got, where)
    assert got <= TOL
    # In the host's own records the plant's input u at t_k is the agents' output at t_(k−1).
    u = np.column_stack([host[f"agents.u[{i}]"] for i in (1, 2)])
    u_plant = np.column_stack([host[f"plant.u[{i}]"] for i in (1, 2)])
    assert np.array_equal(u_plant[1:], u[:-1])


def test_libcosim_differs_from_our_jacobi_by_the_late_actuation(paper_fmus, tmp_path):
    """The expected difference: with u one step late, u(t_k) = −Γ y(t_(k−1)) (law theorem1,
    R = ∞), and the outputs are far from our own Jacobi's."""
    case = short_case("mobile")
    exported = export_case(case, paper_fmus, tmp_path / "export")
    out = tmp_path / "libcosim.csv"
    run_host("libcosim", str(exported.osp), str(out), str(case.master.n_steps), *COMPARED)
    host = read_host_csv(out)
    gamma = np.array([[case.agents[f"Gamma[{i},{j}]"] for j in (1, 2)] for i in (1, 2)])
    u = np.column_stack([host[f"agents.u[{i}]"] for i in (1, 2)])
    y = np.column_stack([host[f"plant.y[{i}]"] for i in (1, 2)])
    np.testing.assert_allclose(u[1:], -(y[:-1] @ gamma.T), rtol=0, atol=1e-12)
    off, where = worst(host, ours(case, paper_fmus, "jacobi"), slice(1, None), compared())
    print(f"\nlibcosim − our Jacobi: {off:.3e} relative ({where}), as expected")
    assert off > 1e3 * TOL


def test_ecos_library(case, exported, paper_fmus, tmp_path):
    """ecospy's library is the engine of the `ecos` command line, read at full precision."""
    out = tmp_path / "ecos.csv"
    m = case.master
    args = (str(m.n_steps), repr(m.step), case.name, *COMPARED)
    run_host("ecos", str(exported.flat_ssp), str(out), *args)
    host = read_host_csv(out)
    mine = ours(case, paper_fmus, "jacobi-late-set")
    assert len(host["time"]) == m.n_steps + 1  # t0 included
    # ecos sums its clock step by step; ours is t0 + k h.
    np.testing.assert_allclose(host["time"], mine["time"], rtol=0, atol=1e-12)
    got, where = worst(host, mine, slice(None), compared())
    note("ecos (library)", case.name, got, where)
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


def ecos_command(ecos_cli: Path, ssp: Path, case) -> list[str]:
    """`ecos simulate` of an exported .ssp with the case's step and parameter set."""
    m = case.master
    return [
        str(ecos_cli),
        "simulate",
        "--path",
        str(ssp),
        "--stepSize",
        repr(m.step),
        # ecos steps while t + h <= stop with t summed in floating point: half a step more
        # gives every step.
        "--stopTime",
        repr(m.stop_time + m.step / 2),
        "--parameterSet",
        case.name,
        "--logLevel",
        "warn",
    ]


def test_ecos_command_line(case, exported, paper_fmus, ecos_cli, tmp_path):
    m = case.master
    res = subprocess.run(
        ecos_command(ecos_cli, exported.flat_ssp, case),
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
    assert last["agents::law[STR]"] == case.agents["law"]
    assert last["plant::n_cells[INT]"] == str(case.plant["n_cells"])
    assert float(last["agents::R[REAL]"]) == sys.float_info.max  # ∞ in the SSD: see export.py
    assert float(last["plant::a1[REAL]"]) == case.plant["a1"]
    mine = ours(case, paper_fmus, "jacobi-late-set")
    got = 0.0
    for col in COMPARED:
        component, var = col.split(".", 1)
        printed = np.array([float(r[f"{component}::{var}[REAL]"]) for r in rows])
        assert np.all(np.isfinite(printed)), col
        got = max(got, float(np.max(np.abs(printed - mine[var]))))
    print(f"\necos (command line) on {case.name}: largest |CSV − our master| = {got:.3e}")
    if got >= LARGEST.get("ecos (CSV, absolute)", (-1.0, ""))[0]:
        LARGEST["ecos (CSV, absolute)"] = (got, f"{case.name}: six decimals")
    assert got <= CSV_ROUNDING


def test_fmu_manipulation_toolbox_container(case, exported, paper_fmus, tmp_path):
    """A container built from the exported .ssp (whose parameters it drops: the FMUs' defaults
    are the case), its system outputs recorded by fmpy. (fmucontainer 2.0 ignores
    -sequential for an .ssp: its -dump-json says sequential=false.)"""
    out = tmp_path / "container.csv"
    m = case.master
    run_host("fmucontainer", str(exported.ssp), str(out), str(m.n_steps), repr(m.step), "parallel")
    host = read_host_csv(out)
    outputs = ("w_norm", *(f"{v}[{i}]" for v in ("theta", "u", "y") for i in (1, 2)))
    assert sorted(host) == sorted(("time", *outputs))
    mine = ours(case, paper_fmus, "jacobi-late")
    np.testing.assert_allclose(host["time"], mine["time"], rtol=0, atol=1e-12)
    got, where = worst(host, mine, slice(None), {name: name for name in outputs})
    note("fmucontainer", case.name, got, where)
    assert got <= TOL


def test_fmutool_checks_both_fmus(exported):
    fmutool = Path(sys.executable).with_name("fmutool")
    for fmu in exported.fmus.values():
        res = subprocess.run(
            [str(fmutool), "-input", str(fmu), "-check"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        log = res.stdout + res.stderr
        assert res.returncode == 0, log
        assert "seems to be compliant with FMI-2.0" in log, log
        assert "No semantic error" in log, log
        assert "ERROR" not in log, log


def test_cofmupy(case, exported, paper_fmus, tmp_path):
    if not COFMUPY_PYTHON.is_file():
        pytest.fail(f"no cofmupy venv at {COFMUPY_PYTHON} (make test creates it)")
    out = tmp_path / "cofmupy.csv"
    m = case.master
    run_host(
        "cofmupy",
        str(exported.flat_ssp),
        str(out),
        str(m.n_steps),
        repr(m.step),
        python=COFMUPY_PYTHON,
    )
    host = read_host_csv(out)
    mine = ours(case, paper_fmus, "jacobi-late")
    # cofmupy sums its clock step by step.
    np.testing.assert_allclose(host["time"], mine["time"][1:], rtol=0, atol=1e-12)
    got, where = worst(host, mine, slice(1, None), compared())
    note("cofmupy", case.name, got, where)
    assert got <= TOL


def test_sofirpy(case, exported, paper_fmus, tmp_path):
    out = tmp_path / "sofirpy.csv"
    m = case.master
    run_host("sofirpy", str(exported.flat_ssp), str(out), str(m.n_steps), repr(m.step))
    host = read_host_csv(out)
    mine = ours(case, paper_fmus, "per-connection")
    np.testing.assert_allclose(host["time"], mine["time"], rtol=0, atol=1e-12)
    got, where = worst(host, mine, slice(None), compared())
    note("sofirpy", case.name, got, where)
    assert got <= TOL


# -- standalone FMUs (`dps-cosim export --standalone`) -----------------------------------------
# On one case: the same host on the default export and on the standalone one must agree bit for
# bit. libcosimpy and ecospy run the FMUs inside a Python process (a Python host: the host's
# interpreter runs the model); the `ecos` command line is a C++ host without Python, run where
# no Python can be found (tests/no_python.py).


@pytest.fixture(scope="module")
def standalone_exports(paper_fmus, standalone_fmus, tmp_path_factory):
    case = short_case("mobile")
    return case, {
        kind: export_case(case, fmus, tmp_path_factory.mktemp(f"export_{kind}"))
        for kind, fmus in (("default", paper_fmus), ("standalone", standalone_fmus))
    }


def test_a_standalone_export_carries_the_standalone_fmus_in_the_ssp_and_beside_the_osp_file(
    standalone_exports,
):
    """Each exported FMU, in both .ssp archives and beside the OSP file: needsExecutionTool
    false, its bundle's libpython and resources/dps_python.txt with standalone=1."""
    _, exports = standalone_exports
    exported = exports["standalone"]
    libpython = f"resources/python/lib/libpython{sys.version_info.major}.{sys.version_info.minor}"

    def check(fmu: zipfile.ZipFile, where: str) -> None:
        md = ET.fromstring(fmu.read("modelDescription.xml"))
        assert md.find("CoSimulation").get("needsExecutionTool") == "false", where
        assert "standalone=1" in fmu.read("resources/dps_python.txt").decode().split(), where
        assert any(n.startswith(libpython) for n in fmu.namelist()), where

    assert set(exported.fmus) == {"plant", "agents"}
    for path in exported.fmus.values():
        assert path.parent == exported.osp.parent
        with zipfile.ZipFile(path) as fmu:
            check(fmu, str(path))
    for ssp in (exported.ssp, exported.flat_ssp):
        with zipfile.ZipFile(ssp) as archive:
            members = [n for n in archive.namelist() if n.endswith(".fmu")]
            assert len(members) == 2, (ssp, members)
            for member in members:
                with zipfile.ZipFile(io.BytesIO(archive.read(member))) as fmu:
                    check(fmu, f"{ssp}!{member}")


def test_libcosim_runs_the_standalone_fmus_as_the_default_ones(standalone_exports, tmp_path):
    case, exports = standalone_exports
    out = {}
    for kind, exported in exports.items():
        out[kind] = tmp_path / f"{kind}.csv"
        run_host("libcosim", str(exported.osp), str(out[kind]), str(case.master.n_steps), *COMPARED)
    assert out["standalone"].read_text() == out["default"].read_text()  # 17 digits each
    assert len(read_host_csv(out["standalone"])["time"]) == case.master.n_steps


def test_ecos_runs_the_standalone_fmus_as_the_default_ones(standalone_exports, tmp_path):
    """ecospy's library at full precision."""
    case, exports = standalone_exports
    out = {}
    m = case.master
    for kind, exported in exports.items():
        out[kind] = tmp_path / f"{kind}.csv"
        args = (str(m.n_steps), repr(m.step), case.name, *COMPARED)
        run_host("ecos", str(exported.flat_ssp), str(out[kind]), *args)
    assert out["standalone"].read_text() == out["default"].read_text()


def test_the_ecos_command_line_runs_the_standalone_fmus_where_no_python_can_be_found(
    standalone_exports, ecos_cli, tmp_path
):
    refusal = namespace_refusal()
    if refusal is not None:  # its maps cannot be read (the C host's test reads its own)
        pytest.skip(f"no mount namespace ({refusal}): ecos cannot be run without Python here")
    case, exports = standalone_exports
    csv = {}
    for kind, exported in exports.items():
        work = tmp_path / kind
        work.mkdir()
        command = ecos_command(ecos_cli, exported.flat_ssp, case)
        if kind == "default":  # needs a Python: run as the tests above do
            res = subprocess.run(
                command, cwd=work, env=HOST_ENV, capture_output=True, text=True, timeout=300
            )
        else:
            res, how = run_without_python(command, "ecos command line", cwd=work, timeout=300)
            print(f"\necos, standalone FMUs, {how}")
        assert res.returncode == 0, (
            f"{kind}: exit {res.returncode}\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"
        )
        csv[kind] = (work / f"{exported.flat_ssp.stem}.csv").read_text()
    assert csv["standalone"] == csv["default"]
    assert len(csv["standalone"].splitlines()) == case.master.n_steps + 2  # header, t0..tN
