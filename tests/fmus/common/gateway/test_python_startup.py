"""How the runtime finds its Python in a C host (no Python in the process).

In order: the libpython recorded at build time, $DPS_PYTHON (an executable or a libpython),
python3.X on PATH; a standalone FMU uses only its own bundle, started isolated. The GwInfo probe
reports which libpython is mapped, sys.prefix, sys.path and the interpreter's flags.
"""

from __future__ import annotations

import json
import shutil
import site
import sys
import sysconfig
from pathlib import Path

import pytest
from gwtools import C_HOST_ENV, extract, run_script

MAJOR_MINOR = f"{sys.version_info.major}.{sys.version_info.minor}"
VERSION = sys.version.split()[0]
BUILD_LIBPYTHON = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
MISSING = f"/nonexistent/libpython{MAJOR_MINOR}.so.1.0"


def _prepare(probe_fmus, tmp_path: Path, python_txt: str | None = None) -> tuple:
    """The GwInfo FMU extracted, its resources/dps_python.txt replaced when given."""
    unzipped = extract(probe_fmus["GwInfo"], tmp_path / "fmu")
    if python_txt is not None:
        (unzipped[0] / "resources" / "dps_python.txt").write_text(python_txt)
    return unzipped


def _run(host, unzipped, env: dict[str, str]) -> tuple[dict | None, str]:
    """Instantiate and initialise GwInfo; return its pyinfo (None if it failed) and the output."""
    vr = unzipped[3]["pyinfo"]
    commands = ["inst", "info", "setup", "enter", "exit", "gets", str(vr), "free"]
    res = run_script(host, unzipped, commands, env=env)
    out = res.stdout.decode("utf-8", "replace")
    assert res.returncode == 0, f"exit {res.returncode}\n{out}\n{res.stderr.decode()[-3000:]}"
    for line in out.splitlines():
        if line.startswith(f"gets {vr} -> 0 = "):
            return json.loads(line.split(" = ", 1)[1]), out
    return None, out


def _env(**extra: str) -> dict[str, str]:
    env = dict(C_HOST_ENV)
    env.update(extra)
    return env


def _path_with_python(tmp_path: Path, target: str) -> str:
    """A PATH folder holding only python3.X, a symlink to `target`."""
    folder = tmp_path / "pathbin"
    folder.mkdir(exist_ok=True)
    link = folder / f"python{MAJOR_MINOR}"
    link.unlink(missing_ok=True)
    link.symlink_to(target)
    return str(folder)


def test_the_recorded_libpython_and_home_are_used(probe_fmus, script_host, tmp_path):
    info, out = _run(script_host, _prepare(probe_fmus, tmp_path), _env())
    assert info is not None, out
    assert info["libpython"] == [str(BUILD_LIBPYTHON.resolve())]
    assert info["prefix"] == sys.base_prefix and info["version"] == VERSION
    assert info["isolated"] == 0  # a default FMU starts a normal interpreter


