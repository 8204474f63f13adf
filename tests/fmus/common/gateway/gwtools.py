"""Helpers of the runtime tests: C hosts, extraction, and subprocess scenarios."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest

ROOT = Path(__file__).resolve().parents[4]
HERE = Path(__file__).resolve().parent
DRIVER = HERE / "gwdriver.py"
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
#: A C host's environment: no Python in the process, no virtual environment on PATH.
C_HOST_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "LANG": "C.UTF-8"}


def compile_c_host(source: Path, out: Path) -> Path:
    """Compile one of tests/chost/*.c against fmpy's FMI headers."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is needed to build the C hosts")
    subprocess.run(
        [
            *(gcc, "-std=c11", "-D_DEFAULT_SOURCE", "-O2", "-g", "-Wall", "-Wextra", "-Werror"),
            *("-I", str(FMI_HEADERS), str(source), "-o", str(out), "-ldl"),
        ],
        check=True,
    )
    return out


def extract(fmu: Path, target: Path) -> tuple[Path, str, str, dict[str, int]]:
    """Unzip an FMU; return the folder, modelIdentifier, GUID and value references by name."""
    from fmpy import read_model_description

    with zipfile.ZipFile(fmu) as z:
        z.extractall(target)
    for so in (target / "binaries" / "linux64").rglob("*.so"):
        so.chmod(0o755)
    md = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    return target, md.coSimulation.modelIdentifier, md.guid, refs


def run_script(
    host: Path, unzipped: tuple, commands: list[str], env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run fmi_script on an extracted FMU (see tests/chost/fmi_script.c)."""
    folder, identifier, guid, _ = unzipped
    return subprocess.run(
        [str(host), str(folder), identifier, guid, *commands],
        env=C_HOST_ENV if env is None else env,
        capture_output=True,
        timeout=300,
    )


def run_json_script(script: Path, args: list[str], cwd: Path, timeout: float, what: str) -> dict:
    """Run `python SCRIPT ARGS` in a fresh interpreter with the project on its path; return the
    JSON of its last line; fail (not crash) on a signal or exit != 0."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    result = subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )
    assert result.returncode == 0, (
        f"{what} died with exit code {result.returncode}\n"
        f"stdout:\n{result.stdout[-4000:]}\nstderr:\n{result.stderr[-4000:]}"
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def run_driver(scenario: str, spec: dict, tmp_path: Path, timeout: float = 300) -> dict:
    """Run gwdriver.py SCENARIO in a fresh interpreter; fail (not crash) on a signal or exit != 0."""
    return run_json_script(DRIVER, [scenario, json.dumps(spec)], tmp_path, timeout, scenario)
