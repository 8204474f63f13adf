"""Extracting FMUs: safely, and once per process.

`unpack` refuses an archive whose members would land outside the folder (absolute paths, `..`)
or are links, devices or FIFOs, instead of following them. Extracting costs time (and each
fresh extraction's runtime is loaded anew, though it leaves almost nothing behind when freed:
benchmarks/runtime_memory.py), so a run, a sweep worker and the tests take their folders from
`extracted`, one per FMU and process. Each process extracts into `dps_fmus_<pid>_…` in the temporary folder (or a dask
worker's local directory); folders left by processes that were killed are removed the next
time one starts.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import shutil
import stat
import sys
import tempfile
import zipfile
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

from orchestrator.errors import UsageError
from orchestrator.files import atomic_path, inside

if TYPE_CHECKING:
    from collections.abc import Mapping

#: (resolved FMU path, mtime in ns) → the folder it was extracted to, in this process.
_EXTRACTED: dict[tuple[str, int], Path] = {}
_SCRATCH: list[Path] = []
_PREFIX = "dps_fmus_"
_OWNED = re.compile(rf"^{_PREFIX}(\d+)_")

#: The most an archive may unpack to (a guard against zip bombs).
MAX_UNPACKED_BYTES = 2 << 30


class ArchiveError(UsageError):
    """An FMU archive is refused: unreadable, or with a member that is not a plain file or
    folder inside it."""

    label = "FMU refused"


def unpack(fmu: str | Path, folder: str | Path) -> Path:
    """Extract `fmu` into `folder` (created); ArchiveError naming the member that would escape
    it, is a link or special file, or would make the whole larger than MAX_UNPACKED_BYTES."""
    fmu, folder = Path(fmu), Path(folder)
    try:
        zf = zipfile.ZipFile(fmu)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ArchiveError(f"{fmu}: not a readable FMU archive ({exc})") from None
    with zf:
        total = 0
        for info in zf.infolist():
            name = info.filename
            parts = PurePosixPath(name.replace("\\", "/")).parts
            if name.startswith(("/", "\\")) or (parts and ":" in parts[0]) or ".." in parts:
                raise ArchiveError(f"{fmu}: member {name!r} would be written outside the folder")
            # Unix mode bits; writers that set none (0) or no file type mean a plain file.
            kind = stat.S_IFMT(info.external_attr >> 16)
            if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
                raise ArchiveError(f"{fmu}: member {name!r} is a link or a special file")
            total += info.file_size
            if total > MAX_UNPACKED_BYTES:
                raise ArchiveError(f"{fmu}: unpacks to more than {MAX_UNPACKED_BYTES >> 30} GiB")
        folder.mkdir(parents=True, exist_ok=True)
        for info in zf.infolist():
            target = zf.extract(info, folder)
            if not info.is_dir() and (info.external_attr >> 16) & 0o111:
                os.chmod(target, 0o755)
    return folder


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(root: Path) -> list[Path]:
    """Remove the extraction folders in `root` whose process is gone; returns them."""
    removed = []
    for p in Path(root).glob(f"{_PREFIX}*"):
        m = _OWNED.match(p.name)
        if m and p.is_dir() and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _scratch() -> Path:
    """This process's folder for extracted FMUs: inside the dask worker's local directory
    (which dask removes when the worker closes) or the temporary folder; removed at exit."""
    if not _SCRATCH:
        root = None
        # A dask worker has distributed imported already; importing it here would cost any
        # other process most of a second.
        dask = sys.modules.get("distributed")
        if dask is not None:
            with contextlib.suppress(ValueError):  # ValueError: not inside a worker
                root = dask.get_worker().local_directory
        base = Path(root or tempfile.gettempdir())
        remove_stale(base)
        _SCRATCH.append(Path(tempfile.mkdtemp(prefix=f"{_PREFIX}{os.getpid()}_", dir=base)))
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
    folder = unpack(p, tempfile.mkdtemp(prefix=f"{p.stem}_", dir=_scratch()))
    _EXTRACTED[key] = folder
    return folder, True


def fresh_folder(stem: str) -> Path:
    """A new folder for one extraction, inside this process's scratch folder."""
    return Path(tempfile.mkdtemp(prefix=f"{stem}_", dir=_scratch()))


def place_files(resources: Path, files: Mapping[str, Path]) -> None:
    """Copy each source to resources/<name> (names are relative and content-addressed, so a
    copy already there is the same file)."""
    for name, source in files.items():
        target = Path(resources) / name
        if not inside(target, resources):
            raise ArchiveError(f"{name!r}: a file for the FMU must go inside its resources")
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(target) as tmp:
                shutil.copyfile(source, tmp)
