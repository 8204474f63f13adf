"""Run an FMU through its own runtime and report what its Python loaded (the standalone build).

    python -I -S trace_driver.py PLAN OUT [--path=DIR]... [--load=LIBRARY]... [--import=NAME]...

Run by `orchestrator.fmu.standalone` in a fresh interpreter of the build's Python, with no site
(-S) and no PYTHON* variables (-I), so that nothing is imported but what the interpreter needs to
start and what the FMU imports. The FMU (an extracted default build) is loaded with ctypes and
driven through its fmi2 functions, as a Python host such as fmpy drives it: the gateway finds
this interpreter, the bridge imports the model script, the script adds the build's site-packages
(resources/dps_environment.json) and imports the model. The ctypes modules this script needs are
taken out of sys.modules before the FMU is loaded, so that only what the FMU imports (again, if
it needs them too) is reported.

--path entries go on sys.path after the standard library (the build's site-packages, as plain
folders: their .pth files are not the model's). After the runs, --import modules are imported
(those the bundle itself needs at start-up) and --load libraries are loaded (a libpython that this
process has linked in statically: its dependencies are then mapped as the loader resolves them).

PLAN holds one directive per line (values are plain text: no parsing library is imported):

    fmu UNZIP_DIR MODEL_IDENTIFIER GUID
    inputs VR=VALUE ...           real inputs, set before every step
    outputs VR ...                reals read after every step
    derivatives VR ...            inputs given first derivatives (canInterpolateInputs)
    run NAME [r|i|s:VR=VALUE]...  one instance: the settings, then the whole call sequence

Each `run` instantiates, sets its values in initialisation mode, steps, reads, gets, serialises,
restores and frees FMU states, resets and runs again; a run whose settings the model refuses
ends after the refusal (its error path is part of the trace). OUT gets one JSON document:
{"modules": {name: file or null}, "opened": [files opened, from the "open" audit event],
"maps": [paths of mapped files], "statuses": [worst status per run], "messages": [...]}.
"""

import sys

_STARTUP = set(sys.modules)

import ctypes  # noqa: E402  (after the start-up snapshot on purpose)

_DRIVER = set(sys.modules) - _STARTUP

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
COSIMULATION = 1
STEP = 0.01

_Logger = ctypes.CFUNCTYPE(
    None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
    ctypes.c_char_p,
)  # fmt: skip


class _Callbacks(ctypes.Structure):
    _fields_ = [
        ("logger", _Logger),
        ("allocateMemory", ctypes.c_void_p),
        ("freeMemory", ctypes.c_void_p),
        ("stepFinished", ctypes.c_void_p),
        ("componentEnvironment", ctypes.c_void_p),
    ]


MESSAGES: list[str] = []


def _log(env, name, status, category, fmt, message) -> None:
    # The runtime logs every message as ("%s", text).
    MESSAGES.append(f"{status}: {(message or b'').decode('utf-8', 'replace')}")


_LOGGER = _Logger(_log)
_CALLBACKS = _Callbacks(_LOGGER, None, None, None, None)


class Fmu:
    """The fmi2 functions of one extracted FMU, loaded RTLD_LOCAL as hosts do."""

    def __init__(self, folder: str, identifier: str, guid: str) -> None:
        self.lib = ctypes.CDLL(f"{folder}/binaries/linux64/{identifier}.so", mode=ctypes.RTLD_LOCAL)
        self.guid = guid.encode()
        self.uri = ("file://" + folder + "/resources").encode()
        f = self.lib
        f.fmi2Instantiate.restype = ctypes.c_void_p
        f.fmi2Instantiate.argtypes = [
            ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
            ctypes.POINTER(_Callbacks), ctypes.c_int, ctypes.c_int,
        ]  # fmt: skip
        for name in (
            "fmi2FreeInstance",
            "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode",
            "fmi2Terminate",
            "fmi2Reset",
        ):
            getattr(f, name).argtypes = [ctypes.c_void_p]
        f.fmi2FreeInstance.restype = None
        f.fmi2SetupExperiment.argtypes = [
            ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
            ctypes.c_double,
        ]  # fmt: skip
        f.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        f.fmi2SetDebugLogging.argtypes = [
            ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p,
        ]  # fmt: skip
        vrs = ctypes.POINTER(ctypes.c_uint)
        for kind, ctype in (
            ("Real", ctypes.c_double),
            ("Integer", ctypes.c_int),
            ("String", ctypes.c_char_p),
        ):
            for verb in ("Get", "Set"):
                getattr(f, f"fmi2{verb}{kind}").argtypes = [
                    ctypes.c_void_p, vrs, ctypes.c_size_t, ctypes.POINTER(ctype),
                ]  # fmt: skip
        f.fmi2SetRealInputDerivatives.argtypes = [
            ctypes.c_void_p, vrs, ctypes.c_size_t, ctypes.POINTER(ctypes.c_int),
            ctypes.POINTER(ctypes.c_double),
        ]  # fmt: skip
        state = ctypes.POINTER(ctypes.c_void_p)
        f.fmi2GetFMUstate.argtypes = [ctypes.c_void_p, state]
        f.fmi2SetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        f.fmi2FreeFMUstate.argtypes = [ctypes.c_void_p, state]
        f.fmi2SerializedFMUstateSize.argtypes = [
            ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t),
        ]  # fmt: skip
        f.fmi2SerializeFMUstate.argtypes = [
            ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t,
        ]  # fmt: skip
        f.fmi2DeSerializeFMUstate.argtypes = [
            ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t, state,
        ]  # fmt: skip


