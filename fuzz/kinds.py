"""The trial kinds. Each is a function of a Trial; `KINDS` lists them in the order trials are
dealt (trial k of an FMU is of kind KINDS[k % len(KINDS)]).

- param: a bad or borderline value for one parameter (each in turn), set before, during or
  after initialisation or with the wrong type's setter;
- combo: several parameters at once, each inside its own bounds (their rules, work, memory);
- input: a bad value for one input (each in turn): non-finite, huge, out of its domain;
- derivative: fmi2SetRealInputDerivatives with bad orders, values and value references;
- step: huge, tiny, negative, zero, NaN and infinite step sizes;
- comm: bad communication points, and bad start times of fmi2SetupExperiment;
- sequence: a random walk over every FMI call, checked against the FMI 2.0 state machine;
- state: get/set/serialize/deserialize round trips, which must be bit-exact, within one
  instance and across two;
- string: strings that are not UTF-8 (parameters, instance names, log categories) and odd
  UTF-8 ones, which must come back byte for byte;
- misuse: the misuse fmpy's wrapper cannot express, through its ctypes functions: a double
  fmi2FreeFMUstate, a second fmi2FreeInstance, calls after fmi2FreeInstance, fmi2SetFMUstate
  with a freed, foreign or made-up state, the other FMU's instance, NULL arrays, corrupt
  serialized states, …;
- vr: value references that do not exist or have another type, outputs set, duplicates.

After every error a trial checks that the instance is usable again for the calls FMI allows
(fmi2SetFMUstate with a bit-exact repeat of a reference run, or fmi2Reset and a new start).
"""

from __future__ import annotations

import io
import json
import math
import os
import struct
from ctypes import (
    byref,
    c_char_p,
    c_double,
    c_size_t,
    c_uint,
    c_void_p,
    create_string_buffer,
)
from typing import TYPE_CHECKING, Any

import numpy as np

from fuzz import values as fv
from fuzz.host import DISCARD, ERROR, TERMINATED, Call, Fmu, Instance
from fuzz.trials import NOMINAL_STEPS, STEP_NAMES, Trial

if TYPE_CHECKING:
    from collections.abc import Callable


def prepare(fmu: Fmu) -> None:
    """Place the table files the param trials name into the plant's extracted resources."""
    if fmu.name != "plant":
        return
    resources = fmu.unzip / "resources"
    for name, data in fv.TABLE_FILES.items():
        (resources / name).write_bytes(data)
    link = resources / "fuzz_link_out.csv"
    if not link.is_symlink():
        link.symlink_to("/etc/passwd")
    fifo = resources / "fuzz_fifo.csv"
    if not fifo.exists():
        os.mkfifo(fifo)
    (resources / "fuzz_dir").mkdir(exist_ok=True)


def _state_of(call: Call) -> c_void_p:
    assert call.value is not None
    return call.value


def _prepared(T: Trial, steps: int) -> tuple[Instance, c_void_p, float, list, list[bytes]]:
    """A started instance a few steps in, a state there, and a reference plan from it with
    its values (the state restored again afterwards)."""
    inst = T.started(T.variant() if T.rng.random() < 0.3 else None)
    T.run(inst, T.plan(steps))
    state = _state_of(T.ok(inst.get_state()))
    t = inst.time
    plan = T.plan(T.rng.randint(1, 3))
    expected = T.run(inst, plan)
    T.ok(inst.set_state(state))
    inst.time = t
    return inst, state, t, plan, expected


# -- param -------------------------------------------------------------------------------------
_WRONG = {"Real": 1.5, "Integer": 3, "String": "x", "Boolean": True}


def kind_param(T: Trial) -> None:
    fmu = T.fmu
    p = fmu.parameters[T.ordinal % len(fmu.parameters)]
    name, base = p["name"], p["base"]
    value = fv.value_for(T.rng, p)
    extra: dict[str, Any] = {}
    if base == "history_table":
        extra["history"] = "table"
    elif base in ("tau_amp", "tau_omega", "tau_phase") and T.rng.random() < 0.7:
        extra["delay_profile"] = "sine"
    elif base == "tau_table" and T.rng.random() < 0.7:
        extra["delay_profile"] = "table"
    elif base in ("history_amp", "history_lambda", "history_k") and T.rng.random() < 0.7:
        extra["history"] = "mode"
    names = T.group(name) + [n for k in extra for n in T.group(k)]
    what = f" ({name} = {value!r})"
    phase = T.rng.choice(("instantiated", "init", "init", "after", "wrong_type"))
    inst = T.new()
    T.ok(inst.instantiate())
    if phase == "after":
        T.init(inst)
        for call in T.set_values(inst, {name: value}):
            T.refused(call, [name], f" ({name} set after initialisation)")
        T.recover(inst)
        return
    if phase == "wrong_type":
        T.ok(inst.setup())
        T.ok(inst.enter())
        kind = T.rng.choice([k for k in _WRONG if k != p["type"]])
        setter = inst.setter(kind)
        T.refused(setter([p["vr"]], [_WRONG[kind]]), [name], f" (fmi2Set{kind} of {name})")
        T.recover(inst)
        return
    if phase == "init":
        T.ok(inst.setup())
        T.ok(inst.enter())
    for call in T.set_values(inst, {**extra, name: value}):
        T.allowed(call, names, what)
        if not call.ok:
            T.recover(inst)
            return
    if phase == "init" and p["type"] == "String":
        got = T.ok(inst.get_string([p["vr"]])).value
        if got != [value.encode("utf-8")]:
            T.verdict.violation(f"fmi2GetString of {name} returned {got!r}, not what was set{what}")
    if phase == "instantiated":
        T.ok(inst.setup())
        T.ok(inst.enter())
    call = T.allowed(inst.exit(), names, what)
    if call.ok and p["type"] != "String" and not fv.in_spec(p, value):
        T.verdict.violation(f"{name} = {value!r} is outside {fv.bounds_text(p)} but was accepted")
    if call.ok and p["choices"] and not fv.in_spec(p, value):
        T.verdict.violation(f"{name} = {value!r} is not {fv.bounds_text(p)} but was accepted")
    if not call.ok:
        T.recover(inst)
        return
    T.outputs(inst, what)
    step_names = [
        *names,
        *STEP_NAMES,
        "max_history_mib",
        "dt_max",
        "max_internal_steps",
        "max_cell_steps",
    ]
    for step in T.plan(3):
        T.ok(inst.set_real(list(step.inputs), list(step.inputs.values())))
        t = inst.time
        call = T.allowed(inst.do_step(t, step.h), step_names, what)
        if not call.ok:
            T.recover(inst)
            return
        T.advanced(inst, t, step.h)


# -- combo -------------------------------------------------------------------------------------
_LIMITS = ("max_internal_steps", "max_cell_steps", "max_history_mib")


