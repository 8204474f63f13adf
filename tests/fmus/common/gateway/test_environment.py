"""fmus.common.environment: the build's site-packages come before the interpreter's own."""

from __future__ import annotations

import json
import site
import sys

from fmus.common.environment import ENVIRONMENT_FILE, add_build_environment


def test_the_build_environment_goes_before_the_interpreters_site_packages(tmp_path, monkeypatch):
    venv_site = tmp_path / "venv" / "site-packages"
    extra = tmp_path / "extra"  # what a .pth file in the build's site-packages adds
    venv_site.mkdir(parents=True)
    extra.mkdir()
    (venv_site / "editable.pth").write_text(f"{extra}\n")
    resources = tmp_path / "resources"
    resources.mkdir()
    (resources / ENVIRONMENT_FILE).write_text(json.dumps({"site": [str(venv_site)]}))
    base = ["/base/lib/python3.X/site-packages", "/base/dist-packages"]
    monkeypatch.setattr(sys, "path", [str(resources), "/base/lib/python3.X", *base])
    monkeypatch.setattr(site, "getsitepackages", lambda: list(base))
    monkeypatch.setattr(site, "ENABLE_USER_SITE", False)
    assert add_build_environment(resources) == [str(venv_site)]
    assert sys.path == [str(resources), "/base/lib/python3.X", str(venv_site), str(extra), *base]
    assert add_build_environment(resources) == []  # already there: nothing twice


def test_a_standalone_fmus_entries_are_relative_and_its_fallbacks_go_last(tmp_path, monkeypatch):
    """A standalone FMU records its bundle (relative to resources/): its site-packages before the
    interpreter's own, its standard library after everything (what an interpreter that another
    FMU's bundle started lacks)."""
    resources = tmp_path / "resources"
    bundle_site = resources / "python" / "lib" / "python3.X" / "site-packages"
    dynload = resources / "python" / "lib" / "python3.X" / "lib-dynload"
    stdlib_zip = resources / "python" / "lib" / "python3X.zip"
    for folder in (bundle_site, dynload):
        folder.mkdir(parents=True)
    stdlib_zip.write_bytes(b"")
    document = {
        "standalone": True,
        "site": ["python/lib/python3.X/site-packages"],
        "fallback": ["python/lib/python3X.zip", "python/lib/python3.X/lib-dynload"],
    }
    (resources / ENVIRONMENT_FILE).write_text(json.dumps(document))
    other = ["/other/python/lib/python3X.zip", "/other/python/lib/python3.X/site-packages"]
    monkeypatch.setattr(sys, "path", [str(resources), *other])
    monkeypatch.setattr(site, "getsitepackages", lambda: [other[1]])
    monkeypatch.setattr(site, "ENABLE_USER_SITE", False)
    add_build_environment(resources)
    assert sys.path == [
        str(resources),
        other[0],
        str(bundle_site),
        other[1],
        str(stdlib_zip),
        str(dynload),
    ]
