"""Make the build's Python environment importable inside an FMU run by a non-Python host.

A C host loads the FMU's libpython (see the gateway) with the base interpreter's sys.path,
without the virtual environment where numpy and scipy were installed. The build records that
environment's site directories in resources/dps_environment.json; importing this module adds
them (site.addsitedir, so their .pth files count: a .pth file in resources itself is ignored).
A standalone FMU records its bundle's site-packages there, relative to resources/: a Python
host's interpreter then finds the FMU's packages (its own first where it has imported them);
the bundled interpreter has it on its path already. It records its standard library (the zip
and lib-dynload) as `fallback`: those go last on sys.path, so that where another FMU's bundle
started the interpreter, a module that bundle lacks is found in this one. Importing this
module adds the environment of the FMU it came from (the first FMU's, when several share an
interpreter); every model instance adds its own FMU's as well (fmus.common.slave). It imports
nothing outside the standard library, so it runs before numpy is needed.
"""

from __future__ import annotations

import json
import site
import sys
from pathlib import Path

ENVIRONMENT_FILE = "dps_environment.json"


def add_build_environment(resources: Path) -> list[str]:
    """Add the recorded site directories that exist and are not on sys.path, then the
    recorded fallbacks; return them.

    Site directories go before this interpreter's own, as in the build's virtual environment:
    otherwise a C host would import the base interpreter's numpy, not the build's. Fallbacks go
    last.
    """
    path = resources / ENVIRONMENT_FILE
    if not path.is_file():
        return []
    own = set(site.getsitepackages())
    if site.ENABLE_USER_SITE:
        own.add(site.getusersitepackages())
    added = []
    recorded_file = json.loads(path.read_text(encoding="utf-8"))
    for recorded in recorded_file.get("site", []):
        entry = str(resources / recorded)  # a relative entry is inside the FMU
        if entry not in sys.path and Path(entry).is_dir():
            before = list(sys.path)
            site.addsitedir(entry)  # the entry, and what its .pth files add, at the end
            new = [p for p in sys.path if p not in before]
            at = next((i for i, p in enumerate(before) if p in own), len(before))
            sys.path[:] = [*before[:at], *new, *before[at:]]
            added.append(entry)
    for recorded in recorded_file.get("fallback", []):
        entry = str(resources / recorded)
        if entry not in sys.path and Path(entry).exists():
            sys.path.append(entry)
            added.append(entry)
    return added


# resources/fmus/common/environment.py → resources/
ADDED = add_build_environment(Path(__file__).resolve().parents[2])
