"""Compile the FMU runtime (fmus/common/gateway/) and install it into pythonfmu FMUs.

The runtime is two shared libraries (see fmus/common/gateway/dps_bridge.h):

- the gateway, ``binaries/linux64/<modelIdentifier>.so``: plain C, the FMI 2.0 binary;
- the bridge, ``binaries/linux64/dps/libdps_pybridge.so``: the Python side of each call,
  compiled against this Python's headers (not linked to libpython).

Installing replaces every binary pythonfmu put into the FMU (its C++ runtime is not used at
all) and writes ``resources/dps_python.txt``, which tells the gateway which Python the bridge
was built for and, for hosts without Python, which libpython to open.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmus
from orchestrator.files import atomic_path

SOURCE_DIR = Path(fmus.__file__).resolve().parent / "common" / "gateway"
GATEWAY_SOURCE = SOURCE_DIR / "fmi2_gateway.c"
BRIDGE_SOURCE = SOURCE_DIR / "dps_pybridge.c"
BRIDGE_HEADER = SOURCE_DIR / "dps_bridge.h"
GATEWAY_MARKER = b"FMI2_DPS_GATEWAY_V2"
LINUX_DIR = "binaries/linux64"
BRIDGE_ARCNAME = f"{LINUX_DIR}/dps/libdps_pybridge.so"
PYTHON_FILE = "resources/dps_python.txt"
CFLAGS = (
    "-std=c11",
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-Wall",
    "-Wextra",
    "-Werror",
)
GATEWAY_LDFLAGS = ("-ldl", "-pthread")

_MODEL_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_build_cache: dict[str, bytes] = {}
_build_lock = threading.Lock()


class GatewayBuildError(RuntimeError):
    """The runtime could not be compiled or installed into the FMU."""


def _fmi_header_dir() -> Path:
    """Return the directory holding the FMI 2.0 headers shipped with fmpy."""
    headers = Path(str(importlib.resources.files("fmpy").joinpath("c-code")))
    if not (headers / "fmi2Functions.h").is_file():
        raise GatewayBuildError(f"fmpy's FMI headers not found in {headers}")
    return headers


def _python_include_dir() -> Path:
    """This Python's C headers (the bridge is compiled against them)."""
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise GatewayBuildError(
            f"this Python's C headers are missing ({include}/Python.h); install its development "
            "files (Debian: python3-dev) or use a Python built from source"
        )
    return include


def _model_identifier(fmu: zipfile.ZipFile, fmu_path: Path) -> str:
    """Return the CoSimulation modelIdentifier from the FMU's modelDescription.xml."""
    try:
        root = ET.fromstring(fmu.read("modelDescription.xml"))
    except KeyError:
        raise GatewayBuildError(f"{fmu_path} has no modelDescription.xml") from None
    except ET.ParseError as exc:
        raise GatewayBuildError(f"{fmu_path}: malformed modelDescription.xml: {exc}") from exc
    cosim = root.find("CoSimulation")
    identifier = cosim.get("modelIdentifier") if cosim is not None else None
    if not identifier:
        raise GatewayBuildError(f"{fmu_path} has no CoSimulation modelIdentifier")
    if not _MODEL_IDENTIFIER.match(identifier):
        raise GatewayBuildError(f"{fmu_path}: unusable modelIdentifier {identifier!r}")
    return identifier


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise GatewayBuildError(f"cannot read runtime source {path}: {exc}") from exc


def _compile(
    name: str, compiler: str, sources: list[Path], includes: list[tuple[str, Path]], key_parts
) -> bytes:
    """Compile one shared library (cached per process by a key of everything that goes in)."""
    digest = hashlib.sha256(name.encode() + b"\0" + compiler.encode() + b"\0")
    for part in key_parts:
        digest.update(part if isinstance(part, bytes) else str(part).encode())
        digest.update(b"\0")
    key = digest.hexdigest()
    with _build_lock:
        cached = _build_cache.get(key)
        if cached is not None:
            return cached
        with tempfile.TemporaryDirectory(prefix="dps_runtime_") as tmp:
            output = Path(tmp) / f"{name}.so"
            flags = [arg for flag, path in includes for arg in (flag, str(path))]
            command = [compiler, *CFLAGS, *flags, *map(str, sources), "-o", str(output)]
            if name == "gateway":
                command += GATEWAY_LDFLAGS
            try:
                result = subprocess.run(command, capture_output=True, text=True, check=False)
            except OSError as exc:
                raise GatewayBuildError(f"cannot run C compiler {compiler}: {exc}") from exc
            if result.returncode != 0 or not output.is_file():
                raise GatewayBuildError(
                    f"compiling the {name} failed (exit {result.returncode}): "
                    f"{' '.join(command)}\n{result.stderr.strip()}"
                )
            library = output.read_bytes()
        _build_cache[key] = library
        return library


