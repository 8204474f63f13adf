"""Build the FMUs once per test session, into a temporary folder."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from orchestrator.fmu.build import BuildOptions, build_fmu

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="session")
def plant_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The plant FMU with n = 2 agents and K = 21 profile points."""
    out = tmp_path_factory.mktemp("fmus")
    return build_fmu("plant", BuildOptions(n_agents=2, profile_points=21), out, force=True)


@pytest.fixture(scope="session")
def agents_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The agents FMU with n = 2 agents."""
    out = tmp_path_factory.mktemp("fmus")
    return build_fmu("agents", BuildOptions(n_agents=2, profile_points=21), out, force=True)
