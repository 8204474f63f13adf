"""The FMI glue shared by the FMUs: one pythonfmu slave class driven by a model's variable table.

A model script only names its model (fmus/<model>/dps_<model>_fmu.py). `TableSlave` registers
one pythonfmu variable per element of the model's table, in value-reference order, answers
every get and set on whole blocks through the model (fmus/common/model.py), and writes the
table's units and direct dependencies into the modelDescription. It has no numerics.

Every entry point catches its failures, logs them with status fmi2Error and returns normally;
the FMU's runtime (`gateway/`: a C gateway and a Python bridge, which replace pythonfmu's
binary) returns the worst status logged during a call, so the host sees fmi2Error with a
readable message naming the variable and its bound, and the instance stays usable for
fmi2Reset or fmi2SetFMUstate. The runtime's fast paths (`get_real_into`, `set_real_from`)
read and write the host's arrays in place.
"""

from __future__ import annotations

import json
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from fmus.common.environment import add_build_environment
from fmus.common.errors import ConfigError, InputError
from fmus.common.state import FmuStateError, state_from_bytes, state_to_bytes

if TYPE_CHECKING:
    from collections.abc import Callable

    from fmus.common.model import Layout, Model

#: Written into every FMU's resources by the build: the sizes fixed at build time.
BUILD_FILE = "dps_build.json"

#: The units used by the FMUs, as exponents of the SI base units (FMI 2.0 BaseUnit).
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "1/s": {"s": -1},
    "m/s": {"m": 1, "s": -1},
    "m2/s": {"m": 2, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
}

#: The key of the FMU state's metadata that holds the instance's failure, if any.
_FAILED = "slave_error"

_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {c.name: c for c in Fmi2Causality}
_VARIABILITY = {v.name: v for v in Fmi2Variability}


def build_sizes(resources: str | None) -> dict[str, int]:
    """The sizes the build wrote into resources/dps_build.json ({"n": …, "K": …})."""
    path = Path(resources or ".") / BUILD_FILE
    with path.open(encoding="utf-8") as fh:
        info = json.load(fh)
    return {"n": int(info["n"]), "K": int(info["K"])}


def _by_block(*_: object) -> None:
    """pythonfmu's per-variable getter and setter, never called: TableSlave reads and writes
    whole blocks. Given explicitly, so pythonfmu adds no closures over the slave (a reference
    cycle that kept every freed instance alive until the next full garbage collection)."""
    raise AssertionError("TableSlave reads and writes whole blocks of value references")


def register_table(slave: Fmi2Slave, layout: Layout) -> None:
    """Register every element of the layout with pythonfmu, in value-reference order."""
    for e in layout.elements:
        var = e.var
        if var.causality == "output":
            initial = Fmi2Initial.calculated
        else:
            initial = Fmi2Initial.exact if var.causality in ("parameter", "local") else None
        slave.register_variable(
            _KINDS[var.type](
                e.name,
                causality=_CAUSALITY[var.causality],
                variability=_VARIABILITY[var.variability],
                initial=initial,
                description=var.element_description(e.index),
                getter=_by_block,
                setter=_by_block,
            )
        )
        # pythonfmu numbers variables in registration order: it must be the table's.
        assert slave.vars[e.vr].name == e.name


