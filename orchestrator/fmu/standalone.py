"""Standalone FMUs: the model's Python, found by tracing it, bundled into the FMU's resources.

A standalone FMU runs on a machine with no Python at all. Its `resources/python/` holds what the
model needs at run time, found by running it (`trace_fmu`), not by copying installations:

    resources/python/lib/libpythonX.Y.so.1.0         the interpreter (debug sections stripped)
    resources/python/lib/<soname>                    the system libraries it or the extension
                                                     modules need beyond glibc and the C++
                                                     runtime (libz, libffi, ...), preloaded
    resources/python/lib/pythonXY.zip                the standard library's top-level modules
                                                     and packages it imports (encodings among
                                                     them: the interpreter imports it first)
    resources/python/lib/pythonX.Y/lib-dynload/      the standard extension modules it loads
    resources/python/lib/pythonX.Y/site-packages/    the packages it imports (numpy) without
                                                     their tests, the shared libraries they
                                                     need (numpy.libs/), each distribution's
                                                     METADATA and licence files
    resources/python/LICENSE.txt                     Python's licence
    resources/dps_bundle.json                        the manifest: versions, every file with its
                                                     size and SHA-256, what the host must have

pythonfmu's Python side is in resources/pythonfmu already (pythonfmu's builder puts it there).

The trace (`trace_driver.py`, in a fresh `python -I -S` of the build's Python) drives the default
build of the FMU through its own gateway and bridge, as a Python host does: every instance of
`trace_plan` runs the whole FMI call sequence (states, serialisation, reset, refused settings,
each choice of each String parameter). It reports the modules in sys.modules with their files,
the files opened (an audit hook) and the shared objects mapped (/proc/self/maps). Each module
is bundled with its import unit, the whole top-level package or module (`select` says why);
the shared libraries are completed by their NEEDED entries, resolved in their own $ORIGIN
search path or to what the dynamic loader mapped, and search paths that pointed at the build
machine are pointed into the bundle. The modules the trace loaded get checked-hash .pyc files
(no timestamps); the zip and the manifest are sorted and dated 1980-01-01, so the same inputs
give the same bytes.

`resources/dps_python.txt` then says `standalone=1` with the bundle's libpython, home, module
search path and preloads (format: fmus/common/gateway/dps_bridge.h); the gateway starts that
interpreter isolated when the host has no Python. `resources/dps_environment.json` names the
bundle's site-packages (relative), which a Python host's interpreter puts in front of its own
site directories, as it does for a default FMU's build environment, and its standard library
as a fallback (fmus/common/environment.py).
"""

from __future__ import annotations

import hashlib
import json
import os
import py_compile
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any
from xml.etree import ElementTree as ET

from orchestrator.fmu.elf import ElfError, ElfInfo, is_elf, read_elf, set_search_path

if TYPE_CHECKING:
    from collections.abc import Iterable

    from fmus.common.model import Layout

DRIVER = Path(__file__).with_name("trace_driver.py")
BUNDLE = "python"
MANIFEST_FILE = "dps_bundle.json"
MAJOR_MINOR = f"{sys.version_info.major}.{sys.version_info.minor}"
#: the bundle's parts, relative to resources/
LIB = f"{BUNDLE}/lib"
STDLIB_ZIP = f"{LIB}/python{sys.version_info.major}{sys.version_info.minor}.zip"
DYNLOAD = f"{LIB}/python{MAJOR_MINOR}/lib-dynload"
SITE = f"{LIB}/python{MAJOR_MINOR}/site-packages"
SEARCH_PATH = (STDLIB_ZIP, DYNLOAD, SITE)
#: Entries of the bundle (and of the stdlib zip) carry this date: the bytes do not depend on
#: when the FMU was built.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: Always imported in the trace: zipimport needs zlib to read the (deflated) stdlib zip.
STARTUP_IMPORTS = ("zlib",)