def test_a_missing_libpython_falls_back_to_dps_python_as_an_executable(
    probe_fmus, script_host, tmp_path
):
    unzipped = _prepare(probe_fmus, tmp_path, f"version={MAJOR_MINOR}\nlibpython={MISSING}\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    # A virtual environment's python: its libpython is found through realpath(exe)/../lib.
    info, out = _run(script_host, unzipped, _env(DPS_PYTHON=sys.executable, PATH=str(empty)))
    assert info is not None, out
    assert info["libpython"] == [str(BUILD_LIBPYTHON.resolve())]
    assert info["version"] == VERSION


def test_dps_python_may_name_the_libpython_itself(probe_fmus, script_host, tmp_path):
    unzipped = _prepare(probe_fmus, tmp_path, f"version={MAJOR_MINOR}\nlibpython={MISSING}\n")
    info, out = _run(script_host, unzipped, _env(DPS_PYTHON=str(BUILD_LIBPYTHON)))
    assert info is not None, out
    assert info["libpython"] == [str(BUILD_LIBPYTHON.resolve())]


def test_python_on_path_is_the_last_resort(probe_fmus, script_host, tmp_path):
    unzipped = _prepare(probe_fmus, tmp_path, f"version={MAJOR_MINOR}\nlibpython={MISSING}\n")
    path = _path_with_python(tmp_path, str(Path(sys.executable).resolve()))
    info, out = _run(script_host, unzipped, _env(PATH=path))
    assert info is not None, out
    assert info["libpython"] == [str(BUILD_LIBPYTHON.resolve())]
    assert info["prefix"] == str(BUILD_LIBPYTHON.resolve().parent.parent)


DEBIAN_PYTHON = Path(f"/usr/bin/python{MAJOR_MINOR}")
DEBIAN_LIBPYTHON = Path(f"/usr/lib/x86_64-linux-gnu/libpython{MAJOR_MINOR}.so.1.0")


@pytest.mark.skipif(
    not (DEBIAN_PYTHON.is_file() and DEBIAN_LIBPYTHON.is_file())
    or DEBIAN_LIBPYTHON.resolve() == BUILD_LIBPYTHON.resolve(),
    reason="needs Debian's own python3.X next to the build's",
)
def test_debians_multiarch_libpython_is_derived_from_usr_bin(probe_fmus, script_host, tmp_path):
    unzipped = _prepare(probe_fmus, tmp_path, f"version={MAJOR_MINOR}\nlibpython={MISSING}\n")
    info, out = _run(script_host, unzipped, _env(PATH="/usr/bin:/bin"))
    assert info is not None, out
    assert info["libpython"] == [str(DEBIAN_LIBPYTHON.resolve())]
    assert info["prefix"] == "/usr"


def test_when_nothing_is_found_the_message_lists_every_path_tried(
    probe_fmus, script_host, tmp_path
):
    unzipped = _prepare(probe_fmus, tmp_path, f"version={MAJOR_MINOR}\nlibpython={MISSING}\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    info, out = _run(
        script_host, unzipped, _env(DPS_PYTHON="/nonexistent/bin/python", PATH=str(empty))
    )
    assert info is None and "inst -> NULL" in out, out
    assert f"needs Python {MAJOR_MINOR}" in out and "Tried:" in out
    assert f"- {MISSING}: No such file or directory" in out
    assert "- /nonexistent/bin/python: python executable: No such file or directory" in out
    assert f"- $PATH: no python{MAJOR_MINOR} on PATH" in out


def test_a_libpython_of_another_version_is_skipped_with_its_version(
    probe_fmus, script_host, tmp_path
):
    unzipped = _prepare(probe_fmus, tmp_path, f"version=3.99\nlibpython={BUILD_LIBPYTHON}\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    info, out = _run(script_host, unzipped, _env(PATH=str(empty)))
    assert info is None and "inst -> NULL" in out, out
    assert f"- {BUILD_LIBPYTHON}: is Python {VERSION}, but this FMU needs Python 3.99" in out


def _bundle(resources: Path, with_libpython: bool = True) -> str:
    """A hand-made minimal bundle in resources/python: a copy of this libpython, the standard
    library by symlink; returns its dps_python.txt."""
    lib = resources / "python" / "lib"
    lib.mkdir(parents=True)
    if with_libpython:
        shutil.copy2(BUILD_LIBPYTHON, lib / BUILD_LIBPYTHON.name)
    stdlib = Path(sysconfig.get_paths()["stdlib"])
    (lib / stdlib.name).symlink_to(stdlib, target_is_directory=True)
    return (
        f"version={MAJOR_MINOR}\nstandalone=1\nlibpython=python/lib/{BUILD_LIBPYTHON.name}\n"
        f"home=python\npath=python/lib/{stdlib.name}\npath=python/lib/{stdlib.name}/lib-dynload\n"
    )


def test_the_build_environments_numpy_comes_first_in_a_c_host(probe_fmus, script_host, tmp_path):
    """Not the base interpreter's: fmus.common.environment puts the build's site-packages first."""
    info, out = _run(script_host, _prepare(probe_fmus, tmp_path), _env())
    assert info is not None and info["numpy"] is not None, out
    assert info["numpy"].startswith(site.getsitepackages()[0] + "/"), info


def test_a_standalone_fmu_starts_its_bundle_isolated(probe_fmus, script_host, tmp_path):
    unzipped = _prepare(probe_fmus, tmp_path)
    resources = unzipped[0] / "resources"
    (resources / "dps_python.txt").write_text(_bundle(resources))
    (resources / "dps_environment.json").unlink()  # a bundle brings its packages itself
    home = tmp_path / "home"
    user_site = home / ".local" / "lib" / f"python{MAJOR_MINOR}" / "site-packages"
    user_site.mkdir(parents=True)
    # Every one of these would change a normal interpreter (PYTHONHOME=/bogus would break it).
    env = _env(PYTHONPATH="/trap", PYTHONHOME="/bogus", PYTHONUSERBASE=str(home / ".local"))
    env["HOME"] = str(home)
    info, out = _run(script_host, unzipped, env)
    assert info is not None, out
    assert info["libpython"] == [str(resources / "python" / "lib" / BUILD_LIBPYTHON.name)]
    assert info["isolated"] == 1 and info["ignore_environment"] == 1 and info["no_user_site"] == 1
    assert info["prefix"] == str(resources / "python")
    assert info["path"] and all(p.startswith(str(resources)) for p in info["path"]), info["path"]


def test_a_standalone_fmu_without_its_libpython_says_so(probe_fmus, script_host, tmp_path):
    unzipped = _prepare(probe_fmus, tmp_path)
    resources = unzipped[0] / "resources"
    (resources / "dps_python.txt").write_text(_bundle(resources, with_libpython=False))
    info, out = _run(script_host, unzipped, _env(DPS_PYTHON=sys.executable))
    assert info is None and "inst -> NULL" in out, out
    assert "from its bundle" in out
    assert f"{resources}/python/lib/{BUILD_LIBPYTHON.name}: No such file or directory" in out
    assert "$DPS_PYTHON" not in out  # a standalone FMU looks nowhere else


def test_a_start_that_python_refuses_is_an_error_not_an_abort(probe_fmus, script_host, tmp_path):
    """A bundle whose standard library is missing: Python cannot start; the host lives on."""
    unzipped = _prepare(probe_fmus, tmp_path)
    resources = unzipped[0] / "resources"
    text = _bundle(resources)
    (resources / "python" / "lib" / Path(sysconfig.get_paths()["stdlib"]).name).unlink()
    (resources / "dps_python.txt").write_text(text)
    res = run_script(script_host, unzipped, ["inst", "a", "inst", "b"], env=_env())
    out = res.stdout.decode("utf-8", "replace")
    assert res.returncode == 0, (res.returncode, out, res.stderr[-2000:])
    assert out.count("inst -> NULL") == 2, out
    assert "starting the Python interpreter failed" in out, out
