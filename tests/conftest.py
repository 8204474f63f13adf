"""Session fixtures: the FMUs are built once per test session, into a temporary folder."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from orchestrator.fmu.build import MODELS, BuildOptions, build_fmu

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="session")
def paper_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Both FMUs as the paper scenario needs them: n = 2, K = 101."""
    out = tmp_path_factory.mktemp("paper_fmus")
    return {m: build_fmu(m, BuildOptions(2, 101), out, force=True) for m in MODELS}
