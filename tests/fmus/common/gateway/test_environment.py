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
