"""The context of one trial: its random source, its verdict, and the moves every kind uses.

A trial is (FMU, kind, ordinal, seed); everything it does is drawn from a random.Random of
those, so the same four values replay the same calls. The kinds themselves are in `kinds.py`.
"""

from __future__ import annotations

import math
import random
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from fuzz.host import Call, Fmu, Instance, Pool
from fuzz.verdict import Verdict, names_in

if TYPE_CHECKING:
    from collections.abc import Iterable
    from ctypes import c_void_p

#: Step-related names a refused step may give.
STEP_NAMES = ("communicationStepSize", "currentCommunicationPoint")
#: Nominal communication step sizes [s].
NOMINAL_STEPS = (0.01, 0.01, 0.01, 0.02, 0.005, 0.0125)


@dataclass
class Step:
    """One step of a plan: inputs (vr → value), input derivatives (vr → value) and h."""

    inputs: dict[int, float]
    rates: dict[int, float]
    h: float


class Trial:
    """One trial of one kind on one FMU."""

    def __init__(self, fmu: Fmu, kind: str, ordinal: int, seed: int, peers: dict[str, Fmu]) -> None:
        self.fmu = fmu
        self.kind = kind
        self.ordinal = ordinal
        self.seed = seed
        self.peers = peers
        self.rng = random.Random(f"{fmu.name}/{kind}/{ordinal}/{seed}")
        self.verdict = Verdict()
        self.pool = Pool()

    # -- instances ---------------------------------------------------------------------------
    def new(self, fmu: Fmu | None = None, name: str | None = None) -> Instance:
        """A new fmpy FMU2Slave (not yet instantiated); logging on or off at random."""
        inst = Instance(
            fmu or self.fmu,
            name or f"{self.kind}{self.ordinal}",
            logging_on=self.rng.random() < 0.5,
        )
        return self.pool.add(inst)

    def started(
        self,
        params: dict[str, Any] | None = None,
        fmu: Fmu | None = None,
        start: float = 0.0,
    ) -> Instance:
        """A new instance initialised with `params` (valid ones: every call must succeed)."""
        inst = self.new(fmu)
        self.ok(inst.instantiate())
        self.init(inst, params, start)
        return inst

    def init(
        self, inst: Instance, params: dict[str, Any] | None = None, start: float = 0.0
    ) -> None:
        self.ok(inst.setup(start))
        self.ok(inst.enter())
        for call in self.set_values(inst, params or {}):
            self.ok(call)
        self.ok(inst.exit())
        inst.time = start
        self.outputs(inst, " after fmi2ExitInitializationMode")

    # -- values ------------------------------------------------------------------------------
    def set_values(self, inst: Instance, values: dict[str, Any]) -> list[Call]:
        """Set variables by name, one typed call per type (as a master does)."""
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            v = inst.fmu.variables[name]
            vrs, vals = by_type.setdefault(v["type"], ([], []))
            vrs.append(v["vr"])
            vals.append(value)
        calls = []
        for kind, (vrs, vals) in by_type.items():
            calls.append(inst.setter(kind)(vrs, vals))
        return calls

    def variant(self, fmu: Fmu | None = None) -> dict[str, Any]:
        """Valid parameters that differ from the defaults in a few places."""
        fmu = fmu or self.fmu
        params: dict[str, Any] = {}
        for name, values in fmu.info["variants"].items():
            if self.rng.random() < 0.4:
                params.update(self._variant_elements(fmu, name, self.rng.choice(values)))
        if params.get("delay_profile") == "sine":
            params.setdefault("tau", 2.0)
            params["tau_amp"] = min(0.3, float(params["tau"]))
            params["tau_omega"] = 1.0
        return params

    @staticmethod
    def _variant_elements(fmu: Fmu, base: str, value: Any) -> dict[str, Any]:
        if base in fmu.variables:
            return {base: value}
        return {n: value for n, v in fmu.variables.items() if v["base"] == base}

    def nominal_inputs(self, fmu: Fmu | None = None) -> dict[int, float]:
        """A random value in each input's nominal range."""
        fmu = fmu or self.fmu
        return {i["vr"]: self.rng.uniform(*i["nominal"]) for i in fmu.inputs}

    def nominal_rates(self, fmu: Fmu | None = None) -> dict[int, float]:
        """Random first derivatives of the inputs that accept one (or none, at random)."""
        fmu = fmu or self.fmu
        if not fmu.info["interpolates"] or self.rng.random() < 0.4:
            return {}
        return {i["vr"]: self.rng.uniform(-1.0, 1.0) for i in fmu.inputs if i["derivative"]}

    def plan(self, steps: int, fmu: Fmu | None = None) -> list[Step]:
        """A random nominal plan of `steps` steps."""
        return [
            Step(self.nominal_inputs(fmu), self.nominal_rates(fmu), self.rng.choice(NOMINAL_STEPS))
            for _ in range(steps)
        ]

    # -- stepping ------------------------------------------------------------------------------
    def outputs(self, inst: Instance, what: str = "") -> list[float] | None:
        """fmi2GetReal of every output; a successful one must return finite values."""
        call = self.verdict.allowed(inst.get_real(inst.fmu.output_vrs), self.all_names(inst.fmu))
        labels = [o["name"] for o in inst.fmu.outputs]
        self.verdict.finite(call, labels, what)
        return call.value if call.ok else None

    def step(self, inst: Instance, step: Step) -> bytes:
        """One nominal step (every call must succeed); the values afterwards, as bytes."""
        if step.inputs:
            self.ok(inst.set_real(list(step.inputs), list(step.inputs.values())))
        if step.rates:
            self.ok(
                inst.set_derivatives(
                    list(step.rates), [1] * len(step.rates), list(step.rates.values())
                )
            )
        t = inst.time
        self.ok(inst.do_step(t, step.h), f" (nominal step t = {t!r}, h = {step.h!r})")
        self.advanced(inst, t, step.h)
        return self.snapshot(inst)

    def advanced(self, inst: Instance, t: float, h: float) -> None:
        """After a successful step from t: time moved on to t + h and the outputs are finite."""
        end = t + h
        inst.time = end
        if not end > t:
            self.verdict.violation(
                f"fmi2DoStep(t = {t!r}, h = {h!r}) succeeded but t + h == t: the step did "
                "not advance time"
            )
        last = self.ok(inst.last_time())
        if last.value != end:
            self.verdict.violation(
                f"after fmi2DoStep(t = {t!r}, h = {h!r}) fmi2LastSuccessfulTime is "
                f"{last.value!r}, not t + h = {end!r}"
            )
        self.outputs(inst, f" after fmi2DoStep(t = {t!r}, h = {h!r})")

    def run(self, inst: Instance, plan: list[Step]) -> list[bytes]:
        return [self.step(inst, s) for s in plan]

    def snapshot(self, inst: Instance) -> bytes:
        """Every Real, Integer and String value and fmi2LastSuccessfulTime, as bytes."""
        fmu = inst.fmu
        reals = self.ok(inst.get_real(fmu.reals)).value
        self.verdict.finite(
            Call(
                "fmi2GetReal",
                0,
                [],
                [reals[k] for k, vr in enumerate(fmu.reals) if vr in set(fmu.output_vrs)],
            ),
            [o["name"] for o in fmu.outputs],
        )
        ints = self.ok(inst.get_integer(fmu.integers)).value if fmu.integers else []
        strings = self.ok(inst.get_string(fmu.strings)).value if fmu.strings else []
        last = self.ok(inst.last_time()).value
        return (
            struct.pack(f"<{len(reals)}d", *reals)
            + struct.pack(f"<{len(ints)}q", *ints)
            + b"\0".join(strings)
            + struct.pack("<d", last)
        )

    def same(self, expected: list[bytes], got: list[bytes], what: str) -> None:
        """Bit-exact comparison of two runs of the same plan."""
        if expected == got:
            return
        k = (
            next(i for i, (a, b) in enumerate(zip(expected, got, strict=False)) if a != b)
            if len(expected) == len(got)
            else -1
        )
        detail = ""
        if k >= 0:
            a, b = expected[k], got[k]
            n = len(self.fmu.reals)
            if len(a) >= 8 * n and len(b) >= 8 * n:
                xa = struct.unpack(f"<{n}d", a[: 8 * n])
                xb = struct.unpack(f"<{n}d", b[: 8 * n])
                diff = [j for j in range(n) if struct.pack("<d", xa[j]) != struct.pack("<d", xb[j])]
                if diff:
                    j = diff[0]
                    name = self.fmu.by_vr[self.fmu.reals[j]]["name"]
                    detail = f": {name} = {xa[j]!r} then {xb[j]!r} ({len(diff)} values differ)"
            if not detail:
                detail = ": an Integer or String value or the last successful time differs"
        self.verdict.mismatch(f"{what} is not bit-exact at step {k + 1}{detail}")

    # -- recovery ------------------------------------------------------------------------------
    def recover(
        self,
        inst: Instance,
        state: c_void_p | None = None,
        state_time: float = 0.0,
        plan: list[Step] | None = None,
        expected: list[bytes] | None = None,
    ) -> None:
        """After an fmi2Error: the instance must be usable again through fmi2SetFMUstate (when a
        state is at hand; the run from it must then repeat `expected` bit for bit) or
        fmi2Reset (then a fresh initialisation and a step must succeed)."""
        if state is not None and self.rng.random() < 0.7:
            self.ok(inst.set_state(state), " (rollback after an error)")
            inst.time = state_time
            if plan is not None and expected is not None:
                self.same(expected, self.run(inst, plan), "the run after a rollback")
            else:
                self.step(inst, self.plan(1)[0])
            return
        self.ok(inst.reset(), " (fmi2Reset after an error)")
        self.init(inst)
        self.step(inst, self.plan(1)[0])

    # -- verdict shorthands ------------------------------------------------------------------------
    def ok(self, call: Call, what: str = "") -> Call:
        return self.verdict.ok(call, what)

    def refused(self, call: Call, names: Iterable[str], what: str = "") -> Call:
        return self.verdict.refused(call, names, what)

    def allowed(self, call: Call, names: Iterable[str], what: str = "") -> Call:
        return self.verdict.allowed(call, names, what)

    @staticmethod
    def all_names(fmu: Fmu) -> list[str]:
        """Any variable of the FMU or derivative of an input (for errors whose culprit a
        trial cannot predict)."""
        rates = [n for i in fmu.inputs for n in Trial.derivative_names(i["name"], i["base"])]
        bases = {v["base"] for v in fmu.variables.values()}
        return [*fmu.variables, *bases, *rates, "state", *STEP_NAMES]

    @staticmethod
    def derivative_names(name: str, base: str) -> list[str]:
        """d<name>/dt and d<base>/dt[i]: the two ways an input's derivative is named."""
        return [f"d{name}/dt", f"d{base}/dt{name[len(base) :]}"]

    def group(self, name: str, fmu: Fmu | None = None) -> list[str]:
        """`name`, its base name and every parameter a rule ties it to (catalogue groups)."""
        fmu = fmu or self.fmu
        base = fmu.variables[name]["base"] if name in fmu.variables else name
        out = [name, base]
        for group in fmu.info["groups"]:
            if base in group:
                out.extend(group)
        return list(dict.fromkeys(out))

    def input_names(self, name: str) -> list[str]:
        """The names an error about input `name` (or its derivative) may give."""
        return [name, *self.derivative_names(name, self.fmu.variables[name]["base"])]

    @staticmethod
    def names_any(call: Call, names: Iterable[str]) -> bool:
        return any(names_in(e, n) for e in call.errors() for n in names)


def nextafter(x: float, toward: float) -> float:
    return math.nextafter(x, toward)
