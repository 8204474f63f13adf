"""Probe models for the runtime tests: plain pythonfmu slaves, built into FMUs with the runtime.

- `GwFull` has a variable of every type, input and output derivatives, and a `mode` that
  makes do_step return False (fmi2Discard) or raise, for the state machine and misuse tests.
- `GwFast` has the optional fast paths (get_real_into / set_real_from) and records what the
  bridge handed it; it has no Boolean variable.
- `GwIo` has the io buffers (io_buffers, get_real_io, …), good or of a kind the bridge must
  refuse by instance name, and the memoryview paths beside them; it records which path ran.
- `GwInfo` reports the interpreter it runs in (String output `pyinfo`), for the start-up tests.
"""

from __future__ import annotations

import json
import shutil
import site
import sys
import textwrap
from pathlib import Path

#: A line of a probe's source that build_pythonfmu replaces with DECLARE.
DECLARE_HERE = "# gwprobes.DECLARE\n"
#: The kinds of variable the probes declare.
DECLARE = textwrap.dedent(
    """
    from pythonfmu import Fmi2Causality, Fmi2Variability, Real, String
    from pythonfmu.enums import Fmi2Initial


    def output(kind, name, **kwargs):
        \"\"\"An output, exact at initialisation unless told otherwise.\"\"\"
        kwargs.setdefault("initial", Fmi2Initial.exact)
        return kind(name, causality=Fmi2Causality.output, **kwargs)


    def tunable(kind, name):
        \"\"\"A tunable parameter.\"\"\"
        return kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)


    def reported(name, **kwargs):
        \"\"\"A String output the probe computes when asked: what it reports about itself.\"\"\"
        discrete = Fmi2Variability.discrete
        return output(String, name, variability=discrete, initial=Fmi2Initial.calculated, **kwargs)


    def three_in_three_out(slave):
        \"\"\"Real inputs u0..u2 and outputs y0..y2 over slave.values (6 floats: u, then y), and
        the String output `seen`.\"\"\"
        for i in range(3):
            slave.register_variable(
                Real(f"u{i}", causality=Fmi2Causality.input, getter=lambda i=i: slave.values[i])
            )
        for i in range(3):
            slave.register_variable(
                output(
                    Real,
                    f"y{i}",
                    initial=Fmi2Initial.calculated,
                    getter=lambda i=i: slave.values[3 + i],
                )
            )
        slave.register_variable(reported("seen"))
    """
)

FULL_SOURCE = textwrap.dedent(
    '''
    """Every variable type, derivatives, and misbehaviour on request."""

    from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String

    # gwprobes.DECLARE


    class GwFull(Fmi2Slave):
        """y = 2 u; mode 1: do_step returns False; 2: do_step raises; 3: with a long message."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = 1.0
            self.y = 0.0
            self.k = 0
            self.mode = 0
            self.flag = False
            self.label = "start"
            self.rates = []
            self.register_variable(Real("u", causality=Fmi2Causality.input))
            self.register_variable(output(Real, "y"))
            for name in ("k", "mode"):
                self.register_variable(tunable(Integer, name))
            self.register_variable(
                Boolean(
                    "flag", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete
                )
            )
            self.register_variable(tunable(String, "label"))

        def do_step(self, current_time, step_size):
            if self.mode == 2:
                raise RuntimeError("full probe: boom")
            if self.mode == 3:
                raise ValueError("long " + "x" * 6000 + " end")
            self.y = 2.0 * self.u
            return self.mode != 1

        def set_real_input_derivatives(self, vrs, orders, values):
            self.rates.append((list(vrs), list(orders), list(values)))

        def get_real_output_derivatives(self, vrs, orders):
            return [0.0 for _ in vrs]
    '''
)