def _array(ctype, values):
    return (ctype * max(1, len(values)))(*values)


def _set(fmu: Fmu, c, kind: str, vr: int, text: str) -> int:
    refs = _array(ctypes.c_uint, [vr])
    if kind == "r":
        return fmu.lib.fmi2SetReal(c, refs, 1, _array(ctypes.c_double, [float(text)]))
    if kind == "i":
        return fmu.lib.fmi2SetInteger(c, refs, 1, _array(ctypes.c_int, [int(text)]))
    return fmu.lib.fmi2SetString(c, refs, 1, _array(ctypes.c_char_p, [text.encode()]))


def _steps(fmu: Fmu, c, plan: dict, t: float, n: int, statuses: list[int]) -> float:
    f = fmu.lib
    inputs = plan["inputs"]
    outputs = plan["outputs"]
    in_refs = _array(ctypes.c_uint, [vr for vr, _ in inputs])
    in_values = _array(ctypes.c_double, [v for _, v in inputs])
    out_refs = _array(ctypes.c_uint, outputs)
    out_values = _array(ctypes.c_double, [0.0] * len(outputs))
    derivs = plan["derivatives"]
    d_refs = _array(ctypes.c_uint, derivs)
    d_orders = _array(ctypes.c_int, [1] * len(derivs))
    d_values = _array(ctypes.c_double, [0.1] * len(derivs))
    for _ in range(n):
        statuses.append(f.fmi2SetReal(c, in_refs, len(inputs), in_values))
        if derivs:
            statuses.append(
                f.fmi2SetRealInputDerivatives(c, d_refs, len(derivs), d_orders, d_values)
            )
        statuses.append(f.fmi2DoStep(c, t, STEP, 1))
        statuses.append(f.fmi2GetReal(c, out_refs, len(outputs), out_values))
        t += STEP
    return t


