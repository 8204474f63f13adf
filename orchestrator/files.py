"""Files in and out: the one atomic writer, the one reader of the files a user gives, and the
rule for names that become paths.

A file is written under a temporary name beside its final one and renamed into place when it is
complete, so a killed run never leaves a half-written file under the final name. The temporary
file gets the umask's mode (as `open` would give it), not mkstemp's 0600.

A user's file (a scenario, a sweep, a table) is read only if it is a regular file of at most
`MAX_INPUT_BYTES`; a name that becomes a folder or file (a case, a scenario, a sweep) must be a
single safe path component, so nothing is written outside the output folder.
"""

from __future__ import annotations

import os
import re
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orchestrator.errors import UsageError

if TYPE_CHECKING:
    from collections.abc import Iterator

#: The largest scenario, sweep or table file read (a guard against /dev/zero and the like).
MAX_INPUT_BYTES = 1 << 20

#: A name that becomes a path component: letters, digits, '_', '-' and '.', not starting with
#: '.' or '-', at most 100 characters.
SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$")
NAME_RULE = (
    "a name is 1 to 100 letters, digits, '_', '-' or '.', and does not start with '.' or '-' "
    "(it becomes a folder or file name inside the output folder)"
)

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


def write_figure(fig: Any, path: Path, **savefig: Any) -> Path:
    """Save a matplotlib figure atomically, in the format of the path's suffix; returns it."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **savefig)
    return path


def remove_stale(folder: Path) -> list[Path]:
    """Remove the temporary files a killed writer left in `folder` (not recursive)."""
    removed = []
    if Path(folder).is_dir():
        for p in Path(folder).glob(f".*{TMP_MARK}*"):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def safe_component(name: object, what: str) -> str:
    """`name` when it is a single safe path component, else UsageError stating the rule."""
    if not isinstance(name, str) or not SAFE_NAME.match(name):
        raise UsageError(f"{what} = {name!r} is refused: {NAME_RULE}")
    return name


def read_input(path: Path, kind: str) -> bytes:
    """The bytes of a file the user gives: a regular file of at most MAX_INPUT_BYTES, else
    UsageError naming the file and the rule (never its content)."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise UsageError(f"{kind} file {str(path)!r} does not exist") from None
    except OSError as exc:
        raise UsageError(f"{kind} file {str(path)!r} cannot be read: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{kind} file {str(path)!r} is not a regular file")
    try:
        with path.open("rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise UsageError(f"{kind} file {str(path)!r} cannot be read: {exc.strerror}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise UsageError(
            f"{kind} file {str(path)!r} is larger than {MAX_INPUT_BYTES // (1 << 20)} MiB"
        )
    return data


def inside(path: Path, folder: Path) -> bool:
    """True when `path`, with its links resolved, lies inside `folder`."""
    try:
        Path(path).resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return False
    return True
