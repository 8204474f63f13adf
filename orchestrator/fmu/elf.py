"""The little of ELF the standalone build needs: what a shared library needs, and where it looks.

Only 64-bit little-endian objects (linux64, the FMUs' one platform) are read. `read_elf`
returns a library's SONAME, its NEEDED libraries, its DT_RPATH/DT_RUNPATH search path, the
symbol versions it needs from each library (GLIBC_2.34 from libc.so.6, ...), whether it has
debug sections and whether it is an executable (a PT_INTERP segment). `set_search_path`
rewrites DT_RPATH/DT_RUNPATH in place: the new path must fit in the old one's bytes (the rest
is zeroed), which holds for the `$ORIGIN/...` paths the build writes over absolute ones.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

MAGIC = b"\x7fELF"
_HEADER = struct.Struct("<16sHHIQQQIHHHHHH")
_PHDR = struct.Struct("<IIQQQQQQ")
_SHDR = struct.Struct("<IIQQQQIIQQ")
_DYN = struct.Struct("<qQ")
_VERNEED = struct.Struct("<HHIII")
_VERNAUX = struct.Struct("<IHHII")

PT_LOAD, PT_DYNAMIC, PT_INTERP = 1, 2, 3
DT_NULL, DT_NEEDED, DT_STRTAB, DT_STRSZ, DT_SONAME, DT_RPATH, DT_RUNPATH = 0, 1, 5, 10, 14, 15, 29
DT_VERNEED, DT_VERNEEDNUM = 0x6FFFFFFE, 0x6FFFFFFF


class ElfError(ValueError):
    """Not an ELF object this build can read (or a search path that cannot be rewritten)."""


@dataclass(frozen=True)
class ElfInfo:
    """What one ELF object needs from the dynamic loader."""

    path: Path
    soname: str | None
    needed: tuple[str, ...]
    #: DT_RUNPATH when present (the loader then ignores DT_RPATH), else DT_RPATH
    search_path: tuple[str, ...]
    search_tag: str | None  # "RUNPATH", "RPATH" or None
    executable: bool
    has_debug_info: bool
    #: library → the symbol versions needed from it (verneed)
    versions: dict[str, frozenset[str]] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The name the loader matches NEEDED entries against: the SONAME, else the file name."""
        return self.soname or self.path.name


def is_elf(path: Path) -> bool:
    """True for a regular file that starts with the ELF magic."""
    try:
        with Path(path).open("rb") as fh:
            return fh.read(4) == MAGIC
    except OSError:
        return False


@dataclass
class _Layout:
    loads: list[tuple[int, int, int]]  # (vaddr, filesz, offset)
    dynamic: list[tuple[int, int, int]]  # (tag, value, file offset of the entry)
    strtab: int  # file offset of the dynamic string table
    strsz: int
    interp: bool
    sections: list[str]


def _read(fh: BinaryIO, offset: int, size: int) -> bytes:
    fh.seek(offset)
    data = fh.read(size)
    if len(data) != size:
        raise ElfError("truncated")
    return data


def _offset(loads: list[tuple[int, int, int]], address: int) -> int:
    for vaddr, filesz, offset in loads:
        if vaddr <= address < vaddr + filesz:
            return address - vaddr + offset
    raise ElfError(f"address {address:#x} is in no loaded segment")


