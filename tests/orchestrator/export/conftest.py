"""The third-party hosts' table: the largest difference each host showed, printed at the end."""

from __future__ import annotations

import sys


def pytest_terminal_summary(terminalreporter) -> None:
    module = next(
        (
            m
            for m in list(sys.modules.values())
            if getattr(m, "__file__", "") and str(m.__file__).endswith("export/test_third_party.py")
        ),
        None,
    )
    largest = getattr(module, "LARGEST", None)
    if not largest:
        return
    terminalreporter.section("third-party hosts: largest |host − our master, same exchange|")
    terminalreporter.write_line("relative to each output's largest magnitude, over every case")
    for host, (got, where) in largest.items():
        terminalreporter.write_line(f"  {host:<22} {got:.1e}   ({where})")