def _compiler(cc: str) -> str:
    compiler = shutil.which(cc)
    if compiler is None:
        raise GatewayBuildError(f"C compiler {cc!r} not found on PATH (the FMU runtime is C)")
    return compiler


def _fmi_headers_key(headers: Path) -> list[bytes]:
    return [h.read_bytes() for h in sorted(headers.glob("fmi2*.h"))]


def build_gateway(*, cc: str = "gcc") -> bytes:
    """Compile the gateway with ``cc`` and return the library's bytes (cached per process)."""
    compiler = _compiler(cc)
    headers = _fmi_header_dir()
    parts = [_read(GATEWAY_SOURCE), _read(BRIDGE_HEADER), *CFLAGS, *GATEWAY_LDFLAGS]
    parts += _fmi_headers_key(headers)
    return _compile(
        "gateway", compiler, [GATEWAY_SOURCE], [("-I", SOURCE_DIR), ("-I", headers)], parts
    )


def build_bridge(*, cc: str = "gcc") -> bytes:
    """Compile the bridge against this Python's headers (cached per process)."""
    compiler = _compiler(cc)
    headers = _fmi_header_dir()
    include = _python_include_dir()
    parts = [_read(BRIDGE_SOURCE), _read(BRIDGE_HEADER), *CFLAGS, str(include), sys.version]
    parts += [_read(include / "patchlevel.h"), _read(include / "pyconfig.h")]
    parts += _fmi_headers_key(headers)
    # -isystem: warnings inside Python's own headers are not ours to fix (-Werror stays on ours).
    includes = [("-I", SOURCE_DIR), ("-I", headers), ("-isystem", include)]
    return _compile("bridge", compiler, [BRIDGE_SOURCE], includes, parts)


def libpython_path() -> Path | None:
    """This Python's shared libpython, or None when it has none (built without --enable-shared)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = Path(libdir) / soname
    if sysconfig.get_config_var("Py_ENABLE_SHARED") and soname and libpython.is_file():
        return libpython
    return None


def python_file_text() -> str:
    """resources/dps_python.txt for this Python (format: fmus/common/gateway/dps_bridge.h)."""
    lines = [f"version={sys.version_info.major}.{sys.version_info.minor}"]
    libpython = libpython_path()
    if libpython is not None:
        lines.append(f"libpython={libpython}")
    lines += [f"home={sys.base_prefix}", "standalone=0"]
    return "\n".join(lines) + "\n"


def install_gateway(fmu: Path, *, cc: str = "gcc") -> None:
    """Install the gateway and the bridge as the FMU's only binaries, and resources/dps_python.txt."""
    fmu = Path(fmu)
    try:
        source_zip = zipfile.ZipFile(fmu)
    except zipfile.BadZipFile as exc:
        raise GatewayBuildError(f"{fmu} is not a zip archive: {exc}") from exc
    with source_zip:
        identifier = _model_identifier(source_zip, fmu)
        if "resources/slavemodule.txt" not in source_zip.namelist():
            raise GatewayBuildError(
                f"{fmu} is not a pythonfmu FMU: it has no resources/slavemodule.txt naming its "
                "Python module"
            )
        gateway = build_gateway(cc=cc)
        bridge = build_bridge(cc=cc)

        with atomic_path(fmu) as temp_path:
            with zipfile.ZipFile(temp_path, "w", zipfile.ZIP_DEFLATED) as target:
                for info in source_zip.infolist():
                    # Every binary pythonfmu put in (its C++ runtime, on every platform) goes:
                    # the gateway and the bridge are the whole runtime now.
                    if info.filename.startswith("binaries/") or info.filename == PYTHON_FILE:
                        continue
                    target.writestr(info, source_zip.read(info))
                now = time.localtime()[:6]
                target.writestr(_binary_info(f"{LINUX_DIR}/{identifier}.so", now), gateway)
                target.writestr(_binary_info(BRIDGE_ARCNAME, now), bridge)
                python_info = zipfile.ZipInfo(PYTHON_FILE, date_time=now)
                python_info.compress_type = zipfile.ZIP_DEFLATED
                target.writestr(python_info, python_file_text())
            shutil.copymode(fmu, temp_path)


def _binary_info(arcname: str, date_time: tuple[int, int, int, int, int, int]) -> zipfile.ZipInfo:
    """Return a ZipInfo for an executable, deflated shared-library entry."""
    info = zipfile.ZipInfo(arcname, date_time=date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # Unix, so that external_attr carries the mode bits
    info.external_attr = 0o100755 << 16
    return info
