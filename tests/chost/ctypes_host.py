"""A Python host in a few lines of ctypes, for a Python of any version (no fmpy needed there).

    python3.Y -I ctypes_host.py FOLDER...

Each FOLDER is an extracted FMU. For each, twice: load its binary as fmpy does (dlopen
RTLD_LOCAL), fmi2Instantiate a co-simulation instance, collect what the FMU logs, free the
instance if there is one. Prints one JSON object: per folder whether an instance was made and
the messages; and which files of FMU bundles (`resources/python/`) this process mapped.

Linux x86_64 only, like the FMUs: the logger is declared with the "%s" argument as a sixth
parameter, which the System V ABI passes in the same register whether or not it is variadic.
"""

import ctypes
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

LOGGER = ctypes.CFUNCTYPE(
    None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
    ctypes.c_char_p,
)  # fmt: skip


class Callbacks(ctypes.Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", ctypes.c_void_p),
        ("freeMemory", ctypes.c_void_p),
        ("stepFinished", ctypes.c_void_p),
        ("componentEnvironment", ctypes.c_void_p),
    ]


def run(folder: Path) -> dict:
    md = ET.parse(str(folder / "modelDescription.xml")).getroot()
    identifier = md.find("CoSimulation").get("modelIdentifier")
    lib = ctypes.CDLL(str(folder / "binaries" / "linux64" / (identifier + ".so")))
    libc = ctypes.CDLL(None)
    messages = []

    def log(env, name, status, category, fmt, arg):
        text = (arg if fmt == b"%s" and arg is not None else fmt or b"").decode("utf-8", "replace")
        messages.append({"status": status, "message": text})

    logger = LOGGER(log)
    callbacks = Callbacks(
        logger,
        ctypes.cast(libc.calloc, ctypes.c_void_p),
        ctypes.cast(libc.free, ctypes.c_void_p),
        None,
        None,
    )
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [
        ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
        ctypes.POINTER(Callbacks), ctypes.c_int, ctypes.c_int,
    ]  # fmt: skip
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    made = []
    for attempt in ("first", "second"):
        component = lib.fmi2Instantiate(
            identifier.encode() + b"_" + attempt.encode(),
            1,  # fmi2CoSimulation
            md.get("guid").encode(),
            (folder / "resources").resolve().as_uri().encode(),
            ctypes.byref(callbacks),
            0,
            0,
        )
        made.append(component is not None)
        if component is not None:
            lib.fmi2FreeInstance(component)
    return {"instantiated": made, "messages": messages}


def main() -> None:
    out = {"version": sys.version.split()[0]}
    out["fmus"] = {folder: run(Path(folder)) for folder in sys.argv[1:]}
    with open("/proc/self/maps") as fh:
        out["bundle_maps"] = sorted({ln.split()[-1] for ln in fh if "/resources/python/" in ln})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
