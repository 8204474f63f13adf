"""Standalone FMUs: the model's Python, traced and bundled, and how each kind of host runs it.

The C host where no Python can be found is in test_c_host.py, libcosim and ecos in
tests/orchestrator/export/test_third_party.py.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from helpers import PAPER

from fmus.common.model import Layout
from orchestrator.config.scenario import load_scenario
from orchestrator.errors import CoSimError
from orchestrator.fmu.elf import is_elf, read_elf
from orchestrator.fmu.extract import unpack
from orchestrator.fmu.slave import FmuSlave
from orchestrator.fmu.standalone import (
    DYNLOAD,
    LIB,
    MANIFEST_FILE,
    SITE,
    STDLIB_ZIP,
    SYSTEM_DIRS,
    SYSTEM_LIBRARIES,
    PythonInstallation,
    StandaloneError,
    Trace,
    _search_path,
    make_standalone,
    select,
    trace_plan,
)
from orchestrator.run.coupling import MODEL_CLASSES, sizes_of
from orchestrator.run.runner import run_case

MAJOR_MINOR = f"{sys.version_info.major}.{sys.version_info.minor}"
LIBPYTHON = f"resources/{LIB}/libpython{MAJOR_MINOR}.so.1.0"


def _manifest(fmu: Path) -> dict:
    with zipfile.ZipFile(fmu) as z:
        return json.loads(z.read(f"resources/{MANIFEST_FILE}"))


def _python_txt(fmu: Path) -> dict[str, list[str]]:
    with zipfile.ZipFile(fmu) as z:
        lines = z.read("resources/dps_python.txt").decode().splitlines()
    out: dict[str, list[str]] = {}
    for line in lines:
        key, _, value = line.partition("=")
        out.setdefault(key, []).append(value)
    return out


def test_a_standalone_fmu_declares_it_needs_no_execution_tool(standalone_fmus, paper_fmus):
    for model in ("plant", "agents"):
        alone = read_model_description(str(standalone_fmus[model])).coSimulation
        default = read_model_description(str(paper_fmus[model])).coSimulation
        assert alone.needsExecutionTool is False
        assert default.needsExecutionTool is True  # a default FMU needs a Python installed


@pytest.mark.parametrize("model", ["plant", "agents"])
def test_its_resources_carry_what_the_model_loads_and_no_more(standalone_fmus, model):
    fmu = standalone_fmus[model]
    manifest = _manifest(fmu)
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        members = {i.filename: i for i in z.infolist()}
        # Every file of the manifest is in the FMU with its size and hash.
        for rel, entry in manifest["files"].items():
            data = z.read(f"resources/{rel}")
            assert (
                len(data) == entry["size"] and hashlib.sha256(data).hexdigest() == entry["sha256"]
            )
        stdlib = set(zipfile.ZipFile(z.open(f"resources/{STDLIB_ZIP}")).namelist())
    assert LIBPYTHON in names and members[LIBPYTHON].external_attr >> 16 & 0o111
    # The standard library: the top-level modules and whole packages the model imports, with a
    # .pyc beside each module it loaded (the others are compiled if ever imported); not the rest.
    for module in ("json/decoder", "traceback", "encodings/__init__", "encodings/utf_8"):
        assert {f"{module}.py", f"{module}.pyc"} <= stdlib, module
    for module in ("json/tool", "encodings/cp1252"):  # in those packages, not loaded
        assert f"{module}.py" in stdlib and f"{module}.pyc" not in stdlib, module
    assert not any(n.startswith(("unittest/", "test/", "asyncio/", "tkinter/")) for n in stdlib)
    # The extension modules it loads: numpy's, and the standard library's it needs.
    site = f"resources/{SITE}"
    assert any(n.startswith(f"{site}/numpy/_core/_multiarray_umath.") for n in names)
    assert any(n.startswith(f"{site}/numpy.libs/libscipy_openblas") for n in names)
    assert any(n.startswith(f"resources/{DYNLOAD}/_json.") for n in names)
    assert f"{site}/numpy/__pycache__/__init__.{sys.implementation.cache_tag}.pyc" in names
    assert any(n.startswith(f"{site}/numpy-") and n.endswith(".dist-info/METADATA") for n in names)
    # numpy whole (FMUs in one process share the first one's numpy), but not its tests, C
    # headers or type stubs; no scipy at all.
    assert any(n.startswith(f"{site}/numpy/random/") for n in names)
    assert not any("/tests/" in n or n.endswith((".h", ".pyi")) for n in names if site in n)
    assert not any(n.startswith(f"{site}/scipy") for n in names)
    assert set(manifest["distributions"]) == {"numpy"}
    # pythonfmu's Python side comes with every pythonfmu FMU, in resources/pythonfmu.
    assert "resources/pythonfmu/fmi2slave.py" in names
    # dps_python.txt names the bundle, every path relative to resources/ and in the FMU.
    python = _python_txt(fmu)
    assert python["standalone"] == ["1"] and python["version"] == [MAJOR_MINOR]
    assert python["path"] == manifest["search_path"]
    for path in (*python["libpython"], *python["path"], *python["preload"]):
        member = f"resources/{path}"
        assert not path.startswith("/"), path
        assert member in names or any(n.startswith(member + "/") for n in names), path
    print(
        f"\n{fmu.name}: {manifest['traced_modules']} modules traced, "
        f"{manifest['stdlib_modules']} standard-library modules, preloads "
        f"{[Path(p).name for p in manifest['preload']]}, the host needs {manifest['host_requires']}"
    )


def test_nothing_in_the_bundle_points_outside_it(standalone_fmus, tmp_path):
    folder = unpack(standalone_fmus["plant"], tmp_path / "plant")
    bundle = folder / "resources" / "python"
    elves = [p for p in bundle.rglob("*") if p.is_file() and is_elf(p)]
    names = {read_elf(p).name for p in elves} | {p.name for p in elves}
    for path in elves:
        info = read_elf(path)
        for entry in info.search_path:
            if entry.startswith("$ORIGIN"):
                target = Path(os.path.normpath(entry.replace("$ORIGIN", str(path.parent), 1)))
                assert target.is_relative_to(bundle), (path, entry)
            else:
                assert entry in SYSTEM_DIRS, (path, entry)
        for needed in info.needed:
            assert needed in SYSTEM_LIBRARIES or needed in names, (path, needed)
    # No file the runtime reads names a path of the build machine.
    for name in ("dps_python.txt", "dps_environment.json", MANIFEST_FILE):
        text = (folder / "resources" / name).read_text()
        for where in {sys.prefix, sys.base_prefix, str(Path.home())}:
            assert where not in text, (name, where)


def test_the_same_inputs_give_the_same_bundle(paper_fmus, standalone_fmus, tmp_path):
    """Traced again from the default build of the same sources, the bundle is byte for byte
    the session's standalone build's (the manifest lists every file's SHA-256)."""
    folder = unpack(paper_fmus["plant"], tmp_path / "plant")
    for name in ("dps_environment.json", "requirements.txt"):  # the standalone build has none
        (folder / "resources" / name).unlink()
    layout = Layout.of(MODEL_CLASSES["plant"].variables, sizes_of("plant", 2, 101))
    again = make_standalone(folder, layout)
    assert again == _manifest(standalone_fmus["plant"])


def test_a_module_from_outside_the_installation_is_refused_by_name(tmp_path):
    trace = Trace(modules={"stray": "/opt/elsewhere/stray.py"}, opened=(), maps=(), statuses=(0,))
    with pytest.raises(StandaloneError, match=r"cannot be bundled: module stray \(/opt/elsewhere"):
        select(trace, PythonInstallation.current(), tmp_path)


def test_a_folder_with_spaces_is_refused_before_anything_runs(paper_fmus, tmp_path):
    folder = unpack(paper_fmus["plant"], tmp_path / "with space")
    layout = Layout.of(MODEL_CLASSES["plant"].variables, sizes_of("plant", 2, 101))
    with pytest.raises(StandaloneError, match=r"path with spaces: .*set TMPDIR"):
        trace_plan(folder, layout)


@pytest.mark.parametrize(
    ("dest", "search", "rewritten"),
    [
        # The build's lib folder, absolute (pyenv's lib-dynload): python/lib, from where it is.
        (f"{DYNLOAD}/_ctypes.so", ("/opt/python/3.11/lib",), "$ORIGIN/../.."),
        (f"{LIB}/libpython3.11.so.1.0", ("/opt/python/3.11/lib",), "$ORIGIN"),
        # numpy's own, inside the bundle, and the system's folders: kept as they are.
        (f"{SITE}/numpy/_core/_m.so", ("$ORIGIN/../../numpy.libs",), None),
        (f"{LIB}/libz.so.1", ("/usr/lib/x86_64-linux-gnu",), None),
        # $ORIGIN that climbs out of the bundle: pointed back in.
        (f"{LIB}/libq.so", ("$ORIGIN/../../../elsewhere",), "$ORIGIN"),
    ],
)
def test_library_search_paths_are_pointed_into_the_bundle(dest, search, rewritten):
    info = read_elf(Path(sys.executable).resolve())  # any ELF object: only its path is replaced
    info = dataclasses.replace(info, search_path=search)
    assert _search_path(dest, info) == rewritten


def _short(name: str, stop: float = 1.0):
    case = load_scenario(PAPER).case(name)
    return dataclasses.replace(case, master=dataclasses.replace(case.master, stop_time=stop))


def _bundle_mappings() -> list[str]:
    with open("/proc/self/maps", encoding="utf-8") as fh:
        return sorted({line.split()[-1] for line in fh if "/resources/python/" in line})


def test_a_python_host_runs_them_with_its_own_interpreter(paper_fmus, standalone_fmus):
    """fmpy (our master): the host's interpreter runs the model, bit for bit as the default
    FMUs; the bundle's libpython and its extension modules are never loaded next to it."""
    case = _short("mobile")
    alone = run_case(case, "fmi", standalone_fmus)
    default = run_case(case, "fmi", paper_fmus)
    assert alone.ok and default.ok, (alone.error, default.error)
    for column in default.result.dtype.names:
        assert np.array_equal(alone.result[column], default.result[column]), column
    assert _bundle_mappings() == []


def test_a_python_host_of_another_version_gets_fmi2error_and_the_reason(standalone_fmus, tmp_path):
    """The bundle carries Python 3.X; a host running another 3.Y refuses at fmi2Instantiate
    (here the FMU's dps_python.txt says 3.(X+1): the gateway compares it with the host's
    Py_GetVersion, the check a real 3.(X+1) bundle meets)."""
    folder = unpack(standalone_fmus["plant"], tmp_path / "plant")
    other = f"{sys.version_info.major}.{sys.version_info.minor + 1}"
    python_txt = folder / "resources" / "dps_python.txt"
    text = python_txt.read_text()
    assert f"version={MAJOR_MINOR}\n" in text
    python_txt.write_text(text.replace(f"version={MAJOR_MINOR}\n", f"version={other}\n"))
    with pytest.raises(CoSimError) as err:
        FmuSlave(standalone_fmus["plant"], "plant", unzip_dir=folder)
    message = str(err.value)
    assert "fmi2Instantiate returned fmi2Error" in message
    assert f"this FMU carries Python {other} for hosts without Python" in message
    assert f"this process already runs Python {sys.version.split()[0]}" in message
    assert _bundle_mappings() == []


CTYPES_HOST = Path(__file__).resolve().parents[2] / "chost" / "ctypes_host.py"


def _other_python() -> tuple[str, str] | None:
    """An installed Python 3 of another minor version than this one, nearest first, that runs:
    (its executable, its version); on PATH, in pyenv's versions, or in /usr/bin, /usr/local/bin."""
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    minors = sorted(
        (m for m in range(6, 30) if m != sys.version_info.minor),
        key=lambda m: abs(m - sys.version_info.minor),
    )
    for minor in minors:
        name = f"python3.{minor}"
        candidates = [shutil.which(name), *sorted(map(str, pyenv.glob(f"3.{minor}.*/bin/{name}")))]
        candidates += [f"/usr/bin/{name}", f"/usr/local/bin/{name}"]
        for exe in candidates:
            if exe is None or not os.access(exe, os.X_OK):
                continue
            res = subprocess.run(
                [exe, "-I", "-c", "import sys, ctypes; print(sys.version.split()[0])"],
                capture_output=True,
                text=True,
                timeout=60,
                check=False,
            )
            if res.returncode == 0:
                return exe, res.stdout.strip()
    return None


def test_a_real_python_host_of_another_version_gets_fmi2error_and_never_crashes(
    paper_fmus, standalone_fmus, tmp_path
):
    """A real Python 3.Y (not this 3.X) loads both kinds of FMU through ctypes as fmpy does:
    fmi2Instantiate returns NULL and logs fmi2Error with both versions, a second attempt does
    the same, the process exits normally and never maps the standalone FMU's bundle."""
    other = _other_python()
    if other is None:
        pytest.skip(f"no Python 3 of another minor version than {MAJOR_MINOR} is installed")
    exe, version = other
    folders = {
        kind: unpack(fmus["plant"], tmp_path / kind)
        for kind, fmus in (("standalone", standalone_fmus), ("default", paper_fmus))
    }
    res = subprocess.run(
        [exe, "-I", str(CTYPES_HOST), *map(str, folders.values())],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    print(f"\nPython {version} host ({exe}): exit {res.returncode}")
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-3000:]}"
    out = json.loads(res.stdout)
    assert out["version"] == version
    expected = {
        "standalone": f"this FMU carries Python {MAJOR_MINOR} for hosts without Python, but this "
        f"process already runs Python {version}",
        "default": f"this FMU was built for Python {MAJOR_MINOR}, but this process already runs "
        f"Python {version}",
    }
    for kind, folder in folders.items():
        run = out["fmus"][str(folder)]
        assert run["instantiated"] == [False, False], (kind, run)
        errors = [m["message"] for m in run["messages"] if m["status"] == 3]  # fmi2Error
        assert len(errors) == 2 and all(expected[kind] in m for m in errors), (kind, run)
    assert out["bundle_maps"] == []
