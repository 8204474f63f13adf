"""orchestrator.fmu.elf: what a shared library needs and where it looks, read and rewritten."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import pytest

from orchestrator.fmu.elf import ElfError, is_elf, read_elf, set_search_path

LONG = "/opt/a/rather/long/folder/of/the/build/machine/lib"
SOURCE = "#include <math.h>\ndouble probe(double x) { return cos(x); }\n"


def _compile(tmp_path, name: str, *flags: str, source: str = SOURCE):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is needed")
    src = tmp_path / f"{name}.c"
    src.write_text(source)
    out = tmp_path / name
    subprocess.run([gcc, "-O1", str(src), "-o", str(out), *flags, "-lm"], check=True)
    return out


@pytest.fixture
def library(tmp_path):
    return _compile(
        tmp_path,
        "libprobe.so.1.2",
        "-shared",
        "-fPIC",
        "-g",
        "-Wl,-soname,libprobe.so.1",
        f"-Wl,-rpath,{LONG}:$ORIGIN/../numpy.libs",
        "-Wl,--enable-new-dtags",
    )


def test_a_library_s_name_needs_search_path_and_versions_are_read(library):
    info = read_elf(library)
    assert info.soname == "libprobe.so.1" and info.name == "libprobe.so.1"
    assert info.needed == ("libm.so.6",)  # cos() only: no symbol of libc itself
    assert info.search_tag == "RUNPATH" and info.search_path == (LONG, "$ORIGIN/../numpy.libs")
    assert info.has_debug_info and not info.executable
    assert any(v.startswith("GLIBC_2.") for v in info.versions.get("libm.so.6", ()))


def test_an_executable_and_an_old_style_rpath_are_told_apart(tmp_path):
    exe = _compile(
        tmp_path,
        "probe",
        f"-Wl,-rpath,{LONG}",
        "-Wl,--disable-new-dtags",
        source=SOURCE + "int main(void) { return probe(0.0) > 2.0; }\n",
    )
    info = read_elf(exe)
    assert info.executable and info.soname is None and info.name == "probe"
    assert info.search_tag == "RPATH" and info.search_path == (LONG,)
    assert not info.has_debug_info


def test_a_search_path_is_rewritten_in_place_and_the_library_still_loads(library):
    set_search_path(library, "$ORIGIN/../..")
    info = read_elf(library)
    assert info.search_path == ("$ORIGIN/../..",) and info.soname == "libprobe.so.1"
    lib = ctypes.CDLL(str(library), mode=ctypes.RTLD_LOCAL)
    lib.probe.restype = ctypes.c_double
    lib.probe.argtypes = [ctypes.c_double]
    assert lib.probe(0.0) == 1.0


def test_a_longer_search_path_or_none_at_all_is_refused(library, tmp_path):
    with pytest.raises(ElfError, match="longer than the one it replaces"):
        set_search_path(library, "$ORIGIN/" + "x" * 200)
    plain = _compile(tmp_path, "libplain.so", "-shared", "-fPIC")
    with pytest.raises(ElfError, match="has no RPATH or RUNPATH"):
        set_search_path(plain, "$ORIGIN")


def test_what_is_not_elf_is_said_so(tmp_path):
    text = tmp_path / "notes.so"
    text.write_text("not a library")
    assert not is_elf(text)
    with pytest.raises(ElfError, match="is not an ELF object"):
        read_elf(text)