def kind_combo(T: Trial) -> None:
    """Several parameters at once, each inside its own bounds (the limits only lowered): the
    rules between them, and the work and the memory they make, are what is tried. Initialisation and every step must
    succeed, or be refused naming one of them (or the limits, or the step); the outputs must
    stay finite, and each call must end before the watchdog."""
    fmu = T.fmu
    chosen = T.rng.sample(fmu.parameters, T.rng.randint(2, 6))
    values = {p["name"]: fv.plausible(T.rng, p) for p in chosen}
    for p in chosen:
        # A limit raised on purpose allows long calls and large memory: only lower ones here.
        if p["name"] in _LIMITS and not values[p["name"]] <= p["start"]:
            lowered = max(1.0, p["start"] * 10.0 ** -T.rng.uniform(0.0, 6.0))
            values[p["name"]] = type(p["start"])(lowered)
    names = [n for p in chosen for n in T.group(p["name"])]
    names += ["max_history_mib", "max_internal_steps", "max_cell_steps", "dt_max"]
    what = f" ({', '.join(f'{k} = {v!r}' for k, v in values.items())})"
    inst = T.new()
    T.ok(inst.instantiate())
    T.ok(inst.setup())
    T.ok(inst.enter())
    for call in T.set_values(inst, values):
        T.allowed(call, names, what)
        if not call.ok:
            T.recover(inst)
            return
    call = T.allowed(inst.exit(), names, what)
    if not call.ok:
        T.recover(inst)
        return
    T.outputs(inst, what)
    step_names = [*names, *STEP_NAMES, *(n for i in fmu.inputs for n in T.input_names(i["name"]))]
    for step in T.plan(T.rng.randint(1, 4)):
        T.ok(inst.set_real(list(step.inputs), list(step.inputs.values())))
        t = inst.time
        h = step.h if T.rng.random() < 0.8 else T.rng.choice((0.1, 1.0, 10.0))
        call = T.allowed(inst.do_step(t, h), step_names, what)
        if not call.ok:
            T.recover(inst)
            return
        T.advanced(inst, t, h)


# -- input -------------------------------------------------------------------------------------
def kind_input(T: Trial) -> None:
    x = T.fmu.inputs[T.ordinal % len(T.fmu.inputs)]
    inst, state, t_state, plan, expected = _prepared(T, T.rng.randint(0, 3))
    value = fv.bad_input(T.rng, x)
    names = T.input_names(x["name"])
    what = f" ({x['name']} = {value!r})"
    inputs = T.nominal_inputs()
    inputs[x["vr"]] = value
    call = inst.set_real(list(inputs), list(inputs.values()))
    if math.isfinite(value):
        T.ok(call, f" (a finite input{what})")
    else:
        T.allowed(call, names, what)
    if call.ok and T.rng.random() < 0.5:
        got = T.allowed(inst.get_real(T.fmu.output_vrs), names, what)
        T.verdict.finite(got, [o["name"] for o in T.fmu.outputs], what)
        call = got
    if call.ok:
        t = inst.time
        h = T.rng.choice(NOMINAL_STEPS)
        step = T.allowed(inst.do_step(t, h), names, what)
        if step.ok:
            T.advanced(inst, t, h)
    T.recover(inst, state, t_state, plan, expected)


# -- derivative ----------------------------------------------------------------------------------
def kind_derivative(T: Trial) -> None:
    fmu = T.fmu
    inst, state, t_state, plan, expected = _prepared(T, T.rng.randint(0, 2))
    r = T.rng.random()
    takes = [i for i in fmu.inputs if i["derivative"]]
    others = [i for i in fmu.inputs if not i["derivative"]]
    if r < 0.6 and takes:
        target: dict[str, Any] | None = T.rng.choice(takes)
    elif r < 0.7 and others:
        target = T.rng.choice(others)
    elif r < 0.8:
        target = T.rng.choice(fmu.outputs)
    elif r < 0.9:
        target = T.rng.choice(fmu.parameters)
    else:
        target = None
    vr = target["vr"] if target else fmu.info["n_vr"] + T.rng.randint(0, 500)
    order = T.rng.choice((1, 1, 1, 1, 0, 2, 3, -1, fv.INT_MAX, fv.INT_MIN))
    value = T.rng.uniform(-1, 1) if T.rng.random() < 0.3 else fv.bad_real(T.rng)
    legit = target is not None and target.get("derivative", False) and order == 1
    names = (
        [target["name"], target["base"], "order", *T.input_names(target["name"])]
        if target and target["causality"] == "input"
        else [target["name"], target["base"], "order"]
        if target
        else [f"value reference {vr}", "order"]
    )
    what = f" (d/dt of vr {vr}, order {order}, value {value!r})"
    call = inst.set_derivatives([vr], [order], [value])
    if legit and math.isfinite(value):
        T.ok(call, what)
    elif legit:
        T.allowed(call, names, what)
    else:
        T.refused(call, names, what)
    if call.ok:
        inputs = T.nominal_inputs()
        T.ok(inst.set_real(list(inputs), list(inputs.values())))
        t, h = inst.time, T.rng.choice(NOMINAL_STEPS)
        step = T.allowed(inst.do_step(t, h), names, what)
        if step.ok:
            T.advanced(inst, t, h)
    T.recover(inst, state, t_state, plan, expected)


# -- step ----------------------------------------------------------------------------------------
BAD_H = (
    fv.NAN, fv.INF, -fv.INF, 0.0, -0.0, -0.01, -1e308, 5e-324, 1e-310, 1e-300, 1e-15, 1e-9, 1e-7,
    3e-6, 1e-5, 1e6, 1e300, fv.BIG,
)  # fmt: skip


def kind_step(T: Trial) -> None:
    fmu = T.fmu
    inst, state, t_state, plan, expected = _prepared(T, T.rng.randint(0, 3))
    r = T.rng.random()
    if r < 0.6:
        h = T.rng.choice(BAD_H)
    elif r < 0.8:
        limit = float(fmu.default("dt_max")) * float(fmu.default("max_internal_steps"))
        h = limit * T.rng.choice((1.0 + 1e-9, 1.0 + 1e-6, 2.0, 1.0 - 1e-6))
    else:
        h = 10.0 ** T.rng.uniform(-12.0, 4.0)
    t = inst.time
    call = inst.do_step(t, h)
    if not (math.isfinite(h) and h > 0.0):
        T.refused(call, ["communicationStepSize"], f" (h = {h!r})")
    else:
        names = [*STEP_NAMES, "max_history_mib", "dt_max", "max_internal_steps", "max_cell_steps"]
        T.allowed(call, names, f" (h = {h!r})")
        if call.ok:
            T.advanced(inst, t, h)
    T.recover(inst, state, t_state, plan, expected)


# -- comm ----------------------------------------------------------------------------------------
BAD_START = (
    fv.NAN,
    fv.INF,
    -fv.INF,
    1e300,
    -1e300,
    1e16,
    -1e16,
    4.5e15,
    1e9,
    -7.25,
    5e-324,
    fv.BIG,
)


def kind_comm(T: Trial) -> None:
    if T.rng.random() < 0.4:
        _bad_start(T)
    else:
        _bad_point(T)


def _bad_start(T: Trial) -> None:
    start = T.rng.choice(BAD_START)
    stop = T.rng.choice((None, None, start - 1.0, fv.NAN))
    tol = T.rng.choice((None, None, fv.NAN, -1.0))
    names = ["startTime", "stopTime", "tolerance", *STEP_NAMES]
    what = f" (startTime = {start!r}, stopTime = {stop!r}, tolerance = {tol!r})"
    inst = T.new()
    T.ok(inst.instantiate())
    calls = [inst.setup(start, stop, tol)]
    inst.time = start
    for make in (inst.enter, inst.exit):
        if not calls[-1].ok:
            break
        calls.append(make())
    for call in calls:
        T.allowed(call, names, what)
    if calls[-1].ok and len(calls) == 3:
        T.outputs(inst, what)
        h = T.rng.choice(NOMINAL_STEPS)
        step = T.allowed(inst.do_step(start, h), names, what)
        calls.append(step)
        if step.ok:
            T.advanced(inst, start, h)
    if all(c.ok for c in calls) and not math.isfinite(start):
        T.verdict.violation(f"a step from a start time that is not finite was accepted{what}")
    T.recover(inst)


def _bad_point(T: Trial) -> None:
    inst, state, t_state, plan, expected = _prepared(T, T.rng.randint(1, 3))
    t = inst.time
    h = T.rng.choice(NOMINAL_STEPS)
    scale = max(1.0, abs(t))
    tb = T.rng.choice(
        (
            fv.NAN, fv.INF, -fv.INF, t - h, t + h, t + 1e-6, t - 1e-6, -t - 1.0, 1e300, -1e300,
            t + 1e-13 * scale, t - 1e-13 * scale, math.nextafter(t, fv.INF), t + 1e-10 * scale,
        )
    )  # fmt: skip
    call = inst.do_step(tb, h)
    what = f" (t = {tb!r} where the model is at {t!r}, h = {h!r})"
    if math.isfinite(tb) and abs(tb - t) <= 1e-12 * scale:
        T.ok(call, what)
        T.advanced(inst, tb, h)
    elif not math.isfinite(tb) or abs(tb - t) >= 1e-6 * scale:
        T.refused(call, ["currentCommunicationPoint"], what)
    else:
        T.allowed(call, ["currentCommunicationPoint"], what)
        if call.ok:
            T.advanced(inst, tb, h)
    T.recover(inst, state, t_state, plan, expected)


# -- sequence --------------------------------------------------------------------------------------
_STATES = (
    "Instantiated", "InitializationMode", "StepComplete", "StepFailed", "StepCanceled",
    "Terminated", "Error", "Fatal",
)  # fmt: skip
_LIVE = frozenset(_STATES) - {"Fatal"}
_GET = frozenset(
    {"InitializationMode", "StepComplete", "StepFailed", "StepCanceled", "Terminated", "Error"}
)
_SET = frozenset({"Instantiated", "InitializationMode", "StepComplete"})
_INQUIRE = frozenset({"StepComplete", "StepFailed", "Terminated", "Error"})
#: Where FMI 2.0 (co-simulation) allows each call; Error allows what Terminated does, and the
#: FMU-state calls and fmi2Reset (the FMI 2.0 standard's state machine, section 4.2.4).
ALLOWED: dict[str, frozenset[str]] = {
    "fmi2SetDebugLogging": _LIVE,
    "fmi2SetupExperiment": frozenset({"Instantiated"}),
    "fmi2EnterInitializationMode": frozenset({"Instantiated"}),
    "fmi2ExitInitializationMode": frozenset({"InitializationMode"}),
    "fmi2Terminate": frozenset({"StepComplete", "StepFailed"}),
    "fmi2Reset": _LIVE,
    "fmi2GetReal": _GET,
    "fmi2GetInteger": _GET,
    "fmi2GetBoolean": _GET,
    "fmi2GetString": _GET,
    "fmi2SetReal": _SET,
    "fmi2SetInteger": _SET,
    "fmi2SetBoolean": _SET,
    "fmi2SetString": _SET,
    "fmi2GetFMUstate": _LIVE,
    "fmi2SetFMUstate": _LIVE,
    "fmi2FreeFMUstate": _LIVE,
    "fmi2SerializeFMUstate": _LIVE,
    "fmi2DeSerializeFMUstate": _LIVE,
    "fmi2GetDirectionalDerivative": _GET,
    "fmi2SetRealInputDerivatives": _SET,
    "fmi2GetRealOutputDerivatives": _GET - {"InitializationMode"},
    "fmi2DoStep": frozenset({"StepComplete"}),
    "fmi2CancelStep": frozenset(),
    "fmi2GetStatus": _INQUIRE,
    "fmi2GetRealStatus": _INQUIRE,
    "fmi2GetBooleanStatus": _INQUIRE,
}


class Shadow:
    """What the instance's state must be, by the FMI 2.0 state machine."""

    def __init__(self) -> None:
        self.state = "Instantiated"
        self.start = 0.0
        self.time = 0.0
        self.last = 0.0
        #: [handle, address, machine, time, last, live]
        self.states: list[list[Any]] = []

    def judge(self, T: Trial, call: Call, allow_discard: bool = False) -> bool:
        """Check the call against the state machine; True when it was allowed."""
        T.verdict.seen(call, allow_discard)
        if call.exception is not None:  # fmpy failed before the FMU was called
            return False
        allowed = self.state in ALLOWED[call.name]
        text = " ".join(call.errors())
        if not allowed:
            if (
                call.status != ERROR
                or f"{call.name} is not allowed in state {self.state}" not in text
            ):
                T.verdict.violation(
                    f"state machine: {call.name} in state {self.state}, which FMI does not "
                    f"allow there, gave {call.describe()}"
                )
            self.state = "Error"
            return False
        if "is not allowed in state" in text:
            T.verdict.violation(
                f"state machine: {call.name} refused in state {self.state}, where FMI allows "
                f"it: {call.describe()}"
            )
        if call.status == ERROR:
            T.verdict.raise_to("refused", call.describe())
            self.state = "Error"
        return call.ok


def _seq_setup(T: Trial, inst: Instance, sh: Shadow) -> None:
    start = T.rng.choice((0.0, 0.0, 1.5, -2.0))
    if sh.judge(T, inst.setup(start)):
        sh.start = sh.last = start


def _moves_to(call: str, state: str) -> Callable[[Trial, Instance, Shadow], None]:
    """The sequence step that makes the call (an Instance method without arguments); the
    shadow state machine follows to `state` when it succeeds."""

    def op(T: Trial, inst: Instance, sh: Shadow) -> None:
        if sh.judge(T, getattr(inst, call)()):
            sh.state = state

    return op


_seq_enter = _moves_to("enter", "InitializationMode")
_seq_terminate = _moves_to("terminate", "Terminated")


def _seq_exit(T: Trial, inst: Instance, sh: Shadow) -> None:
    if sh.judge(T, inst.exit()):
        sh.state = "StepComplete"
        sh.time = sh.start
        _seq_outputs(T, inst, sh)


def _seq_step(T: Trial, inst: Instance, sh: Shadow) -> None:
    t = sh.time if T.rng.random() < 0.9 else sh.time + 1.0
    h = T.rng.choice(NOMINAL_STEPS)
    if sh.judge(T, inst.do_step(t, h)):
        sh.time = sh.last = t + h
        _seq_outputs(T, inst, sh)


def _seq_outputs(T: Trial, inst: Instance, sh: Shadow) -> None:
    call = inst.get_real(inst.fmu.output_vrs)
    if sh.judge(T, call):
        T.verdict.finite(call, [o["name"] for o in inst.fmu.outputs])


def _seq_reset(T: Trial, inst: Instance, sh: Shadow) -> None:
    if sh.judge(T, inst.reset()):
        sh.state = "Instantiated"
        sh.start = sh.time = sh.last = 0.0


def _seq_inputs(T: Trial, inst: Instance, sh: Shadow) -> None:
    values = T.nominal_inputs()
    sh.judge(T, inst.set_real(list(values), list(values.values())))


def _seq_param(T: Trial, inst: Instance, sh: Shadow) -> None:
    p = T.rng.choice(inst.fmu.parameters)
    for call in T.set_values(inst, {p["name"]: p["start"]}):
        sh.judge(T, call)


def _seq_getters(T: Trial, inst: Instance, sh: Shadow) -> None:
    fmu = inst.fmu
    call = T.rng.choice(
        (
            lambda: inst.get_integer(fmu.integers),
            lambda: inst.get_string(fmu.strings),
            lambda: inst.get_boolean([]),
            lambda: inst.get_real(fmu.input_vrs),
        )
    )()
    sh.judge(T, call)


def _seq_derivatives(T: Trial, inst: Instance, sh: Shadow) -> None:
    rates = {i["vr"]: T.rng.uniform(-1, 1) for i in inst.fmu.inputs if i["derivative"]}
    if rates:
        sh.judge(T, inst.set_derivatives(list(rates), [1] * len(rates), list(rates.values())))


def _seq_get_state(T: Trial, inst: Instance, sh: Shadow) -> None:
    machine = sh.state
    call = inst.get_state()
    if sh.judge(T, call):
        s = _state_of(call)
        sh.states.append([s, s.value, machine, sh.time, sh.last, True])


def _seq_set_state(T: Trial, inst: Instance, sh: Shadow) -> None:
    if not sh.states:
        return _seq_get_state(T, inst, sh)
    record = T.rng.choice(sh.states)
    handle = record[0] if record[5] else c_void_p(record[1])
    allowed = sh.state in ALLOWED["fmi2SetFMUstate"]
    call = inst.set_state(handle)
    if sh.judge(T, call):
        if not record[5]:
            T.verdict.violation(f"fmi2SetFMUstate accepted a freed state: {call.describe()}")
        sh.state, sh.time, sh.last = record[2], record[3], record[4]
    elif allowed and not record[5]:
        T.verdict.named(call, ["FMUstate"], " (a freed state)")
    return None


def _seq_free_state(T: Trial, inst: Instance, sh: Shadow) -> None:
    live = [r for r in sh.states if r[5]]
    if not live:
        return
    record = T.rng.choice(live)
    if sh.judge(T, inst.free_state(record[0])):
        record[5] = False


def _seq_serialize(T: Trial, inst: Instance, sh: Shadow) -> None:
    live = [r for r in sh.states if r[5]]
    if not live:
        return
    record = T.rng.choice(live)
    call = inst.serialize(record[0])
    if sh.judge(T, call):
        back = inst.deserialize(call.value)
        if sh.judge(T, back):
            s = _state_of(back)
            sh.states.append([s, s.value, *record[2:5], True])


def _seq_inquire(T: Trial, inst: Instance, sh: Shadow) -> None:
    slave = inst.slave
    r = T.rng.random()
    if r < 0.4:
        call = inst.last_time()
        if sh.judge(T, call) and call.value != sh.last:
            T.verdict.violation(
                f"fmi2LastSuccessfulTime is {call.value!r}, the last step ended at {sh.last!r}"
            )
    elif r < 0.6:
        sh.judge(T, inst.call("fmi2GetBooleanStatus", lambda: slave.getBooleanStatus(TERMINATED)))
    elif r < 0.8:
        call = inst.call("fmi2GetStatus", lambda: slave.getStatus(0))
        if sh.judge(T, call, allow_discard=True) or call.status == DISCARD:
            pass
    else:
        sh.judge(T, inst.call("fmi2CancelStep", slave.cancelStep))


def _seq_unsupported(T: Trial, inst: Instance, sh: Shadow) -> None:
    fmu, slave = inst.fmu, inst.slave
    out, inp = fmu.output_vrs[0], fmu.input_vrs[0]
    if T.rng.random() < 0.5:
        call = inst.call(
            "fmi2GetDirectionalDerivative",
            lambda: slave.getDirectionalDerivative([out], [inp], [1.0]),
        )
    else:
        call = inst.call(
            "fmi2GetRealOutputDerivatives", lambda: slave.getRealOutputDerivatives([out], [1])
        )
    sh.judge(T, call)


def _seq_logging(T: Trial, inst: Instance, sh: Shadow) -> None:
    cats = T.rng.sample(["logAll", "logStatusError", "logStatusWarning", "nonsense", ""], 2)
    on = T.rng.random() < 0.5
    call = inst.call("fmi2SetDebugLogging", lambda: inst.slave.setDebugLogging(on, cats))
    sh.judge(T, call)


_MOVES: tuple[tuple[Callable[[Trial, Instance, Shadow], None], int], ...] = (
    (_seq_setup, 6), (_seq_enter, 6), (_seq_exit, 6), (_seq_step, 14), (_seq_outputs, 4),
    (_seq_terminate, 3), (_seq_reset, 3), (_seq_inputs, 5), (_seq_param, 3), (_seq_getters, 4),
    (_seq_derivatives, 3), (_seq_get_state, 5), (_seq_set_state, 5), (_seq_free_state, 3),
    (_seq_serialize, 3), (_seq_inquire, 4), (_seq_unsupported, 2), (_seq_logging, 2),
)  # fmt: skip


def kind_sequence(T: Trial) -> None:
    inst = T.new()
    T.ok(inst.instantiate())
    sh = Shadow()
    moves = [m for m, _ in _MOVES]
    weights = [w for _, w in _MOVES]
    for _ in range(T.rng.randint(8, 40)):
        T.rng.choices(moves, weights)[0](T, inst, sh)
    # Whatever happened, fmi2Reset (or fmi2FreeInstance) is the way back.
    if T.rng.random() < 0.6:
        T.ok(inst.reset(), " (fmi2Reset at the end of a call sequence)")
        T.init(inst)
        T.step(inst, T.plan(1)[0])
    else:
        _after_free(T, inst)


def _dead(T: Trial, call: Call, what: str) -> None:
    """A call on a handle that is not a live instance of the library (freed, or another
    library's): fmi2Error, and nothing else can happen."""
    T.verdict.calls += 1
    if call.status != ERROR:
        T.verdict.violation(
            f"{call.name} on an instance not live here{what} gave {call.describe()}"
        )


def _calls_on(inst: Instance, c: c_void_p, t: float, value: float) -> list[Callable[[], Call]]:
    """Calls through inst's library on the handle c (not a live instance there): a step from
    t, a get and a set (to value) of an output, reset, terminate and setup."""
    vrs = (c_uint * 1)(inst.fmu.output_vrs[0])
    return [
        lambda: inst.raw("DoStep", c, t, 0.01, 1),
        lambda: inst.raw("GetReal", c, vrs, 1, (c_double * 1)()),
        lambda: inst.raw("SetReal", c, vrs, 1, (c_double * 1)(value)),
        lambda: inst.raw("Reset", c),
        lambda: inst.raw("Terminate", c),
        lambda: inst.raw("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0),
    ]


def _after_free(T: Trial, inst: Instance) -> None:
    """fmi2FreeInstance, then calls on the freed pointer and a second fmi2FreeInstance; at
    times with a new instance made in between (malloc may give it the freed memory)."""
    c = inst.component
    inst.slave.fmi2FreeInstance(c)
    inst.freed = True
    fresh = None
    if T.rng.random() < 0.5:
        fresh = T.new(name="successor")
        T.ok(fresh.instantiate())
    state = c_void_p()
    calls = [
        *_calls_on(inst, c, inst.time, 1.0),
        lambda: inst.raw("GetFMUstate", c, byref(state)),
        lambda: inst.raw("SetFMUstate", c, c_void_p(0x1000)),
        lambda: inst.raw("SetDebugLogging", c, 1, 0, None),
    ]
    for make in T.rng.sample(calls, T.rng.randint(1, len(calls))):
        _dead(T, make(), " (after fmi2FreeInstance)")
    for _ in range(T.rng.randint(1, 2)):
        inst.slave.fmi2FreeInstance(c)  # a second free: nothing to free, nothing to crash
    inst.slave.fmi2FreeInstance(None)
    if fresh is not None:  # untouched by the calls on the freed pointer, and not freed by them
        T.init(fresh)
        T.step(fresh, T.plan(1)[0])


# -- state ---------------------------------------------------------------------------------------
def kind_state(T: Trial) -> None:
    fmu = T.fmu
    params = T.variant()
    if T.rng.random() < 0.25:
        return _state_in_initialization(T, params)
    inst = T.started(params)
    T.run(inst, T.plan(T.rng.randint(0, 6)))
    state = _state_of(T.ok(inst.get_state()))
    t0 = inst.time
    blob = T.ok(inst.serialize(state)).value
    plan = T.plan(T.rng.randint(1, 8))
    first = T.run(inst, plan)
    # get/set within the instance
    T.ok(inst.set_state(state))
    inst.time = t0
    T.same(first, T.run(inst, plan), "fmi2SetFMUstate, then the same steps,")
    # serialize/deserialize within the instance
    back = _state_of(T.ok(inst.deserialize(blob)))
    T.ok(inst.set_state(back))
    inst.time = t0
    T.same(
        first, T.run(inst, plan), "fmi2DeSerializeFMUstate + fmi2SetFMUstate, then the same steps,"
    )
    again = T.ok(inst.serialize(back)).value
    if again != blob:
        at = next(
            (k for k, (a, b) in enumerate(zip(blob, again, strict=False)) if a != b),
            min(len(blob), len(again)),
        )
        T.verdict.mismatch(
            f"a deserialized state serializes to other bytes ({len(again)} against {len(blob)}, "
            f"first difference at byte {at})"
        )
    # overwrite a live state (*FMUstate non-NULL): it must then hold the present
    now = T.snapshot(inst)
    handle = c_void_p(state.value)
    T.ok(inst.raw("GetFMUstate", inst.component, byref(handle)))
    if handle.value != state.value:
        T.verdict.violation("fmi2GetFMUstate into a live state returned another pointer")
    T.run(inst, T.plan(1))
    T.ok(inst.set_state(state))
    if T.snapshot(inst) != now:
        T.verdict.mismatch(
            "a state overwritten by fmi2GetFMUstate does not restore the values it was taken at"
        )
    # across instances: a fresh instance of the same FMU, not initialised
    other = T.new(name="other")
    T.ok(other.instantiate())
    moved = _state_of(T.ok(other.deserialize(blob)))
    T.ok(other.set_state(moved))
    other.time = t0
    T.same(first, T.run(other, plan), "a state moved to another instance, then the same steps,")
    for s in (back, moved if T.rng.random() < 0.5 else None):
        if s is not None:
            T.ok((inst if s is back else other).free_state(s))
    T.ok(inst.free_state(state))
    if fmu.name and T.rng.random() < 0.3:
        T.ok(inst.terminate())
    return None


def _state_in_initialization(T: Trial, params: dict[str, Any]) -> None:
    """A state taken in initialisation mode: from it, exit and the same steps repeat."""
    inst = T.new()
    T.ok(inst.instantiate())
    T.ok(inst.setup())
    T.ok(inst.enter())
    for call in T.set_values(inst, params):
        T.ok(call)
    state = _state_of(T.ok(inst.get_state()))
    blob = T.ok(inst.serialize(state)).value
    plan = T.plan(T.rng.randint(1, 5))
    T.ok(inst.exit())
    inst.time = 0.0
    first = T.run(inst, plan)
    for label, make in (
        ("fmi2SetFMUstate", lambda: state),
        ("fmi2DeSerializeFMUstate", lambda: _state_of(T.ok(inst.deserialize(blob)))),
    ):
        T.ok(inst.set_state(make()))
        T.ok(inst.exit(), f" (after {label} of a state taken in initialisation mode)")
        inst.time = 0.0
        T.same(
            first, T.run(inst, plan), f"{label} of a state taken in initialisation mode, then exit,"
        )


# -- string ----------------------------------------------------------------------------------------
def kind_string(T: Trial) -> None:
    mode = T.rng.choice(("non_utf8", "non_utf8", "odd_utf8", "instance_name", "categories"))
    {
        "non_utf8": _non_utf8_value,
        "odd_utf8": _odd_utf8_value,
        "instance_name": _odd_instance_name,
        "categories": _odd_categories,
    }[mode](T)


def _string_params(T: Trial) -> list[dict[str, Any]]:
    return [p for p in T.fmu.parameters if p["type"] == "String"]


def _non_utf8_value(T: Trial) -> None:
    p = T.rng.choice(_string_params(T))
    bad = fv.non_utf8(T.rng)
    inst = T.new()
    T.ok(inst.instantiate())
    T.ok(inst.setup())
    T.ok(inst.enter())
    before = T.ok(inst.get_string([p["vr"]])).value
    vrs = (c_uint * 1)(p["vr"])
    call = inst.raw("SetString", inst.component, vrs, 1, (c_char_p * 1)(bad))
    T.refused(call, [p["name"], f"value reference {p['vr']}"], f" ({p['name']} = {bad!r})")
    after = T.ok(inst.get_string([p["vr"]])).value
    if after != before:
        T.verdict.violation(
            f"a refused fmi2SetString changed {p['name']} from {before!r} to {after!r}"
        )
    T.recover(inst)


def _odd_utf8_value(T: Trial) -> None:
    p = T.rng.choice(_string_params(T))
    text = T.rng.choice(fv.ODD_UTF8) + T.rng.choice(("", *(p["choices"] or [""])))
    inst = T.new()
    T.ok(inst.instantiate())
    T.ok(inst.setup())
    T.ok(inst.enter())
    T.ok(inst.set_string([p["vr"]], [text]))
    got = T.ok(inst.get_string([p["vr"]])).value
    if got != [text.encode("utf-8")]:
        T.verdict.violation(f"fmi2GetString of {p['name']} returned {got!r}, not the UTF-8 set")
    call = T.allowed(inst.exit(), T.group(p["name"]), f" ({p['name']} = {text[:40]!r})")
    if not call.ok:
        T.recover(inst)
        return
    T.step(inst, T.plan(1)[0])


def _odd_instance_name(T: Trial) -> None:
    # fmpy's logger proxy cuts messages at 2047 bytes: names stay well below.
    name = T.rng.choice((fv.non_utf8(T.rng), b"", b"n" * 500, "κόσμε 🦆".encode(), b"%s%n%s"))
    inst = T.new()
    fmu = inst.fmu
    c = inst.slave.fmi2Instantiate(
        name, 1, fmu.guid.encode(), fmu.uri.encode(), byref(inst.callbacks), 0, int(inst.logging_on)
    )
    T.verdict.calls += 1
    if not c:
        T.verdict.violation(
            f"fmi2Instantiate refused the instance name {name[:40]!r}: {[m.text for m in inst.log]}"
        )
        inst.unload()
        return
    inst.component = inst.slave.component = c
    T.init(inst)
    bad = fmu.info["n_vr"] + 7
    call = T.refused(inst.get_real([bad]), [f"value reference {bad}"])
    errors = [m for m in call.messages if m.status >= ERROR]
    if errors and not all(m.instance == name for m in errors):
        T.verdict.violation(f"the logger was not given the instance name {name[:40]!r}")
    if errors and not errors[0].raw.startswith(name + b": "):
        T.verdict.violation(
            f"the message does not start with the instance name: {errors[0].raw[:80]!r}"
        )
    T.recover(inst)


def _odd_categories(T: Trial) -> None:
    inst = T.started()
    cats = [fv.non_utf8(T.rng), b"logAll", None, b"", b"x" * 5000]
    n = T.rng.randint(1, len(cats))
    array = (c_char_p * n)(*cats[:n])
    T.ok(inst.raw("SetDebugLogging", inst.component, 1, n, array), " (odd log categories)")
    T.step(inst, T.plan(1)[0])


# -- misuse ----------------------------------------------------------------------------------------
def _m_double_free_state(T: Trial, inst: Instance) -> None:
    state = _state_of(T.ok(inst.get_state()))
    stale = c_void_p(state.value)
    T.ok(inst.free_state(state))
    if state.value is not None:
        T.verdict.violation("fmi2FreeFMUstate did not set *FMUstate to NULL")
    T.refused(
        inst.raw("FreeFMUstate", inst.component, byref(stale)),
        ["FMUstate"],
        " (a double fmi2FreeFMUstate)",
    )


def _m_freed_state(T: Trial, inst: Instance) -> None:
    state = _state_of(T.ok(inst.get_state()))
    stale = c_void_p(state.value)
    T.ok(inst.free_state(state))
    c = inst.component
    call = T.rng.choice(
        (
            lambda: inst.set_state(stale),
            lambda: inst.raw("SerializedFMUstateSize", c, stale, byref(c_size_t())),
            lambda: inst.raw("SerializeFMUstate", c, stale, create_string_buffer(64), 64),
        )
    )()
    T.refused(call, ["FMUstate"], " (a freed state)")


def _m_foreign_state(T: Trial, inst: Instance) -> None:
    peer = T.peers[T.fmu.name] if T.rng.random() < 0.5 else T.peers[_other(T)]
    other = T.started(fmu=peer)
    state = _state_of(T.ok(other.get_state()))
    T.refused(inst.set_state(state), ["FMUstate"], " (another instance's state)")
    T.recover(inst)
    T.refused(inst.raw("FreeFMUstate", inst.component, byref(c_void_p(state.value))), ["FMUstate"])
    T.recover(inst)
    T.ok(other.free_state(state), " (the owner frees its state)")


def _m_foreign_instance(T: Trial, inst: Instance) -> None:
    """The other FMU's instance passed to this FMU's functions (another library's handle):
    each call is fmi2Error, and the other instance is neither changed nor freed by them."""
    other = T.started(fmu=T.peers[_other(T)])
    T.run(other, T.plan(1, other.fmu))
    before = T.snapshot(other)
    c = c_void_p(other.component)
    calls = [
        *_calls_on(inst, c, other.time, 1e300),
        lambda: inst.raw("GetFMUstate", c, byref(c_void_p())),
    ]
    for make in T.rng.sample(calls, T.rng.randint(1, len(calls))):
        _dead(T, make(), " (the other FMU's instance)")
    inst.slave.fmi2FreeInstance(c)  # not this library's: nothing to free
    if T.snapshot(other) != before:
        T.verdict.violation("calls with its handle on the other FMU's library changed an instance")
    T.step(other, T.plan(1, other.fmu)[0])
    other.free()


def _other(T: Trial) -> str:
    return next(n for n in T.peers if n != T.fmu.name)


def _m_garbage_state(T: Trial, inst: Instance) -> None:
    junk = c_void_p(T.rng.getrandbits(40) | 0x1000)
    c = inst.component
    call = T.rng.choice(
        (
            lambda: inst.set_state(junk),
            lambda: inst.raw("FreeFMUstate", c, byref(c_void_p(junk.value))),
            lambda: inst.raw("GetFMUstate", c, byref(c_void_p(junk.value))),
            lambda: inst.raw(
                "DeSerializeFMUstate", c, b"DPS-FMUS" + bytes(40), 48, byref(c_void_p(junk.value))
            ),
        )
    )()
    T.refused(call, ["FMUstate"], f" (the made-up state {junk.value:#x})")


def _m_null_pointers(T: Trial, inst: Instance) -> None:
    c = inst.component
    vrs = (c_uint * 2)(*inst.fmu.output_vrs[:2])
    cases: list[tuple[Callable[[], Call], list[str] | None]] = [
        (lambda: inst.raw("GetFMUstate", c, None), ["FMUstate"]),
        (lambda: inst.raw("FreeFMUstate", c, None), ["FMUstate"]),
        (lambda: inst.raw("FreeFMUstate", c, byref(c_void_p())), None),  # a NULL state: ignored
        (lambda: inst.raw("GetReal", c, None, 2, (c_double * 2)()), ["vr"]),
        (lambda: inst.raw("GetReal", c, vrs, 2, None), ["value"]),
        (lambda: inst.raw("GetReal", c, None, 0, None), None),  # nvr = 0: nothing to do
        (lambda: inst.raw("SetReal", c, None, 0, None), None),
        (lambda: inst.raw("GetInteger", c, vrs, 2, None), ["value"]),
        (lambda: inst.raw("GetString", c, vrs, 2, None), ["value"]),
        (lambda: inst.raw("SetRealInputDerivatives", c, vrs, 2, None, (c_double * 2)()), ["order"]),
        (lambda: inst.raw("SerializedFMUstateSize", c, None, byref(c_size_t())), ["FMUstate"]),
        (
            lambda: inst.raw("DeSerializeFMUstate", c, None, 16, byref(c_void_p())),
            ["serializedState"],
        ),
        (lambda: inst.raw("GetRealStatus", c, 2, None), ["value"]),
        (lambda: inst.raw("SetDebugLogging", c, 1, 3, None), ["categories"]),
    ]
    make, names = T.rng.choice(cases)
    call = make()
    if names is None:
        T.ok(call, " (NULL arrays with nothing to read)")
    else:
        T.refused(call, names, " (a NULL pointer)")


def _m_set_string_null(T: Trial, inst: Instance) -> None:
    p = next(p for p in T.fmu.parameters if p["type"] == "String")
    vrs = (c_uint * 1)(p["vr"])
    T.refused(
        inst.raw("SetString", inst.component, vrs, 1, (c_char_p * 1)(None)),
        [p["name"], f"value reference {p['vr']}", "NULL"],
    )


def _m_overwrite_state(T: Trial, inst: Instance) -> None:
    state = _state_of(T.ok(inst.get_state()))
    T.run(inst, T.plan(1))
    now = T.snapshot(inst)
    t = inst.time
    handle = c_void_p(state.value)
    T.ok(inst.raw("GetFMUstate", inst.component, byref(handle)))
    T.run(inst, T.plan(1))
    T.ok(inst.set_state(handle))
    inst.time = t
    if T.snapshot(inst) != now:
        T.verdict.mismatch(
            "a state overwritten by fmi2GetFMUstate does not hold the values it was taken at"
        )
    T.ok(inst.free_state(handle))


def _m_small_buffer(T: Trial, inst: Instance) -> None:
    state = _state_of(T.ok(inst.get_state()))
    size = c_size_t()
    T.ok(inst.raw("SerializedFMUstateSize", inst.component, state, byref(size)))
    short = max(0, size.value - T.rng.choice((1, 40, size.value)))
    call = inst.raw(
        "SerializeFMUstate", inst.component, state, create_string_buffer(max(1, short)), short
    )
    T.refused(call, ["fmi2SerializedFMUstateSize", "buffer"], f" ({short} of {size.value} bytes)")


def _blob(T: Trial, inst: Instance) -> bytes:
    state = _state_of(T.ok(inst.get_state()))
    data: bytes = T.ok(inst.serialize(state)).value
    T.ok(inst.free_state(state))
    return data


def _m_bad_blob(T: Trial, inst: Instance) -> None:
    good = _blob(T, inst)
    r = T.rng.randrange(9)
    if r == 0:
        data = good[: T.rng.randint(0, 39)]
    elif r == 1:
        data = good[: T.rng.randint(40, len(good) - 1)]
    elif r == 2:
        data = good + bytes(T.rng.randint(1, 9))
    elif r == 3:
        data = bytes(T.rng.getrandbits(8) for _ in range(T.rng.randint(1, 300)))
    elif r == 4:  # a header field changed: version, instance state or payload length
        off = T.rng.choice((8, 12, 16, 24, 32))
        data = (
            good[:off] + struct.pack("<I", T.rng.choice((0, 2, 7, 99, 2**32 - 1))) + good[off + 4 :]
        )
    else:  # bits flipped in the model's bytes
        b = bytearray(good)
        for _ in range(T.rng.randint(1, 8)):
            k = T.rng.randrange(40, len(b))
            b[k] ^= 1 << T.rng.randrange(8)
        data = bytes(b)
    _try_blob(T, inst, data, ["serialized", "FMU state", "state"])


def _try_blob(T: Trial, inst: Instance, data: bytes, names: list[str]) -> None:
    """Deserialize and set `data`: each may be refused (naming the state), or work; what
    follows must then be finite or refused."""
    call = T.allowed(inst.deserialize(data), names)
    if not call.ok:
        T.recover(inst)
        return
    state = _state_of(call)
    set_call = T.allowed(inst.set_state(state), [*names, *T.all_names(inst.fmu)])
    if not set_call.ok:
        T.recover(inst)
        return
    last = inst.last_time()
    if last.ok:
        inst.time = last.value
    out = T.allowed(inst.get_real(inst.fmu.output_vrs), T.all_names(inst.fmu))
    T.verdict.finite(out, [o["name"] for o in inst.fmu.outputs], " (after setting a corrupt state)")
    # A state whose model was not initialised refuses the step as a step before
    # fmi2ExitInitializationMode.
    step = T.allowed(
        inst.do_step(inst.time, 0.01), [*T.all_names(inst.fmu), "fmi2ExitInitializationMode"]
    )
    if step.ok:
        T.outputs(inst, " (a step from a corrupt state)")
    T.recover(inst)


_SEMANTIC = (
    "time_text", "time_nan", "time_huge", "strings_short", "strings_number", "initialized_flip",
    "no_core", "reals_nan", "reals_short", "reals_int", "ints_huge", "rates_nan", "core_nan",
    "core_shape", "core_times", "drop_meta", "meta_list", "extra",
)  # fmt: skip


def _m_semantic_blob(T: Trial, inst: Instance) -> None:
    """A readable serialized state whose content is wrong (what a bit flip cannot make)."""
    good = _blob(T, inst)
    header, payload = good[:40], good[40:]
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays["__meta__"].tobytes().decode())
    what = T.rng.choice(_SEMANTIC)
    cores = [k for k in arrays if k.startswith("a_core_")]
    if what == "time_text":
        meta["time"] = "soon"
    elif what == "time_nan":
        meta["time"] = math.nan
    elif what == "time_huge":
        meta["time"] = 1e300
    elif what == "strings_short":
        meta["strings"] = meta["strings"][:-1]
    elif what == "strings_number":
        meta["strings"] = 5
    elif what == "initialized_flip":
        meta["initialized"] = not meta["initialized"]
    elif what == "no_core":
        for k in cores:
            del arrays[k]
    elif what == "reals_nan":
        a = arrays["a_reals"].copy()
        a[T.rng.randrange(a.size)] = math.nan
        arrays["a_reals"] = a
    elif what == "reals_short":
        arrays["a_reals"] = arrays["a_reals"][:-1]
    elif what == "reals_int":
        arrays["a_reals"] = arrays["a_reals"].astype(np.int64)
    elif what == "ints_huge":
        a = arrays["a_ints"].copy()
        a[T.rng.randrange(a.size)] = 2**62
        arrays["a_ints"] = a
    elif what == "rates_nan":
        arrays["a_rates"] = np.full_like(arrays["a_rates"], math.nan)
    elif what == "core_nan" and cores:
        k = T.rng.choice(cores)
        if arrays[k].dtype.kind == "f" and arrays[k].size:
            a = arrays[k].copy()
            a.flat[T.rng.randrange(a.size)] = math.nan
            arrays[k] = a
    elif what == "core_shape" and cores:
        k = T.rng.choice(cores)
        arrays[k] = np.zeros((3, 3, 3))
    elif what == "core_times" and "a_core_times" in arrays:
        arrays["a_core_times"] = arrays["a_core_times"][::-1].copy()
    elif what == "drop_meta":
        del arrays["__meta__"]
    elif what == "meta_list":
        meta = [1, 2, 3]
    elif what == "extra":
        arrays["a_extra"] = np.arange(5)
    if "__meta__" in arrays:
        arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    body = buf.getvalue()
    data = header[:32] + struct.pack("<Q", len(body)) + body
    _try_blob(T, inst, data, ["state", "serialized", "FMU state"])


def _m_peer_blob(T: Trial, inst: Instance) -> None:
    """A state serialized by the other FMU."""
    other = T.started(fmu=T.peers[_other(T)])
    data = _blob(T, other)
    _try_blob(T, inst, data, ["state", "serialized", "FMU state"])


def _m_after_free(T: Trial, inst: Instance) -> None:
    _after_free(T, inst)


def _m_state_across_reset(T: Trial, inst: Instance) -> None:
    state = _state_of(T.ok(inst.get_state()))
    t = inst.time
    now = T.snapshot(inst)
    T.ok(inst.reset())
    T.ok(inst.set_state(state), " (a state taken before fmi2Reset)")
    inst.time = t
    if T.snapshot(inst) != now:
        T.verdict.mismatch("a state taken before fmi2Reset does not restore its values after it")
    T.step(inst, T.plan(1)[0])


def _m_no_logger(T: Trial, inst: Instance) -> None:
    """An instance whose host gave no logger: errors still end in fmi2Error, nothing crashes."""
    quiet = T.new(name="quiet")
    quiet.callbacks.logger = type(quiet.callbacks.logger)()  # NULL
    fmu = quiet.fmu
    c = quiet.slave.fmi2Instantiate(
        b"quiet", 1, fmu.guid.encode(), fmu.uri.encode(), byref(quiet.callbacks), 0, 1
    )
    T.verdict.calls += 1
    if not c:
        T.verdict.violation("fmi2Instantiate failed without a logger")
        return
    quiet.component = quiet.slave.component = c
    bad = (c_uint * 1)(fmu.info["n_vr"] + 3)
    for call in (
        quiet.raw("GetReal", c, bad, 1, (c_double * 1)()),
        quiet.raw("DoStep", c, 0.0, math.nan, 1),
        quiet.raw("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0),
    ):
        _dead(T, call, " (no logger)")
    T.ok(quiet.raw("Reset", c))


def _m_bad_instantiate(T: Trial, inst: Instance) -> None:
    fmu = inst.fmu
    probe = T.new(name="probe")
    guid, uri = fmu.guid.encode(), fmu.uri.encode()
    name: bytes | None = b"probe"
    kind = 1
    r = T.rng.randrange(9)
    location: bytes | None = uri
    if r == 0:
        kind = 0  # fmi2ModelExchange
    elif r == 1:
        location = b"http://example.com/resources"
    elif r == 2:
        location = b"relative/resources"
    elif r == 3:
        location = b"file:///nonexistent/resources"
    elif r == 4:
        location = b"file://remotehost" + uri[7:]
    elif r == 5:
        location = uri + b"%zz"
    elif r == 6:
        location = None
    elif r == 7:
        name = None
    else:
        guid = None  # type: ignore[assignment]
    c = probe.slave.fmi2Instantiate(name, kind, guid, location, byref(probe.callbacks), 0, 0)
    T.verdict.calls += 1
    if c:
        probe.component = c
        T.verdict.violation(f"fmi2Instantiate accepted a bad argument (case {r})")
        return
    if not any(m.status >= ERROR for m in probe.log):
        T.verdict.violation(f"fmi2Instantiate returned NULL without a message (case {r})")
    T.verdict.raise_to("refused", f"fmi2Instantiate case {r}")
    probe.unload()


_MISUSE: tuple[Callable[[Trial, Instance], None], ...] = (
    _m_double_free_state, _m_freed_state, _m_foreign_state, _m_garbage_state, _m_null_pointers,
    _m_set_string_null, _m_overwrite_state, _m_small_buffer, _m_bad_blob, _m_bad_blob,
    _m_semantic_blob, _m_semantic_blob, _m_peer_blob, _m_state_across_reset, _m_no_logger,
    _m_bad_instantiate, _m_after_free, _m_foreign_instance,
)  # fmt: skip


def kind_misuse(T: Trial) -> None:
    inst = T.started()
    T.run(inst, T.plan(T.rng.randint(0, 2)))
    cases = T.rng.sample(_MISUSE, 3)
    for case in cases:
        if inst.freed:
            break
        case(T, inst)
        if not inst.freed:
            # whatever the case left (an error or not): a reset must give a working instance
            T.ok(inst.reset(), f" (fmi2Reset after {case.__name__[3:]})")
            T.init(inst)


# -- vr --------------------------------------------------------------------------------------------
def kind_vr(T: Trial) -> None:
    fmu = T.fmu
    inst, state, t_state, plan, expected = _prepared(T, T.rng.randint(0, 2))
    n = fmu.info["n_vr"]
    bad = T.rng.choice((n, n + 1, n + T.rng.randint(2, 10**6), 2**31 - 1, 2**31, 2**32 - 1))
    real = T.rng.choice(fmu.reals)
    other = T.rng.choice(fmu.integers + fmu.strings)
    name_of = {v: fmu.by_vr[v]["name"] for v in fmu.by_vr}
    r = T.rng.randrange(12)
    ref = f"value reference {bad}"
    if r == 0:
        T.refused(inst.get_real([bad]), [ref])
    elif r == 1:
        T.refused(inst.get_real([*fmu.output_vrs[:3], bad]), [ref])
    elif r == 2:
        T.refused(inst.get_real([other]), [name_of[other]])
    elif r == 3:
        T.refused(inst.get_integer([real]), [name_of[real]])
    elif r == 4:
        T.refused(inst.get_string([real]), [name_of[real]])
    elif r == 5:
        vr = T.rng.choice(fmu.reals + fmu.integers + fmu.strings)
        T.refused(inst.get_boolean([vr]), [name_of[vr]])
    elif r == 6:
        out = T.rng.choice(fmu.output_vrs)
        T.refused(inst.set_real([out], [1.0]), [name_of[out]])
    elif r == 7:
        T.refused(inst.set_real([bad], [1.0]), [ref])
    elif r == 8:
        T.refused(inst.set_integer([real], [1]), [name_of[real]])
    elif r == 9:
        T.ok(inst.get_real([]))
        T.ok(inst.set_real([], []))
    else:
        vrs = fmu.reals * 3
        T.rng.shuffle(vrs)
        got = T.ok(inst.get_real(vrs)).value
        seen: dict[int, float] = {}
        for vr, x in zip(vrs, got, strict=True):
            if vr in seen and struct.pack("<d", seen[vr]) != struct.pack("<d", x):
                T.verdict.violation(f"fmi2GetReal gave {name_of[vr]} two values in one call")
            seen[vr] = x
        if r == 11:  # duplicates in a set: the last one holds
            u = fmu.input_vrs[0]
            T.ok(inst.set_real([u, u], [0.25, 0.5]))
            if T.ok(inst.get_real([u])).value != [0.5]:
                T.verdict.violation(
                    f"fmi2SetReal of {name_of[u]} twice in one call did not keep the last value"
                )
    T.recover(inst, state, t_state, plan, expected)


KINDS: dict[str, Callable[[Trial], None]] = {
    "param": kind_param,
    "combo": kind_combo,
    "input": kind_input,
    "derivative": kind_derivative,
    "step": kind_step,
    "comm": kind_comm,
    "sequence": kind_sequence,
    "state": kind_state,
    "string": kind_string,
    "misuse": kind_misuse,
    "vr": kind_vr,
}
