"""FMI glue shared by the FMUs: a pythonfmu slave whose entry points never raise.

pythonfmu turns any Python exception into fmi2Fatal. Here every entry point catches its
failures, logs them with status fmi2Error and returns normally; the project's C gateway (the
FMU's real binary, see `gateway/`) returns the worst status logged during a call, so the host
sees fmi2Error with a readable message, and the instance stays usable for fmi2Reset/FreeInstance.
"""

from __future__ import annotations

import io
import json
import traceback
from abc import abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Integer, Real, String

from fmus.common.errors import ConfigError, InputError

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

#: The internal variable at value reference 0 that switches fmi2SetReal to input derivatives.
INPUT_MODE = "dps_input_mode"


class FmuStateError(ValueError):
    """A serialized FMU state cannot be read back."""


class GuardedSlave(Fmi2Slave):
    """A pythonfmu slave that reports failures as logged fmi2Error instead of raising."""

    def __init__(
        self,
        instance_name: str,
        resources: str | None = None,
        visible: bool = False,
        logger: object = None,
    ) -> None:
        super().__init__(instance_name=instance_name, resources=resources, visible=visible)
        self.start_time = 0.0
        self.error: str | None = None
        self.initialized = False
        self._dependencies: dict[str, list[str]] = {}
        self._units: dict[str, str] = {}
        self._rate_arrays: list[np.ndarray] = []
        # Value reference 0, by registering it first: the C gateway sets it to 1 around
        # fmi2SetReal to carry fmi2SetRealInputDerivatives (first time derivatives of inputs).
        self.input_mode = 0
        self.register_variable(
            Integer(
                INPUT_MODE,
                causality=Fmi2Causality.local,
                variability=Fmi2Variability.discrete,
                initial=Fmi2Initial.exact,
                description="internal: 1 while the gateway sets input derivatives",
                getter=lambda: self.input_mode,
                setter=self._set_input_mode,
            )
        )

    # -- build-time information ---------------------------------------------------------------
    def build_info(self) -> dict[str, int]:
        """The sizes written by the build into resources/dps_build.json."""
        path = Path(self.resources or ".") / BUILD_FILE
        with path.open(encoding="utf-8") as fh:
            return json.load(fh)

    # -- variable registration ----------------------------------------------------------------
    def parameter(
        self, name: str, value: float | int | str, description: str, unit: str = ""
    ) -> None:
        """Register a fixed parameter held in self.params[name]."""
        self._units[name] = unit
        kind = String if isinstance(value, str) else Integer if isinstance(value, int) else Real
        self.params[name] = value
        self.register_variable(
            kind(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                initial=Fmi2Initial.exact,
                description=description,
                getter=lambda: self.params[name],
                setter=lambda v: self._set_param(name, v),
            )
        )

    def _set_param(self, name: str, value: Any) -> None:
        if self.initialized:
            raise ConfigError(name, "is a fixed parameter and cannot change after initialisation")
        self.params[name] = value
        self.on_parameter_change()

    def array_input(
        self,
        name: str,
        values: np.ndarray,
        description: str,
        on_set: Callable[[], None],
        rates: np.ndarray | None = None,
        unit: str = "",
    ) -> None:
        """Register values[i] as the continuous Real input `name[i+1]`.

        With `rates`, fmi2SetRealInputDerivatives sets rates[i] = d/dt name[i+1] for the next
        step (reset to 0 after it); without, it is refused.
        """
        if rates is not None:
            self._rate_arrays.append(rates)
        for i in range(values.size):
            self._units[f"{name}[{i + 1}]"] = unit
            self.register_variable(
                Real(
                    f"{name}[{i + 1}]",
                    causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    description=f"{description} (agent {i + 1})",
                    getter=lambda i=i: values[i],
                    setter=lambda v, i=i: self._set_input(name, values, rates, i, v, on_set),
                )
            )

    def _set_input_mode(self, value: int) -> None:
        self.input_mode = int(value)

    def _set_input(
        self,
        name: str,
        values: np.ndarray,
        rates: np.ndarray | None,
        i: int,
        v: float,
        on_set: Callable[[], None],
    ) -> None:
        if self.input_mode == 1:
            if rates is None:
                raise InputError(
                    f"{name}[{i + 1}]", "cannot be interpolated: no input derivative is accepted"
                )
            rates[i] = v
        else:
            values[i] = v
        on_set()

    def output(
        self,
        name: str,
        getter: Callable[[], float],
        description: str,
        depends_on: list[str],
        unit: str = "",
    ) -> None:
        """Register a continuous Real output that depends directly on the inputs `depends_on`."""
        self._units[name] = unit
        self.register_variable(
            Real(
                name,
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.calculated,
                description=description,
                getter=getter,
            )
        )
        self._dependencies[name] = depends_on

    # -- model description --------------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's description, with the outputs' direct dependencies and InitialUnknowns."""
        root = super().to_xml(model_options or {})
        self._add_units(root)
        # xs:double spells infinity INF; pythonfmu writes Python's "inf".
        for real in root.iter("Real"):
            start = real.get("start")
            if start in ("inf", "-inf"):
                real.set("start", start.upper())
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        initial = Element("InitialUnknowns")
        for v in self.vars.values():
            if v.causality != Fmi2Causality.output:
                continue
            deps = " ".join(str(index[d]) for d in self._dependencies.get(v.name, []))
            attrib = {"index": str(index[v.name]), "dependencies": deps}
            if deps:
                attrib["dependenciesKind"] = " ".join("dependent" for _ in deps.split())
            SubElement(outputs, "Unknown", attrib)
            SubElement(initial, "Unknown", {"index": str(index[v.name])})
        if len(initial):
            structure.append(initial)
        return root

    def _add_units(self, root: Element) -> None:
        """UnitDefinitions (SI base-unit exponents) and the unit of each Real that has one."""
        used = set()
        for sv in root.find("ModelVariables"):
            unit = self._units.get(sv.get("name"), "")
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
        root.insert(list(root).index(root.find("CoSimulation")) + 1, defs)

    # -- guarded FMI entry points ---------------------------------------------------------------
    def fail(self, message: str) -> None:
        """Log `message` at fmi2Error and keep the instance in the error state."""
        self.error = message
        self.log(message, Fmi2Status.error)

    def warn(self, message: str) -> None:
        """Log `message` at fmi2Warning."""
        self.log(message, Fmi2Status.warning)

    def _guard(self, where: str, fn: Callable[[], Any], default: Any = None) -> Any:
        try:
            return fn()
        except (ConfigError, InputError, FmuStateError) as exc:
            self.fail(f"{self.instance_name}: {where}: {exc}")
        except Exception as exc:  # a bug must reach the user, not kill the host
            tb = traceback.format_exc(limit=6)
            self.fail(f"{self.instance_name}: {where}: internal {type(exc).__name__}: {exc}\n{tb}")
        return default

    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        self.start_time = float(start_time)

    def exit_initialization_mode(self) -> None:
        self._guard("fmi2ExitInitializationMode", self._exit_init)

    def _exit_init(self) -> None:
        self.model_initialize()
        self.initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.error is not None:
            self.fail(
                f"{self.instance_name}: fmi2DoStep refused: the instance failed earlier "
                f"({self.error.splitlines()[0]}); reset or free it"
            )
            return False
        if not self.initialized:
            self.fail(f"{self.instance_name}: fmi2DoStep before fmi2ExitInitializationMode")
            return False
        ok = self._guard("fmi2DoStep", lambda: self.model_step(current_time, step_size), False)
        for rates in self._rate_arrays:  # FMI: input derivatives hold for one step
            rates[:] = 0.0
        return bool(ok)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._guard("fmi2SetReal", lambda: Fmi2Slave.set_real(self, vrs, values))

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._guard("fmi2SetInteger", lambda: Fmi2Slave.set_integer(self, vrs, values))

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._guard("fmi2SetString", lambda: Fmi2Slave.set_string(self, vrs, values))

    def set_real_input_derivatives(
        self, vrs: list[int], orders: list[int], values: list[float]
    ) -> None:
        """fmi2SetRealInputDerivatives (called by the C bridge): set the inputs' first time
        derivatives for the next step, through each input's own setter in input mode 1."""

        def apply() -> None:
            for vr, order in zip(vrs, orders, strict=True):
                var = self.vars.get(vr)
                if var is None:
                    raise InputError(f"value reference {vr}", "is not a variable of this FMU")
                if order != 1:
                    raise InputError(
                        var.name, f"only first derivatives (order 1) are supported, got {order}"
                    )
                if var.causality != Fmi2Causality.input:
                    raise InputError(var.name, "is not an input: it has no input derivative")
            self.input_mode = 1
            try:
                Fmi2Slave.set_real(self, list(vrs), list(values))
            finally:
                self.input_mode = 0

        self._guard("fmi2SetRealInputDerivatives", apply)

    def get_real(self, vrs: list[int]) -> list[float]:
        nan = [float("nan")] * len(vrs)
        return self._guard("fmi2GetReal", lambda: Fmi2Slave.get_real(self, vrs), nan)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._guard(
            "fmi2GetInteger", lambda: Fmi2Slave.get_integer(self, vrs), [0] * len(vrs)
        )

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._guard(
            "fmi2GetString", lambda: Fmi2Slave.get_string(self, vrs), [""] * len(vrs)
        )

    def _get_fmu_state(self) -> dict[str, Any]:
        return self._guard("fmi2GetFMUstate", self.model_get_state, {})

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if "error" in state:
            self.fail(f"{self.instance_name}: fmi2SetFMUstate: {state['error']}")
            return
        self._guard("fmi2SetFMUstate", lambda: self.model_set_state(state))

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        # A static method cannot log; the error travels in the state to fmi2SetFMUstate.
        try:
            return state_from_bytes(state)
        except FmuStateError as exc:
            return {"error": str(exc)}

    # -- FMU state: parameters, the registered arrays and the core's snapshot ---------------------
    params: dict[str, Any]
    core: Any
    #: Names of the numpy array attributes (inputs) that belong to the FMU state.
    state_arrays: tuple[str, ...] = ()

    def model_get_state(self) -> dict[str, Any]:
        """The whole state as JSON-able scalars plus numpy arrays."""
        snap = self.core.snapshot() if self.core is not None else {}
        return {
            "meta": {
                "params": dict(self.params),
                "start_time": self.start_time,
                "initialized": self.initialized,
                "has_core": self.core is not None,
                **self.extra_state(),
            },
            "arrays": {
                **{name: getattr(self, name).copy() for name in self.state_arrays},
                **{f"core_{k}": v for k, v in snap.items()},
            },
        }

    def model_set_state(self, state: dict[str, Any]) -> None:
        """Return to a state made by model_get_state, rebuilding the core from its parameters."""
        meta, arrays = state["meta"], state["arrays"]
        self.params.update(meta["params"])
        self.start_time = float(meta["start_time"])
        self.initialized = bool(meta["initialized"])
        for name in self.state_arrays:
            getattr(self, name)[:] = arrays[name]
        self.core = None
        if meta["has_core"]:
            self.core = self.make_core()
            prefix = "core_"
            self.core.restore(
                {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
            )
        self.after_restore(meta)

    def extra_state(self) -> dict[str, Any]:
        """Model-specific JSON-able flags to keep in the state."""
        return {}

    def after_restore(self, meta: dict[str, Any]) -> None:
        """Model-specific work after a state was restored."""

    # -- what each model provides -----------------------------------------------------------------
    def on_parameter_change(self) -> None:
        """Called after any parameter is set (before initialisation)."""

    @abstractmethod
    def make_core(self) -> Any:
        """Validate the parameters and build a fresh numerics core."""

    @abstractmethod
    def model_initialize(self) -> None:
        """Build the core at fmi2ExitInitializationMode."""

    @abstractmethod
    def model_step(self, t: float, h: float) -> bool:
        """Advance the core from t to t + h once."""


def state_to_bytes(state: dict[str, Any]) -> bytes:
    """Serialize {"meta": JSON-able, "arrays": {name: ndarray}} losslessly (npz, no pickle)."""
    buf = io.BytesIO()
    arrays = {f"a_{k}": np.asarray(v) for k, v in state.get("arrays", {}).items()}
    meta = np.frombuffer(json.dumps(state.get("meta", {})).encode("utf-8"), dtype=np.uint8)
    np.savez(buf, __meta__=meta, **arrays)
    return buf.getvalue()


def state_from_bytes(data: bytes) -> dict[str, Any]:
    """Inverse of state_to_bytes; raises FmuStateError on anything it cannot read."""
    try:
        with np.load(io.BytesIO(bytes(data)), allow_pickle=False) as npz:
            meta = json.loads(npz["__meta__"].tobytes().decode("utf-8"))
            arrays = {k[2:]: npz[k] for k in npz.files if k.startswith("a_")}
    except (ValueError, OSError, KeyError, UnicodeDecodeError) as exc:
        raise FmuStateError(f"the serialized FMU state is unreadable: {exc}") from exc
    return {"meta": meta, "arrays": arrays}
