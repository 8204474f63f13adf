"""Make the build's Python environment importable inside an FMU run by a non-Python host.

A C host loads the FMU's libpython (see the gateway) with the base interpreter's sys.path,
without the virtual environment where numpy and scipy were installed. The build records that
environment's site directories in resources/dps_environment.json; importing this module adds
them (site.addsitedir, so their .pth files count: a .pth file in resources itself is ignored).
It imports nothing outside the standard library, so it runs before numpy is needed.
"""

from __future__ import annotations

import json
import site
import sys
from pathlib import Path

ENVIRONMENT_FILE = "dps_environment.json"


def add_build_environment(resources: Path) -> list[str]:
    """Add the recorded site directories that exist and are not on sys.path; return them."""
    path = resources / ENVIRONMENT_FILE
    if not path.is_file():
        return []
    added = []
    for entry in json.loads(path.read_text(encoding="utf-8")).get("site", []):
        if entry not in sys.path and Path(entry).is_dir():
            site.addsitedir(entry)
            added.append(entry)
    return added


# resources/fmus/common/environment.py → resources/
ADDED = add_build_environment(Path(__file__).resolve().parents[2])