class TableSlave(Fmi2Slave):
    """A pythonfmu slave for the model class `model_class`; failures are logged, never raised."""

    model_class: ClassVar[type[Model]]
    author = "dps-cosim"

    def __init__(
        self,
        instance_name: str,
        resources: str | None = None,
        visible: bool = False,
        logger: object = None,
    ) -> None:
        super().__init__(instance_name=instance_name, resources=resources, visible=visible)
        if resources is not None:
            # The interpreter may be another FMU's (the first to start one serves them all):
            # this FMU's recorded environment goes on sys.path too (a no-op when it is there).
            add_build_environment(Path(resources))
        self.description = self.model_class.summary
        self.error: str | None = None
        self.model = self.model_class(build_sizes(resources), Path(resources or "."))
        # pythonfmu's own variable objects only describe the FMU (`to_xml`, at build time);
        # every FMI call at run time goes through the model's table, so they are made there.
        # The buffers the runtime copies the host's arrays into and out of (`io_buffers`).
        size = len(self.model.layout.elements)
        self._io_refs = np.zeros(size, dtype=np.uint32)
        self._io_values = np.zeros(size)
        self._io_views: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # -- model description --------------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's description, with the units, the outputs' direct dependencies and
        InitialUnknowns."""
        layout = self.model.layout
        if not self.vars:
            register_table(self, layout)
        root = super().to_xml(model_options or {})
        self._add_units(root)
        # xs:double spells infinity INF; pythonfmu writes Python's "inf".
        for real in root.iter("Real"):
            start = real.get("start")
            if start in ("inf", "-inf"):
                real.set("start", start.upper())
        structure = root.find("ModelStructure")
        assert structure is not None  # pythonfmu always writes one
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        initial = Element("InitialUnknowns")
        for e in layout.elements:
            if e.var.causality != "output":
                continue
            deps = " ".join(str(layout.by_name[d].vr + 1) for d in layout.dependencies(e))
            attrib = {"index": str(e.vr + 1), "dependencies": deps}
            if deps:
                attrib["dependenciesKind"] = " ".join("dependent" for _ in deps.split())
            SubElement(outputs, "Unknown", attrib)
            # Initial unknowns list their true dependencies: with none listed, a tool must
            # assume each depends on every input and finds algebraic loops across the FMUs.
            known = layout.initial_dependencies(e)
            SubElement(
                initial,
                "Unknown",
                {
                    "index": str(e.vr + 1),
                    "dependencies": " ".join(str(layout.by_name[d].vr + 1) for d in known),
                    # "dependent": a general dependency (the only kind that is always right).
                    "dependenciesKind": " ".join("dependent" for _ in known),
                },
            )
        if len(initial):
            structure.append(initial)
        return root

    def _add_units(self, root: Element) -> None:
        """UnitDefinitions (SI base-unit exponents) and the unit of each Real that has one."""
        used = set()
        for sv in root.iter("ScalarVariable"):
            unit = self.model.layout.by_name[sv.get("name", "")].var.unit
            real = sv.find("Real")
            if unit and real is not None:
                real.set("unit", unit)
                used.add(unit)
        if not used:
            return
        defs = Element("UnitDefinitions")
        for unit in sorted(used):
            SubElement(
                SubElement(defs, "Unit", {"name": unit}),
                "BaseUnit",
                {k: str(v) for k, v in UNITS[unit].items()},
            )
        # The schema's order: UnitDefinitions come right after the CoSimulation element.
        cosim = root.find("CoSimulation")
        assert cosim is not None
        root.insert(list(root).index(cosim) + 1, defs)

    # -- guarded FMI entry points ---------------------------------------------------------------
    def fail(self, message: str) -> None:
        """Log `message` at fmi2Error and keep the instance in the error state."""
        self.error = message
        self.log(message, Fmi2Status.error)

    def _flush_warnings(self) -> None:
        for msg in self.model.warnings:
            self.log(f"{self.instance_name}: {msg}", Fmi2Status.warning)
        self.model.warnings.clear()

    def _report(self, where: str, exc: Exception) -> None:
        """Log a failure of `where` at fmi2Error: the model's own words for refused input, the
        innermost frames for a bug (which must reach the user, not kill the host)."""
        if isinstance(exc, ConfigError | InputError | FmuStateError):
            self.fail(f"{self.instance_name}: {where}: {exc}")
        else:
            tb = "".join(traceback.format_exception(exc, limit=6))
            self.fail(f"{self.instance_name}: {where}: internal {type(exc).__name__}: {exc}\n{tb}")

    def _guard(self, where: str, fn: Callable[[], Any], default: Any = None) -> Any:
        try:
            return fn()
        except Exception as exc:
            self._report(where, exc)
        finally:
            self._flush_warnings()
        return default

    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        self._guard("fmi2SetupExperiment", lambda: self.model.setup(start_time))

    def exit_initialization_mode(self) -> None:
        self._guard("fmi2ExitInitializationMode", self.model.initialize)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.error is not None:
            self.fail(
                f"{self.instance_name}: fmi2DoStep refused: the instance failed earlier "
                f"({self.error.splitlines()[0]}); reset or free it"
            )
            return False
        if not self.model.initialized:
            self.fail(f"{self.instance_name}: fmi2DoStep before fmi2ExitInitializationMode")
            return False

        # The guard written out (no closure per step); warnings are drained when there are some.
        try:
            self.model.step(current_time, step_size)
        except Exception as exc:
            self._report("fmi2DoStep", exc)
            ok = False
        else:
            ok = True
        if self.model.warnings:
            self._flush_warnings()
        return ok

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._guard("fmi2SetReal", lambda: self.model.set_real(vrs, values))

    # -- the runtime's array calls through the model's own buffers ------------------------------
    def io_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """The value references (uint32) and values (float64), one slot per variable, that the
        runtime copies a host's arrays into and out of for the calls `get_real_io`,
        `set_real_io` and `set_real_input_derivatives_io`: no view of the host's memory is
        made per call. The runtime holds them while this object lives: never replaced. A call
        with more value references than they hold takes the memoryview path."""
        return self._io_refs, self._io_values

    def _io(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        views = self._io_views.get(n)
        if views is None:
            views = self._io_views[n] = (self._io_refs[:n], self._io_values[:n])
        return views

    def get_real_io(self, n: int) -> None:
        """fmi2GetReal of the n value references in the buffers, into the values; NaN on
        failure."""
        refs, values = self._io_views.get(n) or self._io(n)
        try:
            self.model.get_real_into(refs, values)
        except Exception as exc:
            self._report("fmi2GetReal", exc)
            values[:] = np.nan
        if self.model.warnings:
            self._flush_warnings()

    def set_real_io(self, n: int) -> None:
        """fmi2SetReal of the n value references and values in the buffers."""
        refs, values = self._io_views.get(n) or self._io(n)
        try:
            self.model.set_real(refs, values)
        except Exception as exc:
            self._report("fmi2SetReal", exc)
        if self.model.warnings:
            self._flush_warnings()

    def set_real_input_derivatives_io(self, n: int) -> None:
        """fmi2SetRealInputDerivatives (first order) of the n value references and values in
        the buffers."""
        refs, values = self._io_views.get(n) or self._io(n)
        try:
            self.model.set_real_input_derivatives(refs, values)
        except Exception as exc:
            self._report("fmi2SetRealInputDerivatives", exc)
        if self.model.warnings:
            self._flush_warnings()

    def set_real_from(self, vrs: memoryview, values: memoryview) -> None:
        """fmi2SetReal from the host's arrays (the runtime's fast path: no lists built)."""
        try:
            self.model.set_real(vrs, np.asarray(values))
        except Exception as exc:
            self._report("fmi2SetReal", exc)
        if self.model.warnings:
            self._flush_warnings()

    def get_real_into(self, vrs: memoryview, out: memoryview) -> None:
        """fmi2GetReal into the host's array (the runtime's fast path); NaN on failure."""
        target = np.asarray(out)
        try:
            self.model.get_real_into(vrs, target)
        except Exception as exc:
            self._report("fmi2GetReal", exc)
            target[:] = np.nan
        if self.model.warnings:
            self._flush_warnings()

    def set_real_input_derivatives_from(self, vrs: memoryview, values: memoryview) -> None:
        """fmi2SetRealInputDerivatives of first derivatives from the host's arrays (the
        runtime's fast path: no lists built)."""
        try:
            self.model.set_real_input_derivatives(vrs, np.asarray(values))
        except Exception as exc:
            self._report("fmi2SetRealInputDerivatives", exc)
        if self.model.warnings:
            self._flush_warnings()

    def set_real_input_derivatives(
        self, vrs: list[int], orders: list[int], values: list[float]
    ) -> None:
        """fmi2SetRealInputDerivatives (first derivatives only)."""

        def run() -> None:
            bad = [o for o in orders if o != 1]
            if bad:
                raise InputError("order", f"= {bad[0]}: only first derivatives are accepted")
            self.model.set_real_input_derivatives(vrs, values)

        self._guard("fmi2SetRealInputDerivatives", run)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._guard("fmi2SetInteger", lambda: self.model.set_integer(vrs, values))

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._guard("fmi2SetBoolean", lambda: self.model.set_boolean(vrs, values))

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._guard("fmi2SetString", lambda: self.model.set_string(vrs, values))

    def get_real(self, vrs: list[int]) -> list[float]:
        nan = [float("nan")] * len(vrs)
        return self._guard("fmi2GetReal", lambda: self.model.get_real(vrs).tolist(), nan)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._guard(
            "fmi2GetInteger", lambda: self.model.get_integer(vrs).tolist(), [0] * len(vrs)
        )

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._guard(
            "fmi2GetBoolean", lambda: self.model.get_boolean(vrs).tolist(), [False] * len(vrs)
        )

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._guard("fmi2GetString", lambda: self.model.get_string(vrs), [""] * len(vrs))

    def _get_fmu_state(self) -> dict[str, Any]:
        def run() -> dict[str, Any]:
            state = self.model.get_state()
            # The instance's own failure is part of its state: a rollback to a state taken
            # before it (FMI's way on after fmi2Error) clears it, one taken after keeps it.
            state["meta"][_FAILED] = self.error
            return state

        return self._guard("fmi2GetFMUstate", run, {})

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if "error" in state:
            self.fail(f"{self.instance_name}: fmi2SetFMUstate: {state['error']}")
            return

        def run() -> None:
            self.model.set_state(state)
            failed = state["meta"].get(_FAILED)
            self.error = failed if isinstance(failed, str) else None

        self._guard("fmi2SetFMUstate", run)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return state_to_bytes(state)

    def _fmu_state_from_bytes(self, state: bytes) -> dict[str, Any]:
        """fmi2DeSerializeFMUstate: bytes that cannot be read are refused here, with fmi2Error;
        the error also travels in the state, for a host that sets it all the same."""
        try:
            return state_from_bytes(state)
        except FmuStateError as exc:
            self.fail(f"{self.instance_name}: fmi2DeSerializeFMUstate: {exc}")
            return {"error": str(exc)}
