"""Run a host where no Python can be found, and check what a process mapped.

`run_without_python` runs a command in a mount namespace (`unshare -m`) where every Python of
this machine is hidden: a tmpfs over the build's Python prefix, the virtual environment,
/usr/lib/python3*, /usr/local/lib/python3* and the user site, /dev/null bound over every
/usr/bin/python*, and PATH=/usr/bin:/bin; inside, before the command, it checks that no
`python3` can be run. Where namespaces are not allowed it runs the command as it is and says
so: the tests then rely on `foreign_mappings` alone, which reads the host's /proc/PID/maps (a
host whose maps cannot be read is then not tested without Python).

Every check that ran is recorded in CHECKS, which the session's summary prints.
"""

from __future__ import annotations

import glob
import os
import site
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from orchestrator.fmu.elf import is_elf, read_elf
from orchestrator.fmu.standalone import SYSTEM_LIBRARIES

#: What the tests ran, for the session summary: (test, how).
CHECKS: list[tuple[str, str]] = []
ENV = {
    "PATH": "/usr/bin:/bin",
    "HOME": os.environ.get("HOME", "/root"),
    "LANG": "C.UTF-8",
    # What some processors need for numpy's OpenBLAS, where the machine sets it.
    **{k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")},
}

_SCRIPT = r"""
set -e
n=$1; shift
while [ "$n" -gt 0 ]; do mount -t tmpfs -o size=1m,mode=755 none "$1"; shift; n=$((n - 1)); done
n=$1; shift
while [ "$n" -gt 0 ]; do mount --bind /dev/null "$1"; shift; n=$((n - 1)); done
for p in python3 python "python$DPS_MAJOR_MINOR"; do
    if env -u PYTHONHOME -u PYTHONPATH "$p" -c pass >/dev/null 2>&1; then echo "no-python namespace: $p still runs" >&2; exit 97; fi
done
exec "$@"
"""


@dataclass(frozen=True)
class Hidden:
    """What the namespace hides: folders (a tmpfs over each) and files (/dev/null over each)."""

    folders: tuple[str, ...]
    files: tuple[str, ...]

    def describe(self) -> str:
        return f"tmpfs over {', '.join(self.folders)}; /dev/null over {', '.join(self.files)}"


def hidden() -> Hidden:
    """Every place a Python of this machine lives (real paths, existing ones, no duplicates)."""
    folders = [sys.base_prefix, sys.prefix, site.getuserbase() + f"/lib/python{_major_minor()}"]
    folders += glob.glob("/usr/lib/python3*") + glob.glob("/usr/local/lib/python3*")
    real = sorted({os.path.realpath(f) for f in folders if os.path.isdir(f)})
    # A folder inside another hidden one is hidden with it (and could not be mounted over).
    real = [f for f in real if not any(f != g and f.startswith(g + "/") for g in real)]
    files = sorted(
        {os.path.realpath(f) for f in glob.glob("/usr/bin/python*") if os.path.isfile(f)}
    )
    return Hidden(tuple(real), tuple(files))


def _major_minor() -> str:
    return f"{sys.version_info.major}.{sys.version_info.minor}"


def namespace_refusal() -> str | None:
    """None when this process may make a mount namespace and mount in it; else why not."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            res = subprocess.run(
                ["unshare", "-m", "sh", "-c", 'mount -t tmpfs none "$0"', tmp],
                capture_output=True,
                text=True,
                timeout=30,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            return str(exc)
    return None if res.returncode == 0 else (res.stderr.strip() or f"exit {res.returncode}")


def run_without_python(
    command: list[str],
    test: str,
    *,
    cwd: Path | None = None,
    timeout: float = 600,
    env: dict[str, str] | None = None,
    maps_checked: bool = False,
) -> tuple[subprocess.CompletedProcess, str]:
    """Run `command` where no Python can be found (or, where namespaces are refused, as it
    is), with ENV and `env`; returns the result and which of the two it was, as recorded in
    CHECKS. `maps_checked`: the caller checks the host's /proc/PID/maps (`foreign_mappings`),
    which is then the only check where namespaces are refused."""
    refusal = namespace_refusal()
    env = dict(ENV, **(env or {}), DPS_MAJOR_MINOR=_major_minor())
    if refusal is None:
        h = hidden()
        argv = ["unshare", "-m", "sh", "-c", _SCRIPT, "sh", str(len(h.folders)), *h.folders]
        argv += [str(len(h.files)), *h.files, *command]
        how = f"mount namespace: {h.describe()}; PATH=/usr/bin:/bin"
    else:
        argv = command
        how = f"no mount namespace ({refusal}): run as it is"
    if maps_checked:
        how += "; the host's /proc/PID/maps checked"
    res = subprocess.run(
        argv, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )
    CHECKS.append((test, how))
    return res, how


def foreign_mappings(maps: str, inside: list[Path], executable: Path) -> list[str]:
    """The shared objects a process mapped from outside the folders `inside` (the FMUs'),
    other than its executable and the system libraries every host has (glibc, the C++
    runtime): a libpython, an extension module, numpy's libraries, libz, ..."""
    roots = [os.path.realpath(p) + "/" for p in inside]
    foreign = set()
    for line in maps.splitlines():
        fields = line.split(None, 5)
        if len(fields) < 6 or not fields[5].startswith("/"):
            continue
        path = fields[5].removesuffix(" (deleted)")
        real = os.path.realpath(path)
        if any(real.startswith(r) for r in roots) or real == os.path.realpath(executable):
            continue
        if not (os.path.isfile(real) and is_elf(Path(real))):
            continue  # locale data, gconv caches: not code
        if read_elf(Path(real)).name in SYSTEM_LIBRARIES:
            continue
        foreign.add(path)
    return sorted(foreign)