def _layout(fh: BinaryIO, path: Path) -> _Layout:
    header = fh.read(_HEADER.size)
    if len(header) < _HEADER.size or header[:4] != MAGIC:
        raise ElfError(f"{path} is not an ELF object")
    if header[4] != 2 or header[5] != 1:
        raise ElfError(f"{path} is not a 64-bit little-endian ELF object")
    (_, _, _, _, _, phoff, shoff, _, _, phentsize, phnum, shentsize, shnum, shstrndx) = (
        _HEADER.unpack(header)
    )
    loads, interp, dyn_segment = [], False, None
    for i in range(phnum):
        p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = _PHDR.unpack(
            _read(fh, phoff + i * phentsize, _PHDR.size)
        )
        if p_type == PT_LOAD:
            loads.append((p_vaddr, p_filesz, p_offset))
        elif p_type == PT_INTERP:
            interp = True
        elif p_type == PT_DYNAMIC:
            dyn_segment = (p_offset, p_filesz)
    dynamic: list[tuple[int, int, int]] = []
    if dyn_segment is not None:
        start, size = dyn_segment
        for k in range(size // _DYN.size):
            at = start + k * _DYN.size
            tag, value = _DYN.unpack(_read(fh, at, _DYN.size))
            if tag == DT_NULL:
                break
            dynamic.append((tag, value, at))
    tags = {tag: value for tag, value, _ in dynamic}
    strtab = _offset(loads, tags[DT_STRTAB]) if DT_STRTAB in tags else 0
    sections: list[str] = []
    if shoff and shnum and shstrndx < shnum:
        headers = [_SHDR.unpack(_read(fh, shoff + i * shentsize, _SHDR.size)) for i in range(shnum)]
        names = _read(fh, headers[shstrndx][4], headers[shstrndx][5])
        for h in headers:
            end = names.find(b"\0", h[0])
            sections.append(names[h[0] : end].decode("ascii", "replace"))
    return _Layout(loads, dynamic, strtab, tags.get(DT_STRSZ, 0), interp, sections)


def _string(fh: BinaryIO, layout: _Layout, offset: int) -> str:
    fh.seek(layout.strtab + offset)
    data = b""
    while b"\0" not in data:
        chunk = fh.read(256)
        if not chunk:
            raise ElfError("unterminated string")
        data += chunk
    return data[: data.index(b"\0")].decode("utf-8", "surrogateescape")


def read_elf(path: Path) -> ElfInfo:
    """The dynamic-loading facts of one ELF object (ElfError when it is none)."""
    path = Path(path)
    with path.open("rb") as fh:
        layout = _layout(fh, path)
        soname = None
        needed: list[str] = []
        rpath: tuple[str, ...] = ()
        runpath: tuple[str, ...] | None = None
        verneed = verneednum = 0
        for tag, value, _ in layout.dynamic:
            if tag == DT_NEEDED:
                needed.append(_string(fh, layout, value))
            elif tag == DT_SONAME:
                soname = _string(fh, layout, value)
            elif tag == DT_RPATH:
                rpath = tuple(p for p in _string(fh, layout, value).split(":") if p)
            elif tag == DT_RUNPATH:
                runpath = tuple(p for p in _string(fh, layout, value).split(":") if p)
            elif tag == DT_VERNEED:
                verneed = _offset(layout.loads, value)
            elif tag == DT_VERNEEDNUM:
                verneednum = value
        versions: dict[str, set[str]] = {}
        at = verneed
        for _ in range(verneednum if verneed else 0):
            _, count, file_name, aux, following = _VERNEED.unpack(_read(fh, at, _VERNEED.size))
            library = _string(fh, layout, file_name)
            entry = at + aux
            for _ in range(count):
                _, _, _, name, next_aux = _VERNAUX.unpack(_read(fh, entry, _VERNAUX.size))
                versions.setdefault(library, set()).add(_string(fh, layout, name))
                entry += next_aux
            if not following:
                break
            at += following
    search, tag_name = (runpath, "RUNPATH") if runpath is not None else (rpath, "RPATH")
    return ElfInfo(
        path=path,
        soname=soname,
        needed=tuple(needed),
        search_path=search,
        search_tag=tag_name if search else None,
        executable=layout.interp,
        has_debug_info=any(s.startswith((".debug_", ".zdebug_")) for s in layout.sections),
        versions={lib: frozenset(v) for lib, v in versions.items()},
    )


def set_search_path(path: Path, new: str) -> None:
    """Overwrite the object's DT_RUNPATH (or DT_RPATH) string with `new`, in place.

    The new string must fit in the old one's bytes; no other dynamic entry may point into it.
    """
    path = Path(path)
    with path.open("r+b") as fh:
        layout = _layout(fh, path)
        entries = {tag: value for tag, value, _ in layout.dynamic}
        tag = DT_RUNPATH if DT_RUNPATH in entries else DT_RPATH if DT_RPATH in entries else None
        if tag is None:
            raise ElfError(f"{path} has no RPATH or RUNPATH to rewrite")
        start = entries[tag]
        old = _string(fh, layout, start).encode("utf-8", "surrogateescape")
        encoded = new.encode()
        if len(encoded) > len(old):
            raise ElfError(
                f"{path}: the search path {new!r} is longer than the one it replaces ({old!r})"
            )
        for other, value, _ in layout.dynamic:
            strings = (DT_NEEDED, DT_SONAME, DT_RPATH, DT_RUNPATH)
            if other != tag and other in strings and start < value <= start + len(old):
                raise ElfError(f"{path}: its search path shares bytes with another entry")
        fh.seek(layout.strtab + start)
        fh.write(encoded + b"\0" * (len(old) - len(encoded)))
