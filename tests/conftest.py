"""Session fixtures: the FMUs are built once per test session, into a temporary folder."""

from __future__ import annotations

from typing import TYPE_CHECKING

import no_python
import pytest

from orchestrator.fmu.build import MODELS, BuildOptions, FmuReport, build_fmu, build_fmu_report

if TYPE_CHECKING:
    from pathlib import Path

#: The standalone FMUs this session built, for the summary: model -> report.
STANDALONE: dict[str, FmuReport] = {}


@pytest.fixture(scope="session")
def paper_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Both FMUs as the paper scenario needs them: n = 2, K = 101."""
    out = tmp_path_factory.mktemp("paper_fmus")
    return {m: build_fmu(m, BuildOptions(2, 101), out, force=True) for m in MODELS}


@pytest.fixture(scope="session")
def standalone_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The paper's FMUs built standalone (they carry their own Python), once per session."""
    out = tmp_path_factory.mktemp("standalone_fmus")
    options = BuildOptions(2, 101, standalone=True)
    for m in MODELS:
        STANDALONE[m] = build_fmu_report(m, options, out, force=True)
    return {m: r.path for m, r in STANDALONE.items()}


def pytest_terminal_summary(terminalreporter) -> None:
    if STANDALONE:
        terminalreporter.section("standalone FMUs (n = 2, K = 101)")
        for model, r in STANDALONE.items():
            terminalreporter.write_line(
                f"  {r.path.name:<16} {r.zipped_bytes / 2**20:5.1f} MiB zipped, "
                f"{r.unpacked_bytes / 2**20:5.1f} MiB unpacked, built in {r.build_seconds:.1f} s"
                f" ({model})"
            )
    if no_python.CHECKS:
        terminalreporter.section("hosts without Python: what each test checked")
        for test, how in no_python.CHECKS:
            terminalreporter.write_line(f"  {test}: {how}")