#: What every Linux host has and a process must hold only once: glibc's libraries, its loader,
#: the GCC and C++ runtimes (the manylinux policies' core). Everything else is bundled.
SYSTEM_LIBRARIES = frozenset(
    {
        "libc.so.6",
        "libm.so.6",
        "libdl.so.2",
        "libpthread.so.0",
        "librt.so.1",
        "libutil.so.1",
        "libresolv.so.2",
        "libnsl.so.1",
        "libanl.so.1",
        "ld-linux-x86-64.so.2",
        "linux-vdso.so.1",
        "libgcc_s.so.1",
        "libstdc++.so.6",
    }
)
#: Search-path entries left as they are: the system's own library folders.
SYSTEM_DIRS = frozenset(
    {
        "/lib",
        "/lib64",
        "/usr/lib",
        "/usr/lib64",
        "/lib/x86_64-linux-gnu",
        "/usr/lib/x86_64-linux-gnu",
    }
)


class StandaloneError(RuntimeError):
    """A standalone bundle could not be made; the message says what is missing or refused."""


# -- the trace ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trace:
    """What the model's Python loaded in one traced run."""

    #: module name → its file (None: built in or frozen without a file)
    modules: dict[str, str | None]
    #: files the interpreter opened (an audit hook), absolute
    opened: tuple[str, ...]
    #: files mapped into the process (/proc/self/maps)
    maps: tuple[str, ...]
    #: the worst status of each run of the plan
    statuses: tuple[int, ...]
    messages: tuple[str, ...] = ()


def _start_value(sv: ET.Element) -> str:
    start = sv[0].get("start", "0")
    return {"INF": "inf", "-INF": "-inf"}.get(start, start)


def trace_plan(folder: Path, layout: Layout) -> str:
    """The driver's plan for the extracted FMU in `folder` (format: trace_driver.py).

    Runs: the defaults; each other choice of each choice parameter; a refused value (NaN for
    the first Real parameter), so that the error paths are traced too.
    """
    if " " in str(folder):  # the plan's words are separated by spaces
        raise StandaloneError(
            f"the trace cannot run an FMU extracted to a path with spaces: {folder} "
            "(the build extracts it into the temporary folder: set TMPDIR to one without spaces)"
        )
    md = ET.parse(folder / "modelDescription.xml").getroot()
    cosim = md.find("CoSimulation")
    identifier = cosim.get("modelIdentifier") if cosim is not None else None
    if not identifier:
        raise StandaloneError(f"{folder}: modelDescription.xml has no CoSimulation element")
    inputs, outputs = [], []
    for sv in md.iter("ScalarVariable"):
        if sv[0].tag != "Real":
            continue
        if sv.get("causality") == "input":
            inputs.append(f"{sv.get('valueReference')}={_start_value(sv)}")
        elif sv.get("causality") == "output":
            outputs.append(sv.get("valueReference", ""))
    derivatives = [
        str(e.vr) for e in layout.elements if e.var.causality == "input" and e.var.derivative
    ]
    lines = [
        f"fmu {folder} {identifier} {md.get('guid')}",
        "inputs " + " ".join(inputs),
        "outputs " + " ".join(outputs),
        "derivatives " + " ".join(derivatives),
        "run defaults",
    ]
    refused = False
    for e in layout.elements:
        spec = e.var.spec
        if e.var.causality != "parameter" or spec is None:
            continue
        if spec.choices and e.var.type == "String":
            for choice in spec.choices:
                if choice != spec.default:
                    lines.append(f"run {e.name}={choice} s:{e.vr}={choice}")
        elif e.var.type == "Real" and not refused:
            lines.append(f"run refused r:{e.vr}=nan")
            refused = True
    return "\n".join(lines) + "\n"


def site_directories() -> list[str]:
    """This environment's site directories (where the model's packages come from)."""
    import site

    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    return [d for d in dirs if Path(d).is_dir()]


