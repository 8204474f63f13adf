"""The FMUs in a C host where no Python runs: unzip, dlopen RTLD_LOCAL, full FMI call sequence."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import no_python
import numpy as np
import pytest
from fmpy import read_model_description
from helpers import ROOT
from no_python import foreign_mappings, run_without_python

from orchestrator.config.scenario import load_scenario
from orchestrator.run.coupling import CONNECTIONS
from orchestrator.run.runner import run_case

HOST_SOURCE = ROOT / "tests" / "chost" / "fmi_host.c"
GROUPS = {
    "theta": "positions",
    "theta_dot": "positions",
    "u": "actuation",
    "y": "sensing",
    "w_minus": "sensing",
    "w_plus": "sensing",
}
RECORD = (
    "w_norm",
    "theta[1]",
    "theta[2]",
    "theta_dot[1]",
    "y[1]",
    "y[2]",
    "u[1]",
    "u[2]",
    "f[1]",
    "w_profile[30]",
)


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    """The C host, compiled with gcc against fmpy's FMI headers."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is needed to build the C host")
    out = tmp_path_factory.mktemp("chost") / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [
            gcc,
            "-std=c11",
            "-D_DEFAULT_SOURCE",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-I",
            str(headers),
            str(HOST_SOURCE),
            "-o",
            str(out),
            "-ldl",
        ],
        check=True,
    )
    return out


def _value(v, kind: str) -> str:
    if kind == "String":
        return str(v)
    if kind == "Integer":
        return str(int(v))
    return "inf" if math.isinf(v) else repr(float(v))


def write_plan(case, fmus: dict[str, Path], work: Path, t_end: float, step: float) -> Path:
    """The C host's plan: both FMUs, every parameter of the case, the links, the records."""
    md = {name: read_model_description(str(path)) for name, path in fmus.items()}
    vr = {name: {v.name: v for v in m.modelVariables} for name, m in md.items()}
    lines = []
    for name, path in fmus.items():
        lines.append(
            f"fmu {name} {path} {work / name} {md[name].coSimulation.modelIdentifier} "
            f"{md[name].guid}"
        )
    for fmu, params in (("plant", case.plant), ("agents", case.agents)):
        for key, value in params.items():
            var = vr[fmu][key]
            lines.append(
                f"param {fmu} {var.valueReference} {var.type[0].lower()} {_value(value, var.type)}"
            )
    n = case.master.n_agents
    for src, sv, dst, dv in CONNECTIONS:
        for i in range(1, n + 1):
            lines.append(
                f"link {GROUPS[sv]} {src} {vr[src][f'{sv}[{i}]'].valueReference} "
                f"{dst} {vr[dst][f'{dv}[{i}]'].valueReference}"
            )
    for col in RECORD:
        fmu = "agents" if col.split("[")[0] in ("theta", "theta_dot", "u", "f") else "plant"
        lines.append(f"record {col} {fmu} {vr[fmu][col].valueReference}")
    lines += [f"run 0 {t_end!r} {step!r}", f"out {work / 'c_host.csv'}"]
    plan = work / "plan.txt"
    plan.write_text("\n".join(lines) + "\n")
    return plan