FAST_SOURCE = textwrap.dedent(
    '''
    """The fast paths: get_real_into / set_real_from on memoryviews of the host's arrays."""

    import numpy as np
    from pythonfmu import Fmi2Slave

    # gwprobes.DECLARE


    class GwFast(Fmi2Slave):
        """Three inputs and three outputs y_i = 10 u_i; `seen` reports the views' properties."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.values = np.zeros(6)
            self.seen = ""
            three_in_three_out(self)
            self.kept = None

        def _describe(self, name, view):
            return f"{name}:{type(view).__name__}:{view.format}:{view.readonly}:{len(view)}"

        def set_real_from(self, vrs, values):
            self.seen = self._describe("vrs", vrs) + " " + self._describe("values", values)
            refs = np.frombuffer(vrs, dtype=np.uint32)
            self.values[refs] = np.frombuffer(values, dtype=np.float64)
            self.kept = values  # a model must not keep it; the bridge releases it anyway

        def get_real_into(self, vrs, out):
            self.seen = self._describe("vrs", vrs) + " " + self._describe("out", out)
            target = np.frombuffer(out, dtype=np.float64)
            refs = np.frombuffer(vrs, dtype=np.uint32)
            target[:] = self.values[refs]

        def do_step(self, current_time, step_size):
            self.values[3:] = 10.0 * self.values[:3]
            try:
                self.kept[0]
                self.seen = "kept view still readable"
            except (ValueError, TypeError):
                self.seen = "kept view released"
            return True
    '''
)

IO_SOURCE = textwrap.dedent(
    '''
    """The io path: io_buffers() and get_real_io / set_real_io / set_real_input_derivatives_io,
    with the memoryview paths for longer calls; `seen` says which path each call took."""

    import numpy as np
    from pythonfmu import Fmi2Slave

    # gwprobes.DECLARE

    def _readonly(a):
        a.flags.writeable = False
        return a


    #: io_buffers() by instance name: what the bridge must take, or refuse (then the views)
    BUFFERS = {
        "good": lambda: (np.zeros(3, dtype=np.uint32), np.zeros(3)),
        "float32": lambda: (np.zeros(3, dtype=np.uint32), np.zeros(3, dtype=np.float32)),
        "int64": lambda: (np.zeros(3, dtype=np.int64), np.zeros(3)),
        "lengths": lambda: (np.zeros(3, dtype=np.uint32), np.zeros(2)),
        "strided": lambda: (np.zeros(6, dtype=np.uint32)[::2], np.zeros(3)),
        "readonly": lambda: (np.zeros(3, dtype=np.uint32), _readonly(np.zeros(3))),
        "list": lambda: [np.zeros(3, dtype=np.uint32), np.zeros(3)],
        "raises": None,
    }


    class GwIo(Fmi2Slave):
        """Three inputs u_i and outputs y_i = 10 u_i; io buffers of 3 (of the kind the
        instance is named after)."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.values = np.zeros(6)
            self.rates = np.zeros(6)
            self.seen = ""
            three_in_three_out(self)
            make = BUFFERS.get(self.instance_name, BUFFERS["good"])
            self._make = make

        def io_buffers(self):
            if self._make is None:
                raise RuntimeError("no buffers")
            made = self._make()
            self.refs, self.vals = made
            return made

        def get_real_io(self, n):
            self.seen = f"io get {n}"
            self.vals[:n] = self.values[self.refs[:n]]

        def set_real_io(self, n):
            self.seen = f"io set {n}"
            self.values[self.refs[:n]] = self.vals[:n]

        def set_real_input_derivatives_io(self, n):
            self.seen = f"io rates {n}"
            self.rates[self.refs[:n]] = self.vals[:n]

        def get_real_into(self, vrs, out):
            self.seen = f"views get {len(vrs)}"
            np.frombuffer(out, dtype=np.float64)[:] = self.values[np.frombuffer(vrs, np.uint32)]

        def set_real_from(self, vrs, values):
            self.seen = f"views set {len(vrs)}"
            self.values[np.frombuffer(vrs, np.uint32)] = np.frombuffer(values, np.float64)

        def set_real_input_derivatives(self, vrs, orders, values):
            self.seen = f"lists rates {len(vrs)}"
            self.rates[vrs] = values

        def do_step(self, current_time, step_size):
            self.values[3:] = 10.0 * self.values[:3] + self.rates[:3]
            return True
    '''
)