def trace_fmu(folder: Path, plan: str, search: Iterable[str], libraries: Iterable[str]) -> Trace:
    """Run the extracted FMU in `folder` through the driver in a fresh `python -I -S`, with
    `search` on sys.path after the standard library; at the end STARTUP_IMPORTS are imported
    and `libraries` loaded (so that their dependencies are mapped too)."""
    with tempfile.TemporaryDirectory(prefix="dps_trace_") as tmp:
        plan_file = Path(tmp) / "plan.txt"
        plan_file.write_text(plan, encoding="utf-8")
        out = Path(tmp) / "trace.json"
        command = [sys.executable, "-I", "-S", str(DRIVER), str(plan_file), str(out)]
        command += [f"--path={p}" for p in search]
        command += [f"--load={lib}" for lib in libraries]
        command += [f"--import={name}" for name in STARTUP_IMPORTS]
        try:
            # -I: no PYTHON* variable and no user site reach it; the rest of the environment
            # does (OPENBLAS_CORETYPE, which some processors need for numpy's OpenBLAS).
            res = subprocess.run(
                command, capture_output=True, text=True, timeout=600, cwd=tmp, check=False
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise StandaloneError(f"tracing the model failed: {exc}") from exc
        if res.returncode != 0 or not out.is_file():
            raise StandaloneError(
                f"tracing the model failed (exit {res.returncode}):\n"
                f"{(res.stdout + res.stderr).strip()[-4000:]}"
            )
        doc = json.loads(out.read_text(encoding="utf-8"))
    return Trace(
        modules=doc["modules"],
        opened=tuple(doc["opened"]),
        maps=tuple(doc["maps"]),
        statuses=tuple(doc["statuses"]),
        messages=tuple(doc["messages"]),
    )


# -- what goes into the bundle --------------------------------------------------------------


def _real(path: str | Path) -> Path:
    return Path(os.path.realpath(path))


def _under(path: Path, folder: Path) -> PurePosixPath | None:
    try:
        return PurePosixPath(path.relative_to(folder).as_posix())
    except ValueError:
        return None


@dataclass(frozen=True)
class PythonInstallation:
    """Where the build's Python keeps its parts (real paths)."""

    libpython: Path
    stdlib: Path
    dynload: Path
    sites: tuple[Path, ...]

    @classmethod
    def current(cls) -> PythonInstallation:
        from orchestrator.fmu.gateway import libpython_path

        libpython = libpython_path()
        if libpython is None:
            raise StandaloneError(
                f"this Python ({sys.executable}) has no shared libpython, which a standalone FMU "
                "carries; use a Python built with --enable-shared"
            )
        paths = sysconfig.get_paths()
        dynload = sysconfig.get_config_var("DESTSHARED") or str(
            Path(paths["platstdlib"]) / "lib-dynload"
        )
        sites = tuple(sorted({_real(d) for d in site_directories()}, key=lambda p: -len(p.parts)))
        return cls(_real(libpython), _real(paths["stdlib"]), _real(dynload), sites)

    def site_of(self, path: Path) -> PurePosixPath | None:
        """`path` relative to the (deepest) site directory that holds it."""
        for site_dir in self.sites:
            rel = _under(path, site_dir)
            if rel is not None:
                return rel
        return None


@dataclass
class Selection:
    """The files to bundle, by destination (relative to resources/) → source."""

    stdlib: dict[str, Path] = field(default_factory=dict)  # name in the zip → source
    files: dict[str, Path] = field(default_factory=dict)  # path in resources → source
    elves: dict[str, ElfInfo] = field(default_factory=dict)  # path in resources → its ELF facts
    preload: list[str] = field(default_factory=list)
    #: the module files the trace loaded (they get .pyc files)
    traced: set[Path] = field(default_factory=set)
    #: library → the newest symbol version needed from it, for the host libraries
    requires: dict[str, str] = field(default_factory=dict)
    modules: int = 0


def _version_key(version: str) -> tuple[Any, ...]:
    name, _, number = version.rpartition("_")
    parts = tuple(int(p) if p.isdigit() else 0 for p in number.split("."))
    return (name, parts)


#: Left out of a bundled package: tests, and what nothing imports at run time (C sources and
#: headers, Cython declarations, type stubs, static libraries).
EXCLUDED_DIRS = frozenset({"tests", "test", "idle_test", "__pycache__"})
EXCLUDED_SUFFIXES = frozenset(
    {".pyc", ".pyi", ".pxd", ".pyx", ".h", ".hpp", ".c", ".cpp", ".f", ".f90", ".a", ".typed"}
)


def _unit(name: str, file: Path, modules: dict[str, str | None]) -> Path:
    """The import unit a module belongs to: its top-level package's folder, or the top-level
    module's own file. (Submodules an extension module makes, such as pyexpat.errors, carry
    its file: their unit is that of their top-level module.)"""
    top = name.partition(".")[0]
    top_file = modules.get(top)
    if top_file is not None:
        path = _real(top_file)
        return path.parent if path.name.startswith("__init__.") else path
    # A namespace package: the folder named after it, above the module's file.
    levels = name.count(".") + (1 if file.name.startswith("__init__.") else 0)
    folder = file.parents[levels - 1] if levels else file
    if folder.name != top:
        raise StandaloneError(f"module {name} ({file}) is in no folder named {top}")
    return folder


def _unit_files(unit: Path) -> list[Path]:
    if not unit.is_dir():
        return [unit]
    return sorted(
        p
        for p in unit.rglob("*")
        if p.is_file()
        and not EXCLUDED_DIRS.intersection(p.relative_to(unit).parts[:-1])
        and p.suffix not in EXCLUDED_SUFFIXES
    )


def select(trace: Trace, python: PythonInstallation, resources: Path) -> Selection:
    """Decide what to copy: the import unit (the whole top-level package, or the top-level
    module) of every module the trace loaded, data files opened under the installation, and
    the shared libraries those need.

    Whole packages, because the FMUs in one process share its one interpreter: the first that
    imports numpy (or json, or xml) serves every other FMU's imports from that package, so each
    FMU's copy must hold all of it. A top-level module missing from the first FMU's bundle is
    found in another's, which `fmus.common.environment` puts on sys.path after it. Modules the
    trace loaded get .pyc files; the rest of their packages are compiled when first imported.
    """
    out = Selection()
    resources = _real(resources)
    refused: list[str] = []

    def place(path: Path, what: str) -> None:
        rel = python.site_of(path)
        if rel is not None:
            out.files[f"{SITE}/{rel}"] = path
            return
        rel = _under(path, python.dynload)
        if rel is not None:
            out.files[f"{DYNLOAD}/{rel}"] = path
            return
        rel = _under(path, python.stdlib)
        if rel is not None:
            out.stdlib[str(rel)] = path
            return
        refused.append(f"{what} ({path})")

    units: dict[Path, str] = {}
    for name, file in sorted(trace.modules.items()):
        if name == "__main__" or file is None:
            continue
        path = _real(file)
        if _under(path, resources) is not None:
            continue  # the FMU's own modules
        out.traced.add(path)
        units.setdefault(_unit(name, path, trace.modules), name)
    for unit, name in sorted(units.items()):
        for path in _unit_files(unit):
            place(path, f"module {name}")
    out.modules = len(out.traced)
    for opened in trace.opened:
        path = _real(opened)
        if (
            path.suffix in (".py", ".pyc", ".so")
            or "__pycache__" in path.parts
            or not path.is_file()
        ):
            continue  # modules are taken from sys.modules; .pyc files are compiled anew
        if any(_under(path, d) is not None for d in (python.stdlib, *python.sites)):
            place(path, "data file")
    if refused:
        raise StandaloneError(
            "the model loaded files from outside the Python installation, its site-packages and "
            "the FMU's resources, which cannot be bundled: " + "; ".join(refused)
        )
    _select_libraries(out, trace, python)
    return out


def _beside(info: ElfInfo, needed: str) -> Path | None:
    """`needed` in the object's own $ORIGIN search path, where the object is now (numpy's
    extension modules find numpy.libs/ so, also those the trace did not load)."""
    for entry in info.search_path:
        if entry.startswith("$ORIGIN"):
            folder = Path(os.path.normpath(entry.replace("$ORIGIN", str(info.path.parent), 1)))
            if (folder / needed).is_file():
                return _real(folder / needed)
    return None


def _select_libraries(out: Selection, trace: Trace, python: PythonInstallation) -> None:
    """libpython, the NEEDED closure of every bundled ELF object, and the preload order."""
    mapped: dict[str, Path] = {}
    for entry in trace.maps:
        path = _real(entry)
        if not path.is_file() or not is_elf(path):
            continue
        try:
            info = read_elf(path)
        except ElfError:
            continue
        mapped.setdefault(info.name, path)
        mapped.setdefault(path.name, path)
    out.files[f"{LIB}/{read_elf(python.libpython).name}"] = python.libpython
    for dest, src in list(out.files.items()):
        if is_elf(src):
            out.elves[dest] = read_elf(src)
    # Breadth-first over NEEDED; `system` collects what goes into python/lib and is preloaded.
    system: dict[str, Path] = {}
    queue = sorted(out.elves)
    requires: dict[str, str] = {}
    while queue:
        info = out.elves[queue.pop(0)]
        for lib, versions in info.versions.items():
            if lib in SYSTEM_LIBRARIES and versions:
                newest = max(versions, key=_version_key)
                if lib not in requires or _version_key(newest) > _version_key(requires[lib]):
                    requires[lib] = newest
        for needed in info.needed:
            if needed in SYSTEM_LIBRARIES or any(e.name == needed for e in out.elves.values()):
                continue
            found = _beside(info, needed) or mapped.get(needed)
            if found is None:
                raise StandaloneError(
                    f"{info.path} needs {needed}, which is neither in its own library search "
                    "path nor loaded in the traced run, so the bundle cannot carry it"
                )
            rel = python.site_of(found)
            dest = f"{SITE}/{rel}" if rel is not None else f"{LIB}/{needed}"
            if rel is None:
                system[dest] = found
            out.files[dest] = found
            out.elves[dest] = read_elf(found)
            queue.append(dest)
    out.requires = dict(sorted(requires.items()))
    # Preload order: each library after the ones it needs (depth first, by name).
    by_name = {out.elves[d].name: d for d in system}
    order: list[str] = []

    def visit(dest: str, seen: set[str]) -> None:
        if dest in order or dest in seen:
            return
        seen.add(dest)
        for needed in sorted(out.elves[dest].needed):
            if needed in by_name:
                visit(by_name[needed], seen)
        order.append(dest)

    for dest in sorted(system):
        visit(dest, set())
    out.preload = order


# -- writing the bundle ---------------------------------------------------------------------


#: Compiled .pyc files by (source, its size and mtime, display name): both FMUs of a build
#: bundle mostly the same modules.
_PYC_CACHE: dict[tuple[str, int, int, str], bytes] = {}


def _pyc(source: Path, display: str) -> bytes:
    """A checked-hash .pyc of `source` (no timestamp: the same source gives the same bytes);
    `display` is the file name its code objects carry."""
    st = source.stat()
    key = (str(source), st.st_size, st.st_mtime_ns, display)
    cached = _PYC_CACHE.get(key)
    if cached is not None:
        return cached
    with tempfile.NamedTemporaryFile(prefix="dps_", suffix=".pyc") as tmp:
        try:
            py_compile.compile(
                str(source),
                cfile=tmp.name,
                dfile=display,
                doraise=True,
                invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH,
            )
        except py_compile.PyCompileError as exc:
            raise StandaloneError(f"{source} does not compile: {exc.msg}") from exc
        data = Path(tmp.name).read_bytes()
    _PYC_CACHE[key] = data
    return data


def zip_info(name: str, mode: int = 0o644) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3
    info.external_attr = (0o100000 | mode) << 16
    return info


def _search_path(dest: str, info: ElfInfo) -> str | None:
    """The rewritten DT_RUNPATH/DT_RPATH of a bundled object, or None to keep it: entries that
    point outside the bundle become $ORIGIN-relative paths to python/lib."""
    if not info.search_path:
        return None
    here = PurePosixPath(dest).parent
    lib = os.path.relpath(LIB, here)
    to_lib = "$ORIGIN" if lib == "." else f"$ORIGIN/{lib}"
    entries: list[str] = []
    for entry in info.search_path:
        if entry.startswith("$ORIGIN"):
            target = os.path.normpath(os.path.join(str(here), entry.replace("$ORIGIN", ".", 1)))
            keep = not target.startswith("..") and target.startswith(BUNDLE)
        else:
            keep = entry.rstrip("/") in SYSTEM_DIRS
        new = entry if keep else to_lib
        if new not in entries:
            entries.append(new)
    text = ":".join(entries)
    return None if text == ":".join(info.search_path) else text


def _copy_library(src: Path, target: Path, dest: str, info: ElfInfo) -> None:
    strip = shutil.which("strip")
    if info.has_debug_info and strip is not None:
        res = subprocess.run(
            [strip, "--strip-debug", "-o", str(target), str(src)],
            capture_output=True,
            text=True,
            check=False,
        )
        if res.returncode != 0:
            raise StandaloneError(f"strip failed on {src}: {res.stderr.strip()}")
    else:
        shutil.copyfile(src, target)
    target.chmod(0o755)
    new = _search_path(dest, info)
    if new is not None:
        try:
            set_search_path(target, new)
        except ElfError as exc:
            raise StandaloneError(
                f"cannot point {src}'s library search path into the FMU: {exc}"
            ) from exc


def _distributions(selection: Selection, python: PythonInstallation) -> dict[str, Any]:
    """The distributions whose files are bundled: name → (version, their dist-info folder)."""
    owners: dict[str, Any] = {}
    bundled = {dest[len(SITE) + 1 :] for dest in selection.files if dest.startswith(SITE + "/")}
    for dist in metadata.distributions(path=[str(p) for p in python.sites]):
        files = dist.files or []
        if any(str(PurePosixPath(f)) in bundled for f in files):
            name = dist.metadata["Name"]
            owners.setdefault(name, dist)
    return owners


def write_bundle(
    resources: Path, selection: Selection, python: PythonInstallation
) -> dict[str, Any]:
    """Copy the selection into resources/ and write the manifest; returns the manifest."""
    resources = Path(resources)
    root = resources / BUNDLE
    if root.exists():
        shutil.rmtree(root)
    cache_tag = sys.implementation.cache_tag
    files: dict[str, Path] = dict(selection.files)
    # Distribution metadata and licences (numpy's covers the libraries in numpy.libs).
    distributions = {}
    for name, dist in sorted(_distributions(selection, python).items()):
        distributions[name] = dist.version
        info_dir = None
        for f in dist.files or []:
            rel = PurePosixPath(f)
            if rel.parts and rel.parts[0].endswith(".dist-info"):
                info_dir = rel.parts[0]
                keep = (
                    rel.name == "METADATA"
                    or "licenses" in rel.parts
                    or rel.name.startswith(("LICENSE", "COPYING"))
                )
                if keep and python.site_of(_real(dist.locate_file(f))) is not None:
                    files[f"{SITE}/{rel}"] = _real(dist.locate_file(f))
        if info_dir is None:
            raise StandaloneError(f"distribution {name} has no dist-info to take its licence from")
    licence = python.stdlib / "LICENSE.txt"
    if licence.is_file():
        files[f"{BUNDLE}/LICENSE.txt"] = licence
    for dest, src in sorted(files.items()):
        target = resources / dest
        target.parent.mkdir(parents=True, exist_ok=True)
        if dest in selection.elves:
            _copy_library(src, target, dest, selection.elves[dest])
            continue
        shutil.copyfile(src, target)
        target.chmod(0o644)
        if target.suffix == ".py" and dest.startswith(SITE + "/") and src in selection.traced:
            pyc = target.parent / "__pycache__" / f"{target.stem}.{cache_tag}.pyc"
            pyc.parent.mkdir(exist_ok=True)
            pyc.write_bytes(_pyc(src, dest[len(SITE) + 1 :]))
            pyc.chmod(0o644)
    # The standard library's pure modules: one zip, sources and .pyc side by side (zipimport).
    zip_path = resources / STDLIB_ZIP
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, src in sorted(selection.stdlib.items()):
            zf.writestr(zip_info(name), src.read_bytes())
            if name.endswith(".py") and src in selection.traced:
                zf.writestr(zip_info(name + "c"), _pyc(src, name))
    manifest: dict[str, Any] = {
        "python": {
            "version": sys.version.split()[0],
            "implementation": sys.implementation.name,
            "cache_tag": cache_tag,
            "libpython": f"{LIB}/{read_elf(python.libpython).name}",
        },
        "distributions": distributions,
        "traced_modules": selection.modules,
        "stdlib_modules": sum(1 for rel in selection.stdlib if rel.endswith(".py")),
        "site_modules": sum(
            1 for d in selection.files if d.startswith(SITE + "/") and d.endswith((".py", ".so"))
        ),
        "search_path": list(SEARCH_PATH),
        "preload": selection.preload,
        "host_requires": selection.requires,
    }
    listed: dict[str, dict[str, Any]] = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        data = path.read_bytes()
        listed[path.relative_to(resources).as_posix()] = {
            "size": len(data),
            "sha256": hashlib.sha256(data).hexdigest(),
        }
    manifest["files"] = listed
    manifest["bytes"] = sum(f["size"] for f in listed.values())
    (resources / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest


def python_file_text(manifest: dict[str, Any]) -> str:
    """resources/dps_python.txt of a standalone FMU (format: fmus/common/gateway/dps_bridge.h)."""
    lines = [
        f"version={MAJOR_MINOR}",
        "standalone=1",
        f"libpython={manifest['python']['libpython']}",
        f"home={BUNDLE}",
        *(f"path={p}" for p in manifest["search_path"]),
        *(f"preload={p}" for p in manifest["preload"]),
    ]
    return "\n".join(lines) + "\n"


def environment_text() -> str:
    """resources/dps_environment.json of a standalone FMU, relative to resources/: the bundle's
    site-packages (what a Python host's interpreter puts before its own), its standard library
    as the fallback (last on sys.path: what an interpreter another FMU's bundle started lacks;
    see fmus/common/environment.py)."""
    document = {"standalone": True, "site": [SITE], "fallback": [STDLIB_ZIP, DYNLOAD]}
    return json.dumps(document, indent=2) + "\n"


def make_standalone(folder: Path, layout: Layout) -> dict[str, Any]:
    """Trace the extracted default build in `folder` and turn it into a standalone FMU in place:
    the bundle, its manifest, dps_python.txt and dps_environment.json. Returns the manifest."""
    resources = folder / "resources"
    python = PythonInstallation.current()
    plan = trace_plan(folder, layout)
    trace = trace_fmu(folder, plan, [str(s) for s in python.sites], [str(python.libpython)])
    if trace.statuses and trace.statuses[0] > 1:
        raise StandaloneError(
            "the traced run of the FMU's defaults failed: " + "; ".join(trace.messages[-5:])
        )
    selection = select(trace, python, resources)
    manifest = write_bundle(resources, selection, python)
    (resources / "dps_python.txt").write_text(python_file_text(manifest), encoding="utf-8")
    (resources / "dps_environment.json").write_text(environment_text(), encoding="utf-8")
    return manifest