@pytest.mark.parametrize("case_name", ["mobile", "mobile_tau_varying"])
def test_c_host_matches_the_fmpy_master(c_host, paper_fmus, tmp_path, case_name):
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    case = sc.case(case_name)
    case = dataclasses.replace(
        case,
        master=dataclasses.replace(
            case.master, stop_time=3.0, scheme="gauss-seidel", interpolate=False
        ),
    )
    plan = write_plan(case, paper_fmus, tmp_path, 3.0, case.master.step)
    # No Python runs in this process and no virtual environment is on PATH.
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}
    res = subprocess.run(
        [str(c_host), str(plan)], env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert "300 steps done" in res.stdout
    got = np.genfromtxt(tmp_path / "c_host.csv", delimiter=",", names=True, deletechars="")
    ours = run_case(case, "fmi", paper_fmus).result
    assert np.array_equal(got["time"], ours["time"])
    worst = max(float(np.max(np.abs(got[c] - ours[c]))) for c in RECORD)
    print(f"{case_name}: largest |C host − fmpy master| over {len(RECORD)} outputs: {worst:.3e}")
    assert worst <= 1e-12


def test_c_host_paths_are_never_shell_text(c_host, paper_fmus, tmp_path):
    """Defect 8 of the hardening issue: FMU and extraction paths holding quotes, `$( )` and `;`
    reach unzip as arguments, so nothing they spell is run."""
    hostile = tmp_path / "q'$(touch${IFS}PWNED)';touch${IFS}PWNED2;'q"
    hostile.mkdir()
    fmus = {}
    for name, path in paper_fmus.items():
        fmus[name] = hostile / path.name
        shutil.copyfile(path, fmus[name])
    case = load_scenario(ROOT / "scenarios" / "paper.toml").case("mobile")
    case = dataclasses.replace(case, master=dataclasses.replace(case.master, stop_time=0.05))
    plan = write_plan(case, fmus, hostile, 0.05, case.master.step)
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}
    res = subprocess.run(
        [str(c_host), str(plan)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert "5 steps done" in res.stdout
    assert not list(tmp_path.rglob("PWNED*")), "a path was run as a shell command"
    assert (hostile / "plant" / "modelDescription.xml").is_file()


def test_standalone_fmus_run_where_no_python_can_be_found(
    c_host, paper_fmus, standalone_fmus, tmp_path, monkeypatch
):
    """The standalone FMUs in the C host, with every Python of the machine hidden (see
    tests/no_python.py) and PYTHON* variables and a user site set that would break or mark an
    interpreter reading them, give the default FMUs' outputs bit for bit; the host maps no
    libpython, extension module or library from outside the FMUs' folders (but glibc and the
    C++ runtime). Then once more as where namespaces are refused: with every Python in sight,
    the maps check alone."""
    case = load_scenario(ROOT / "scenarios" / "paper.toml").case("mobile")
    case = dataclasses.replace(
        case,
        master=dataclasses.replace(
            case.master, stop_time=1.0, scheme="gauss-seidel", interpolate=False
        ),
    )
    runs = {}
    for kind, fmus in (("default", paper_fmus), ("standalone", standalone_fmus)):
        work = tmp_path / kind
        work.mkdir()
        plan = write_plan(case, fmus, work, 1.0, case.master.step)
        with plan.open("a") as fh:
            # The agents FMU first: its bundle starts the interpreter, which then serves the
            # plant's imports too (numpy.fft, which the agents' model never imports).
            fh.write(f"maps {work / 'maps.txt'}\nfirst agents\n")
        runs[kind] = work, plan
    work, plan = runs["default"]
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}
    res = subprocess.run([str(c_host), str(plan)], env=env, capture_output=True, text=True)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    work, plan = runs["standalone"]
    # Python variables of the host's environment and the user site are not read: each of these
    # would stop or change an interpreter that read them, and each trap leaves a mark.
    marks = tmp_path / "marks"
    marks.mkdir()
    trap = tmp_path / "trap" / "numpy"
    trap.mkdir(parents=True)
    (trap / "__init__.py").write_text(
        f"open({str(marks / 'PYTHONPATH')!r}, 'w').close()\nraise ImportError('PYTHONPATH')\n"
    )
    user_site = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    for base in ("userbase", "home/.local"):  # $PYTHONUSERBASE, and ~/.local without it
        folder = tmp_path / base / user_site
        folder.mkdir(parents=True)
        mark = marks / base.replace("/", "_")
        (folder / "usercustomize.py").write_text(f"open({str(mark)!r}, 'w').close()\n")
    python_env = {
        "PYTHONHOME": "/nonexistent",
        "PYTHONPATH": str(trap.parent),
        "PYTHONSAFEPATH": "0",
        "PYTHONUSERBASE": str(tmp_path / "userbase"),
    }
    # The traps work: the base interpreter (a venv's has no user site), reading its environment
    # and user site, leaves every mark.
    base_python = (
        Path(sys.base_prefix) / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    )
    for env in (python_env, {"HOME": str(tmp_path / "home")}):
        subprocess.run(
            [str(base_python), "-c", "import numpy"],
            env={**env, "PYTHONHOME": sys.base_prefix},
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=60,
        )
    assert sorted(p.name for p in marks.iterdir()) == ["PYTHONPATH", "home_.local", "userbase"]
    for mark in marks.iterdir():
        mark.unlink()
    res, how = run_without_python(
        [str(c_host), str(plan)],
        "C host (tests/chost/fmi_host.c)",
        env=python_env,
        maps_checked=True,
    )
    print(f"\nstandalone FMUs in the C host, {how}")
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert "100 steps done" in res.stdout
    # Bit for bit: the host prints every value with 17 significant digits.
    default_csv = (runs["default"][0] / "c_host.csv").read_text()
    assert (work / "c_host.csv").read_text() == default_csv
    maps = (work / "maps.txt").read_text()
    assert foreign_mappings(maps, [work / "plant", work / "agents"], c_host) == []
    # What ran is the agents' bundle (the first FMU instantiated starts it; the plant's FMU
    # finds that interpreter): its libpython, numpy and the libraries it preloaded.
    bundle = work / "agents" / "resources" / "python"
    for name in (f"libpython{sys.version_info.major}.{sys.version_info.minor}.so", "libz.so.1"):
        assert f"{bundle}/lib/{name}" in maps, name
    assert (
        f"{bundle}/lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages/numpy/fft/"
        in maps
    )
    # Again as where namespaces are refused: every Python of the machine in sight, the maps
    # check alone; with no PYTHONUSERBASE, so that ~/.local's user site is the trap.
    monkeypatch.setattr(no_python, "namespace_refusal", lambda: "the test's second run")
    res, _ = run_without_python(
        [str(c_host), str(plan)],
        "C host, HOME with a user site",
        env={"HOME": str(tmp_path / "home")},
        maps_checked=True,
    )
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert (work / "c_host.csv").read_text() == default_csv
    assert sorted(p.name for p in marks.iterdir()) == []
    maps = (work / "maps.txt").read_text()
    assert foreign_mappings(maps, [work / "plant", work / "agents"], c_host) == []