def _run(fmu: Fmu, plan: dict, name: str, settings: list[tuple[str, int, str]]) -> list[int]:
    """The whole call sequence of one instance (its statuses); stops at the first refusal of
    its settings; ends with a step the model refuses."""
    f = fmu.lib
    statuses: list[int] = []
    c = f.fmi2Instantiate(name.encode(), COSIMULATION, fmu.guid, fmu.uri, _CALLBACKS, 0, 1)
    if not c:
        raise SystemExit(f"fmi2Instantiate failed: {MESSAGES[-3:]}")
    try:
        statuses.append(f.fmi2SetDebugLogging(c, 1, 0, None))
        statuses.append(f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
        statuses.append(f.fmi2EnterInitializationMode(c))
        for kind, vr, text in settings:
            statuses.append(_set(fmu, c, kind, vr, text))
        statuses.append(f.fmi2ExitInitializationMode(c))
        if max(statuses) >= ERROR:
            return statuses
        t = _steps(fmu, c, plan, 0.0, 3, statuses)
        # FMU states: get, serialise, deserialise, restore, free.
        state = ctypes.c_void_p()
        statuses.append(f.fmi2GetFMUstate(c, ctypes.byref(state)))
        size = ctypes.c_size_t()
        statuses.append(f.fmi2SerializedFMUstateSize(c, state, ctypes.byref(size)))
        blob = ctypes.create_string_buffer(size.value)
        statuses.append(f.fmi2SerializeFMUstate(c, state, blob, size.value))
        copy = ctypes.c_void_p()
        statuses.append(f.fmi2DeSerializeFMUstate(c, blob, size.value, ctypes.byref(copy)))
        _steps(fmu, c, plan, t, 2, statuses)
        statuses.append(f.fmi2SetFMUstate(c, copy))
        statuses.append(f.fmi2FreeFMUstate(c, ctypes.byref(copy)))
        statuses.append(f.fmi2FreeFMUstate(c, ctypes.byref(state)))
        # Strings and integers are read too (every getter of the bridge).
        strings = _array(ctypes.c_char_p, [None])
        ints = _array(ctypes.c_int, [0])
        for kind, vr, _ in settings:
            one = _array(ctypes.c_uint, [vr])
            if kind == "s":
                statuses.append(f.fmi2GetString(c, one, 1, strings))
            elif kind == "i":
                statuses.append(f.fmi2GetInteger(c, one, 1, ints))
        statuses.append(f.fmi2Terminate(c))
        statuses.append(f.fmi2Reset(c))
        statuses.append(f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
        statuses.append(f.fmi2EnterInitializationMode(c))
        statuses.append(f.fmi2ExitInitializationMode(c))
        _steps(fmu, c, plan, 0.0, 1, statuses)
        # Last, a step the model refuses (its error path; not counted in the statuses).
        f.fmi2DoStep(c, -1.0, -STEP, 1)
    finally:
        f.fmi2FreeInstance(c)
    return statuses


def read_plan(path: str) -> tuple[tuple[str, str, str], dict, list]:
    plan: dict = {"inputs": [], "outputs": [], "derivatives": []}
    runs: list[tuple[str, list[tuple[str, int, str]]]] = []
    where = ("", "", "")
    with open(path, encoding="utf-8") as fh:
        for line in fh.read().splitlines():
            words = line.split(" ")
            head, rest = words[0], words[1:]
            if head == "fmu":
                where = (rest[0], rest[1], rest[2])
            elif head == "inputs":
                plan["inputs"] = [
                    (int(a), float(b)) for a, _, b in (w.partition("=") for w in rest)
                ]
            elif head in ("outputs", "derivatives"):
                plan[head] = [int(w) for w in rest]
            elif head == "run":
                settings = []
                for w in rest[1:]:
                    kind, _, assignment = w.partition(":")
                    vr, _, value = assignment.partition("=")
                    settings.append((kind, int(vr), value))
                runs.append((rest[0], settings))
            elif head:
                raise SystemExit(f"{path}: unknown directive {head!r}")
    return where, plan, runs


def loaded_modules() -> dict[str, str | None]:
    """Every module in sys.modules and the file it came from (None: built in, or frozen)."""
    out: dict[str, str | None] = {}
    for name, module in list(sys.modules.items()):
        spec = getattr(module, "__spec__", None)
        origin = getattr(spec, "origin", None) if spec is not None else None
        if origin in (None, "built-in", "frozen"):
            origin = getattr(module, "__file__", None)
        out[name] = origin if isinstance(origin, str) else None
    return out


def mapped_files() -> list[str]:
    with open("/proc/self/maps", encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    paths = {line.split(None, 5)[5] for line in lines if len(line.split(None, 5)) == 6}
    return sorted(p for p in paths if p.startswith("/"))


def main(argv: list[str]) -> None:
    plan_path, out_path = argv[0], argv[1]
    options: dict[str, list[str]] = {"--path": [], "--load": [], "--import": []}
    for arg in argv[2:]:
        key, _, value = arg.partition("=")
        options[key].append(value)
    sys.path.extend(options["--path"])
    (folder, identifier, guid), plan, runs = read_plan(plan_path)
    fmu = Fmu(folder, identifier, guid)
    # What this script imported is not the FMU's: out of sys.modules (imported again if needed).
    for name in _DRIVER:
        sys.modules.pop(name, None)
    opened: list[str] = []

    def audit(event: str, args: tuple) -> None:
        if event == "open" and isinstance(args[0], str) and args[0].startswith("/"):
            opened.append(args[0])

    sys.addaudithook(audit)
    statuses = [max(_run(fmu, plan, name, settings)) for name, settings in runs]
    for name in options["--import"]:
        __import__(name)
    modules = loaded_modules()
    for library in options["--load"]:
        ctypes.CDLL(library, mode=ctypes.RTLD_LOCAL)
    maps = mapped_files()
    import json

    document = {
        "modules": modules,
        "opened": sorted(set(opened)),
        "maps": maps,
        "statuses": statuses,
        "messages": MESSAGES,
    }
    with open(out_path, "w", encoding="utf-8") as fh:
        json.dump(document, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