INFO_SOURCE = textwrap.dedent(
    '''
    """Reports the interpreter it runs in."""

    import json
    import sys

    try:  # as the project's FMUs do: in a C host, the build's site-packages
        import fmus.common.environment  # noqa: F401
    except ImportError:
        pass

    from pythonfmu import Fmi2Slave, Real

    # gwprobes.DECLARE


    def _libpythons():
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = {line.split()[-1] for line in maps if "/" in line}
            names = {p: p.rsplit("/", 1)[-1] for p in paths}
            return sorted(p for p, n in names.items() if n.startswith("libpython") and ".so" in n)


    class GwInfo(Fmi2Slave):
        """`pyinfo`: JSON with the version, prefix, isolation, sys.path and mapped libpythons."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.t = 0.0
            self.register_variable(output(Real, "t"))
            self.register_variable(reported("pyinfo", getter=self._info))

        def _info(self):
            try:
                import numpy

                numpy_file = numpy.__file__
            except ImportError:
                numpy_file = None
            return json.dumps(
                {
                    "version": sys.version.split()[0],
                    "prefix": sys.prefix,
                    "isolated": sys.flags.isolated,
                    "no_user_site": sys.flags.no_user_site,
                    "ignore_environment": sys.flags.ignore_environment,
                    "path": sys.path,
                    "libpython": _libpythons(),
                    "numpy": numpy_file,
                }
            )

        def do_step(self, current_time, step_size):
            self.t = current_time + step_size
            return True
    '''
)

PROBES = {
    "GwFull": ("gw_full_probe", FULL_SOURCE),
    "GwFast": ("gw_fast_probe", FAST_SOURCE),
    "GwInfo": ("gw_info_probe", INFO_SOURCE),
    "GwIo": ("gw_io_probe", IO_SOURCE),
}


def build_pythonfmu(source: str, module: str, src: Path, dest: Path, **options) -> Path:
    """Write `source` as src/MODULE.py, DECLARE in place of its line DECLARE_HERE if it has one,
    and build it with pythonfmu into the FMU `dest`."""
    from pythonfmu.builder import FmuBuilder

    src.mkdir(parents=True, exist_ok=True)
    script = src / f"{module}.py"
    script.write_text(source.replace(DECLARE_HERE, DECLARE, 1))
    try:
        fmu = FmuBuilder.build_FMU(script, dest=dest, **options)
    finally:
        # pythonfmu's builder imports the script in this process: leave no trace of it.
        while str(src) in sys.path:
            sys.path.remove(str(src))
        sys.modules.pop(module, None)
    return Path(fmu)


def build_probe(identifier: str, work: Path) -> Path:
    """Build the probe `identifier` with pythonfmu, then install the runtime; return the FMU.

    GwInfo also carries the project's `fmus` package and this environment's site directories
    (resources/dps_environment.json), as the project's FMUs do.
    """
    import fmus
    from fmus.common.environment import ENVIRONMENT_FILE
    from orchestrator.fmu.gateway import install_gateway

    module, source = PROBES[identifier]
    project_files = []
    if identifier == "GwInfo":
        package = work / "fmus"
        shutil.copytree(
            Path(fmus.__file__).parent, package, ignore=shutil.ignore_patterns("__pycache__")
        )
        environment = work / ENVIRONMENT_FILE
        environment.write_text(json.dumps({"site": site.getsitepackages()}))
        project_files = [package, environment]
    fmu = build_pythonfmu(
        source,
        module,
        work / "src",
        work / f"{identifier}.fmu",
        project_files=project_files,
        canGetAndSetFMUstate=True,
        canSerializeFMUstate=True,
        canInterpolateInputs=True,
    )
    install_gateway(fmu)
    return fmu
