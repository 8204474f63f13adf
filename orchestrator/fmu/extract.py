"""One extraction of each FMU per process.

The FMUs' binaries are never unloaded once loaded, so every fresh extraction maps more copies of
them into the process: a run, a sweep worker and the tests all take their folders from here.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

from fmpy import extract

#: (resolved FMU path, mtime in ns) → the folder it was extracted to, in this process.
_EXTRACTED: dict[tuple[str, int], Path] = {}
_SCRATCH: list[Path] = []


def _scratch() -> Path:
    """This process's folder for extracted FMUs: inside the dask worker's local directory
    (which dask removes when the worker closes) or a temporary folder; removed at exit."""
    if not _SCRATCH:
        root = None
        try:
            from distributed import get_worker

            root = get_worker().local_directory
        except (ImportError, ValueError):
            pass
        folder = Path(tempfile.mkdtemp(prefix="dps_fmus_", dir=root))
        _SCRATCH.append(folder)
    return _SCRATCH[0]


@atexit.register
def remove_extractions() -> None:
    """Remove this process's extracted FMUs (at exit; call it before an os._exit)."""
    for folder in _SCRATCH:
        shutil.rmtree(folder, ignore_errors=True)
    _SCRATCH.clear()
    _EXTRACTED.clear()


def extracted(path: str | Path) -> tuple[Path, bool]:
    """The folder `path` is extracted to in this process, and whether this call extracted it."""
    p = Path(path).resolve()
    key = (str(p), p.stat().st_mtime_ns)
    folder = _EXTRACTED.get(key)
    if folder is not None and folder.is_dir():
        return folder, False
    target = tempfile.mkdtemp(prefix=f"{p.stem}_", dir=_scratch())
    folder = _EXTRACTED[key] = Path(extract(str(p), unzipdir=target))
    return folder, True
