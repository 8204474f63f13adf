"""`dps-cosim build`: quick when nothing changed, clear when pythonfmu fails or is missing."""

from __future__ import annotations

import builtins
import time
import zipfile
from pathlib import Path

import pytest

from orchestrator.fmu import build as build_mod
from orchestrator.fmu.build import (
    BuildError,
    BuildOptions,
    build_fmu,
    build_fmu_report,
    build_key,
    fmu_folder,
)


def test_second_build_is_skipped_by_its_key(tmp_path):
    first = build_fmu("plant", BuildOptions(2, 11), tmp_path)
    stamp = first.stat().st_mtime_ns
    t0 = time.perf_counter()
    again = build_fmu("plant", BuildOptions(2, 11), tmp_path)
    assert again == first and first.stat().st_mtime_ns == stamp
    assert time.perf_counter() - t0 < 1.0
    # Another K is another key: it builds.
    assert build_key("plant", BuildOptions(2, 11)) != build_key("plant", BuildOptions(2, 12))
    with zipfile.ZipFile(first) as z:
        names = z.read("modelDescription.xml").decode()
    assert "w_profile[11]" in names and "w_profile[12]" not in names


def test_a_build_records_its_wall_time_and_sizes(tmp_path):
    first = build_fmu_report("plant", BuildOptions(2, 16), tmp_path)
    assert first.built_now and first.build_seconds > 0 and not first.standalone
    assert 0 < first.zipped_bytes < first.unpacked_bytes
    again = build_fmu_report("plant", BuildOptions(2, 16), tmp_path)
    assert not again.built_now and again.build_seconds == first.build_seconds


def test_standalone_fmus_are_another_build_in_a_folder_of_their_own():
    assert build_key("plant", BuildOptions(2, 11)) != build_key(
        "plant", BuildOptions(2, 11, standalone=True)
    )
    root = Path("build/fmus")
    assert fmu_folder(root, BuildOptions()) == root
    assert fmu_folder(root, BuildOptions(standalone=True)) == root / "standalone"
    assert fmu_folder(root, BuildOptions(3, 101)) == root / "n3_K101"
    assert fmu_folder(root, BuildOptions(3, 101, standalone=True)) == root / "n3_K101/standalone"


def test_a_failing_pythonfmu_build_reports_its_own_message(tmp_path, monkeypatch):
    from pythonfmu.builder import FmuBuilder

    def boom(*args, **kwargs):
        raise ValueError("No such file dps_plant_fmu.py (pythonfmu's words)")

    monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(boom))
    with pytest.raises(BuildError) as err:
        build_fmu("plant", BuildOptions(2, 13), tmp_path, force=True)
    assert "pythonfmu failed to build the plant FMU" in str(err.value)
    assert "(pythonfmu's words)" in str(err.value)


def test_missing_pythonfmu_is_a_clear_error(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_pythonfmu(name, *args, **kwargs):
        if name.startswith("pythonfmu"):
            raise ImportError("No module named 'pythonfmu'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pythonfmu)
    with pytest.raises(BuildError, match="pythonfmu is not installed"):
        build_fmu("plant", BuildOptions(2, 14), tmp_path, force=True)


@pytest.mark.parametrize(("n", "k"), [(0, 101), (2, 0), (65, 101)])
def test_bad_build_options_are_refused(n, k):
    with pytest.raises(BuildError):
        BuildOptions(n, k)


def test_unknown_model(tmp_path):
    with pytest.raises(BuildError, match="unknown model 'valve'"):
        build_fmu("valve", BuildOptions(), tmp_path)
    assert set(build_mod.MODELS) == {"plant", "agents"}


def test_a_missing_compiler_is_a_build_error(tmp_path, monkeypatch):
    from orchestrator.fmu import gateway

    monkeypatch.setattr(gateway, "_build_cache", {})
    real = gateway.install_gateway
    monkeypatch.setattr(gateway, "install_gateway", lambda fmu: real(fmu, cc="no-such-cc"))
    with pytest.raises(BuildError, match="C compiler 'no-such-cc' not found"):
        build_fmu("plant", BuildOptions(2, 15), tmp_path, force=True)
