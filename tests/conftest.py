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


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Leave with pytest's own status, skipping the process's exit-time library teardown.

    With many pythonfmu FMUs loaded in one Python process, that teardown has been seen to abort
    ("corrupted double-linked list") after every test had passed and the summary was printed;
    the same guard is in the CLI's main(). Nothing is lost: pytest has reported and closed
    everything by now.
    """
    import os
    import sys

    if _EXIT_STATUS:
        from orchestrator.fmu.extract import remove_extractions

        remove_extractions()  # atexit does not run after os._exit
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
