"""Fixtures of the runtime tests: the probe FMUs and the C script host."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from gwprobes import build_probe
from gwtools import ROOT, compile_c_host

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="session")
def probe_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every probe of gwprobes, built once per session."""
    return {
        name: build_probe(name, tmp_path_factory.mktemp(f"probe_{name}"))
        for name in ("GwFull", "GwFast", "GwInfo", "GwIo")
    }


@pytest.fixture(scope="session")
def script_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """tests/chost/fmi_script.c, compiled."""
    out = tmp_path_factory.mktemp("script_host") / "fmi_script"
    return compile_c_host(ROOT / "tests" / "chost" / "fmi_script.c", out)
