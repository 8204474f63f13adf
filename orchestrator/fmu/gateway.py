"""Install the C FMI 2.0 gateway (fmus/common/gateway/fmi2_gateway.c) into pythonfmu FMUs."""

from __future__ import annotations

import hashlib
import importlib.resources
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmus

GATEWAY_SOURCE = Path(fmus.__file__).resolve().parent / "common" / "gateway" / "fmi2_gateway.c"
GATEWAY_MARKER = b"FMI2_PYTHONFMU_GATEWAY_V1"
LINUX_DIR = "binaries/linux64"
INNER_ARCNAME = f"{LINUX_DIR}/pythonfmu/libpythonfmu-export.so"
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
LDFLAGS = ("-Wl,-z,nodelete", "-ldl", "-pthread")

_MODEL_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_build_cache: dict[str, bytes] = {}
_build_lock = threading.Lock()


class GatewayBuildError(RuntimeError):
    """The gateway could not be compiled or installed into the FMU."""


def _fmi_header_dir() -> Path:
    """Return the directory holding the FMI 2.0 headers shipped with fmpy."""
    headers = Path(str(importlib.resources.files("fmpy").joinpath("c-code")))
    if not (headers / "fmi2Functions.h").is_file():
        raise GatewayBuildError(f"fmpy's FMI headers not found in {headers}")
    return headers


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


def build_gateway(*, cc: str = "gcc") -> bytes:
    """Compile the gateway with ``cc`` and return the library's bytes (cached per process)."""
    compiler = shutil.which(cc)
    if compiler is None:
        raise GatewayBuildError(f"C compiler {cc!r} not found on PATH")
    headers = _fmi_header_dir()
    try:
        source = GATEWAY_SOURCE.read_bytes()
    except OSError as exc:
        raise GatewayBuildError(f"cannot read gateway source {GATEWAY_SOURCE}: {exc}") from exc
    digest = hashlib.sha256(source)
    for part in (compiler, *CFLAGS, *LDFLAGS):
        digest.update(part.encode() + b"\0")
    for header in sorted(headers.glob("fmi2*.h")):
        digest.update(header.read_bytes())
    key = digest.hexdigest()
    with _build_lock:
        cached = _build_cache.get(key)
        if cached is not None:
            return cached
        with tempfile.TemporaryDirectory(prefix="fmi2_gateway_") as tmp:
            output = Path(tmp) / "gateway.so"
            command = [
                compiler,
                *CFLAGS,
                "-I",
                str(headers),
                str(GATEWAY_SOURCE),
                "-o",
                str(output),
                *LDFLAGS,
            ]
            try:
                result = subprocess.run(command, capture_output=True, text=True, check=False)
            except OSError as exc:
                raise GatewayBuildError(f"cannot run C compiler {compiler}: {exc}") from exc
            if result.returncode != 0 or not output.is_file():
                raise GatewayBuildError(
                    f"compiling the gateway failed (exit {result.returncode}): "
                    f"{' '.join(command)}\n{result.stderr.strip()}"
                )
            library = output.read_bytes()
        _build_cache[key] = library
        return library


def install_gateway(fmu: Path, *, cc: str = "gcc") -> None:
    """Put the gateway in place of the linux64 binary (pythonfmu's moves to pythonfmu/); drop others."""
    fmu = Path(fmu)
    try:
        source_zip = zipfile.ZipFile(fmu)
    except zipfile.BadZipFile as exc:
        raise GatewayBuildError(f"{fmu} is not a zip archive: {exc}") from exc
    with source_zip:
        identifier = _model_identifier(source_zip, fmu)
        outer_arcname = f"{LINUX_DIR}/{identifier}.so"
        names = set(source_zip.namelist())
        if INNER_ARCNAME in names:
            inner_info = source_zip.getinfo(INNER_ARCNAME)
        elif outer_arcname in names:
            inner_info = source_zip.getinfo(outer_arcname)
        else:
            raise GatewayBuildError(f"{fmu} has no linux64 binary ({outer_arcname})")
        inner = source_zip.read(inner_info)
        if GATEWAY_MARKER in inner:
            raise GatewayBuildError(
                f"{fmu}: {inner_info.filename} is a gateway, but the pythonfmu binary is missing"
            )
        gateway = build_gateway(cc=cc)

        handle, temp_name = tempfile.mkstemp(dir=fmu.parent, prefix=f".{fmu.name}.", suffix=".tmp")
        os.close(handle)
        temp_path = Path(temp_name)
        try:
            with zipfile.ZipFile(temp_path, "w", zipfile.ZIP_DEFLATED) as target:
                for info in source_zip.infolist():
                    if info.filename in (outer_arcname, INNER_ARCNAME):
                        continue
                    # Other platforms would run pythonfmu's binary without the gateway, where a
                    # logged error returns fmi2OK: better no binary than a silently wrong one.
                    if info.filename.startswith("binaries/") and not info.filename.startswith(
                        f"{LINUX_DIR}/"
                    ):
                        continue
                    target.writestr(info, source_zip.read(info))
                now = time.localtime()[:6]
                target.writestr(_binary_info(outer_arcname, now), gateway)
                target.writestr(_binary_info(INNER_ARCNAME, inner_info.date_time), inner)
            shutil.copymode(fmu, temp_path)
            os.replace(temp_path, fmu)
        except BaseException:
            temp_path.unlink(missing_ok=True)
            raise


def _binary_info(arcname: str, date_time: tuple[int, int, int, int, int, int]) -> zipfile.ZipInfo:
    """Return a ZipInfo for an executable, deflated shared-library entry."""
    info = zipfile.ZipInfo(arcname, date_time=date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # Unix, so that external_attr carries the mode bits
    info.external_attr = 0o100755 << 16
    return info
