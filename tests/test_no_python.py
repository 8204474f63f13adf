"""The no-Python checks themselves (tests/no_python.py): the namespace hides every Python, the
fallback says it ran without one, and the maps check names what came from outside."""

from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path

import no_python
import numpy as np
import pytest

LIBPYTHON = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")


@pytest.mark.skipif(no_python.namespace_refusal() is not None, reason="no mount namespaces here")
def test_in_the_namespace_no_python_runs_and_its_folders_look_empty(monkeypatch):
    monkeypatch.setattr(no_python, "CHECKS", [])
    h = no_python.hidden()
    assert sys.base_prefix in h.folders or any(sys.base_prefix.startswith(f) for f in h.folders)
    pythons = ["python3", f"python{sys.version_info.major}.{sys.version_info.minor}"]
    pythons += [sys.executable, os.path.realpath(sys.executable), *h.files]
    script = 'for p in "$@"; do "$p" -c pass 2>/dev/null && echo "$p runs"; done'
    script += "".join(f"; ls -A '{f}'" for f in h.folders)
    res, how = no_python.run_without_python(["sh", "-c", script, "sh", *pythons], "self-test")
    assert res.returncode == 0, res.stderr
    assert res.stdout == "", res.stdout  # no Python ran, every hidden folder is empty
    assert how.startswith("mount namespace: tmpfs over ")
    checks = no_python.CHECKS
    assert checks == [("self-test", how)]


def test_without_namespaces_the_command_runs_as_it_is_and_says_so(monkeypatch):
    monkeypatch.setattr(no_python, "CHECKS", [])
    monkeypatch.setattr(no_python, "namespace_refusal", lambda: "not allowed here")
    res, how = no_python.run_without_python(
        ["sh", "-c", 'echo "$PATH"'], "self-test", maps_checked=True
    )
    assert res.stdout == "/usr/bin:/bin\n"
    assert (
        how
        == "no mount namespace (not allowed here): run as it is; the host's /proc/PID/maps checked"
    )
    checks = no_python.CHECKS
    assert checks == [("self-test", how)]


def test_the_maps_check_names_a_libpython_and_extension_modules_from_outside():
    """This process maps the build's libpython and numpy's extension modules: from outside
    any FMU they are named; inside the installation's folders they are not."""
    assert np.zeros(1).sum() == 0  # numpy's extension modules are mapped
    maps = Path("/proc/self/maps").read_text()
    exe = Path(sys.executable)
    foreign = {os.path.realpath(p) for p in no_python.foreign_mappings(maps, [], exe)}
    assert str(LIBPYTHON.resolve()) in foreign
    assert any("/numpy/_core/_multiarray_umath." in p for p in foreign), foreign
    assert not any(Path(p).name.startswith(("libc.so", "libm.so")) for p in foreign)
    inside = [Path(sys.base_prefix), Path(sys.prefix)]
    rest = no_python.foreign_mappings(maps, inside, exe)
    assert not any("libpython" in p or "/numpy/" in p for p in rest), rest
