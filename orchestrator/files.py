"""The one atomic writer: every file the orchestrator writes goes through `atomic_path`.

A file is written under a temporary name beside its final one and renamed into place when it is
complete, so a killed run never leaves a half-written file under the final name. The temporary
file gets the umask's mode (as `open` would give it), not mkstemp's 0600.
"""

from __future__ import annotations

import os
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Iterator

#: Temporary files carry this before their own suffix (which image writers need to see);
#: `remove_stale` removes those a killed writer left.
TMP_MARK = ".tmp"


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside `path`; renamed onto `path` when the block succeeds, removed
    when it fails. Parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(
        f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_MARK}{path.suffix}"
    )
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> Path:
    """Write UTF-8 text atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: Path, data: bytes) -> Path:
    """Write bytes atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def remove_stale(folder: Path) -> list[Path]:
    """Remove the temporary files a killed writer left in `folder` (not recursive)."""
    removed = []
    if Path(folder).is_dir():
        for p in Path(folder).glob(f".*{TMP_MARK}*"):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed
