"""The FMU semantics in plain Python: a variable table per model, and a model runtime that holds
the values by value reference and drives a numerics core.

Each FMU declares its interface once, as a tuple of `Var` (name, causality, type, shape, unit,
description, direct dependencies, input derivatives, the parameter spec). Everything else is
derived from that table: the value references (`Layout`), the pythonfmu variables and the
modelDescription (fmus/common/slave.py), the in-process adapter of the direct engine, the
recorder's columns, the connections' checks and the README tables.

`Model` answers FMI-like calls on whole blocks of value references with numpy arrays (no
per-element Python calls) and raises ConfigError / InputError with a message naming the
variable; the FMU glue turns those into logged fmi2Error, the direct engine into CoSimError.
It imports numpy and the standard library only.
"""

from __future__ import annotations

import contextvars
import itertools
import json
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

from fmus.common import names
from fmus.common.errors import ConfigError, InputError, all_finite
from fmus.common.params import CODE_SUFFIX, code_spec

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping, Sequence

    from fmus.common.params import ParamSpec

TYPES = ("Real", "Integer", "Boolean", "String")

_T = TypeVar("_T")
_UINT32 = np.dtype(np.uint32)

#: numpy 2 keeps its floating-point error state in a context variable, so a model can run its
#: numerics in a context of its own where overflow and invalid are ignored, set once, instead
#: of entering np.errstate (a Python object, its state made anew) in every call. numpy 1 keeps
#: it per thread: there a context would not hold it, and every call enters np.errstate.
_ERRSTATE_IN_CONTEXT = int(np.__version__.split(".")[0]) >= 2


def _quiet_context() -> contextvars.Context | None:
    """A copy of the current context with numpy's overflow and invalid warnings off (the model
    reports a non-finite output itself), the rest at numpy's defaults; None on numpy 1."""
    if not _ERRSTATE_IN_CONTEXT:
        return None
    ctx = contextvars.copy_context()
    ctx.run(np.seterr, divide="warn", over="ignore", under="ignore", invalid="ignore")
    return ctx


#: An FMU exported for one case carries its parameters here (resources/): they are that FMU's
#: defaults, so a tool that sets no parameter still runs the case.
PARAMETERS_FILE = "dps_parameters.json"
CAUSALITIES = ("parameter", "input", "output", "local")


@dataclass(frozen=True)
class Dep:
    """A direct dependency of an output on an input: the input's element with the same index
    (`same`) or every element of the input (`all`)."""

    input: str
    mode: str = "same"


@dataclass(frozen=True)
class Var:
    """One variable of a model's interface: a scalar, or an array of `shape` (size names)."""

    name: str
    causality: str
    description: str
    unit: str = ""
    type: str = "Real"
    shape: tuple[str, ...] = ()
    depends: tuple[Dep, ...] = ()
    #: inputs: accepts its first time derivative (fmi2SetRealInputDerivatives)
    derivative: bool = False
    #: parameters: the spec with the default and the bounds
    spec: ParamSpec | None = None
    #: inputs: the start value of every element, or a function of the sizes giving them all
    start: float | Callable[[Mapping[str, int]], Sequence[float]] = 0.0
    #: the README's meaning column (Markdown); the description when empty
    doc: str = ""
    #: the README's unit when it is not an FMI unit (e.g. "m·[w]", [w] the unit of w)
    doc_unit: str = ""

    def __post_init__(self) -> None:
        if self.causality not in CAUSALITIES or self.type not in TYPES:
            raise ValueError(f"{self.name}: bad causality {self.causality!r} or type {self.type!r}")
        if self.causality == "parameter" and self.spec is None:
            raise ValueError(f"parameter {self.name} has no spec")

    @property
    def variability(self) -> str:
        """fixed for parameters, discrete for Integer locals, continuous for Real signals."""
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    def element_description(self, index: tuple[int, ...]) -> str:
        """The description of one element, {i} and {j} filled in (1-based)."""
        i = index[0] if index else ""
        j = index[1] if len(index) > 1 else ""
        return self.description.format(i=i, j=j)


def param(spec: ParamSpec) -> Var:
    """The parameter variable of a spec (its type from the default)."""
    kind = {float: "Real", int: "Integer", str: "String", bool: "Boolean"}[spec.kind]
    return Var(
        spec.name,
        "parameter",
        spec.description,
        unit=spec.unit,
        type=kind,
        shape=spec.shape,
        spec=spec,
        doc=spec.doc,
    )


def params(specs: Iterable[ParamSpec]) -> tuple[Var, ...]:
    """The parameter variables of specs, each choice followed by its Integer twin (code_spec)."""
    out: list[Var] = []
    for spec in specs:
        out.append(param(spec))
        if spec.choices:
            out.append(param(code_spec(spec)))
    return tuple(out)


@dataclass(frozen=True)
class Element:
    """One scalar variable of an expanded table: its FMI name, value reference and slot (its
    position in the store of its type)."""

    name: str
    var: Var
    index: tuple[int, ...]
    vr: int
    slot: int


@dataclass(frozen=True)
class Layout:
    """A table expanded for concrete sizes: every element with its value reference, in table
    order (the value references are 0, 1, 2, …, the order pythonfmu registers them in)."""

    variables: tuple[Var, ...]
    sizes: Mapping[str, int]
    elements: tuple[Element, ...]
    by_name: Mapping[str, Element]
    #: base name → (type, slice of slots)
    blocks: Mapping[str, tuple[str, slice]]
    #: number of elements of each type
    counts: Mapping[str, int]
    #: per value reference: type index (TYPES), slot, causality index (CAUSALITIES)
    vr_type: np.ndarray = field(repr=False)
    vr_slot: np.ndarray = field(repr=False)
    vr_causality: np.ndarray = field(repr=False)

    @classmethod
    def of(cls, variables: Sequence[Var], sizes: Mapping[str, int]) -> Layout:
        """Expand `variables` for `sizes` ({"n": 2, "K": 101})."""
        elements: list[Element] = []
        counts = dict.fromkeys(TYPES, 0)
        blocks: dict[str, tuple[str, slice]] = {}
        seen: set[str] = set()
        for var in variables:
            if var.name in seen:
                raise ValueError(f"variable {var.name!r} is declared twice")
            seen.add(var.name)
            shape = tuple(sizes[s] for s in var.shape)
            first = counts[var.type]
            for name in names.elements(var.name, shape):
                _, index = names.split(name)
                elements.append(Element(name, var, index, len(elements), counts[var.type]))
                counts[var.type] += 1
            blocks[var.name] = (var.type, slice(first, counts[var.type]))
        return cls(
            variables=tuple(variables),
            sizes=dict(sizes),
            elements=tuple(elements),
            by_name={e.name: e for e in elements},
            blocks=blocks,
            counts=counts,
            vr_type=np.array([TYPES.index(e.var.type) for e in elements], dtype=np.int64),
            vr_slot=np.array([e.slot for e in elements], dtype=np.int64),
            vr_causality=np.array(
                [CAUSALITIES.index(e.var.causality) for e in elements], dtype=np.int64
            ),
        )

    def var(self, base: str) -> Var:
        """The variable named `base`."""
        return next(v for v in self.variables if v.name == base)

    def vrs(self, element_names: Iterable[str]) -> np.ndarray:
        """The value references of element names; InputError naming an unknown one."""
        try:
            return np.array([self.by_name[n].vr for n in element_names], dtype=np.int64)
        except KeyError as exc:
            raise InputError(str(exc.args[0]), "is not a variable of this model") from None

    def names_of(self, causality: str, type_: str | None = None) -> tuple[str, ...]:
        """Element names of one causality (and type), in value-reference order."""
        return tuple(
            e.name
            for e in self.elements
            if e.var.causality == causality and (type_ is None or e.var.type == type_)
        )

    def dependencies(self, element: Element) -> tuple[str, ...]:
        """The input elements an output element depends on directly, in value-reference order."""
        out: list[str] = []
        for dep in element.var.depends:
            var = self.var(dep.input)
            if dep.mode == "same":
                out.append(names.element(var.name, element.index))
            else:
                out.extend(names.elements(var.name, tuple(self.sizes[s] for s in var.shape)))
        return tuple(sorted(out, key=lambda n: self.by_name[n].vr))

    def initial_dependencies(self, element: Element) -> tuple[str, ...]:
        """What an output depends on in initialisation: its direct input dependencies and the
        model's parameters (all of them: a superset, never fewer than the true ones)."""
        params = [e.name for e in self.elements if e.var.causality == "parameter"]
        both = {*self.dependencies(element), *params}
        return tuple(sorted(both, key=lambda n: self.by_name[n].vr))


_REAL, _INT, _BOOL, _STR = range(4)
_PARAM, _INPUT, _OUTPUT, _LOCAL = range(4)


@dataclass
class _Access:
    """What a block of value references touches (cached per block)."""

    slots: np.ndarray
    outputs: bool
    #: the first output and the first parameter in the block (for the refusals), or None
    first_output: str | None = None
    first_parameter: str | None = None
    #: the bases that are inputs, and whether one of them feeds an output through
    inputs: frozenset[str] = frozenset()
    feedthrough: bool = False
    #: choices or choice codes in the block (they set each other)
    choices: frozenset[str] = frozenset()
    #: the first element in the block that accepts no input derivative, or None
    no_rate: str | None = None


class Model(ABC):
    """The runtime of one model instance: the values of every variable by value reference, and
    the core that the step advances.

    Subclasses declare `variables` (the table) and implement `make_core`, `compute_outputs`
    and `advance`; they may react to new inputs (`inputs_changed`) and keep extra state.
    """

    #: short name ("plant", "agents")
    kind: ClassVar[str]
    #: one line for the modelDescription
    summary: ClassVar[str]
    #: the variable table
    variables: ClassVar[tuple[Var, ...]]
    #: input bases whose new values change the outputs before the next step (feedthrough)
    feedthrough: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, sizes: Mapping[str, int], resources: Path | None = None) -> None:
        self.sizes = dict(sizes)
        self.layout = Layout.of(self.variables, self.sizes)
        self.resources = resources
        c = self.layout.counts
        self.reals = np.zeros(c["Real"])
        self.ints = np.zeros(c["Integer"], dtype=np.int64)
        self.bools = np.zeros(c["Boolean"], dtype=bool)
        self.strings: list[str] = [""] * c["String"]
        #: first time derivatives of the Real inputs that accept them (zero after every step)
        self.rates = np.zeros(c["Real"])
        self._accepts_rate = np.zeros(c["Real"], dtype=bool)
        #: the views `rate_block` returns, made once
        self._rate_views: dict[str, np.ndarray] = {}
        for var in self.variables:
            if var.causality == "input" and var.derivative:
                sl = self.layout.blocks[var.name][1]
                self._accepts_rate[sl] = True
                shape = tuple(self.sizes[d] for d in var.shape)
                self._rate_views[var.name] = self.rates[sl].reshape(shape)
        self.start_time = 0.0
        #: the time the last step ended (the next one starts there)
        self.time = 0.0
        self.initialized = False
        self.core: Any = None
        #: messages for the host at warning level, drained by the adapter after each call
        self.warnings: list[str] = []
        self._fresh = False
        #: where the numerics run (`quietly`); entered while one of this model's calls runs
        self._quiet = _quiet_context()
        self._quiet_entered = False
        #: the step sizes whose limits were checked, each with the core they were checked for
        self._limits_checked: dict[float, Any] = {}
        self._access: dict[tuple[int, str, bytes], _Access] = {}
        #: choice codes set after their names (their errors are reported first)
        self._codes_set_last: set[str] = set()
        self._vars = {v.name: v for v in self.variables}
        self._stores: dict[str, Any] = {
            "Real": self.reals,
            "Integer": self.ints,
            "Boolean": self.bools,
            "String": self.strings,
        }
        # The views `block` returns, made once: numbers as views into their store.
        self._views: dict[str, Any] = {}
        self._rows: dict[tuple[tuple[str, ...], bool], np.ndarray] = {}
        for var in self.variables:
            kind, sl = self.layout.blocks[var.name]
            if kind != "String" and var.shape:
                shape = tuple(self.sizes[d] for d in var.shape)
                self._views[var.name] = self._stores[kind][sl].reshape(shape)
        outs = [
            e for e in self.layout.elements if e.var.causality == "output" and e.var.type == "Real"
        ]
        ins = [
            e for e in self.layout.elements if e.var.causality == "input" and e.var.type == "Real"
        ]
        self._output_slots = np.array([e.slot for e in outs], dtype=np.int64)
        # The outputs as one view where their slots are consecutive (the finiteness check
        # reads it without gathering them).
        lo = int(self._output_slots.min()) if outs else 0
        consecutive = np.array_equal(self._output_slots, np.arange(lo, lo + len(outs)))
        self._output_values = self.reals[lo : lo + len(outs)] if consecutive else None
        self._output_slices = {
            v.name: self.layout.blocks[v.name][1] for v in self.variables if v.causality == "output"
        }
        self._output_names = [e.name for e in outs]
        self._field_slices: dict[tuple[str, ...], list[slice]] = {}
        self._input_slots = np.array([e.slot for e in ins], dtype=np.int64)
        self._input_names = [e.name for e in ins]
        params = [e for e in self.layout.elements if e.var.causality == "parameter"]
        self._param_slots = {
            kind: np.array([e.slot for e in params if e.var.type == kind], dtype=np.int64)
            for kind in TYPES
        }
        #: the parameters the core was built with (a state restored with the same ones keeps it)
        self._core_key: tuple[Any, ...] | None = None
        # the Real parameters (what an overflow may be blamed on)
        self._parameter_slots = self._param_slots["Real"]
        self._parameter_names = [e.name for e in params if e.var.type == "Real"]
        self._set_defaults()
        #: the usual size of each Real input and parameter (its default, at least 1): what an
        #: overflow is blamed on is the value farthest above it
        with np.errstate(invalid="ignore"):
            self._usual = np.maximum(1.0, np.abs(self.reals))
        self._case_defaults()

    # -- values ---------------------------------------------------------------------------------
    def _set_defaults(self) -> None:
        for var in self.variables:
            kind, block = self.layout.blocks[var.name]
            if var.causality == "parameter":
                assert var.spec is not None
                values = np.ravel(np.asarray(var.spec.default_array(self.sizes), dtype=object))
                self._store(kind)[block] = (
                    list(values) if kind == "String" else values.astype(_DTYPES[kind])
                )
            elif var.causality == "input":
                self.reals[block] = var.start(self.sizes) if callable(var.start) else var.start

    def _case_defaults(self) -> None:
        """Take the defaults of an FMU exported for one case (PARAMETERS_FILE in resources)."""
        path = None if self.resources is None else Path(self.resources) / PARAMETERS_FILE
        if path is None or not path.is_file():
            return
        try:
            document = json.loads(path.read_text(encoding="utf-8"))
            values = dict(document["parameters"])
            inputs = {str(k): float(v) for k, v in dict(document.get("inputs", {})).items()}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(PARAMETERS_FILE, f"cannot be read: {exc}") from None
        self.set_parameters(values)
        # The case's consistent t0 inputs, for hosts that step before they set any input.
        for name, value in inputs.items():
            e = self.layout.by_name.get(name)
            if e is None or e.var.causality != "input":
                raise ConfigError(f"{PARAMETERS_FILE}: {name}", "is not an input of this model")
            self.set_real(np.array([e.vr]), [value])

    def _store(self, kind: str) -> Any:
        return self._stores[kind]

    def block(self, base: str) -> Any:
        """The values of variable `base`: a view into the store for numbers (shape as declared),
        a list for strings, a Python scalar for scalars."""
        view = self._views.get(base)
        if view is not None:
            return view
        kind, sl = self.layout.blocks[base]
        var = self._vars[base]
        if kind == "String":
            values = self.strings[sl]
            return values[0] if not var.shape else values
        view = self._store(kind)[sl]
        if not var.shape:
            return view[0].item()
        return view.reshape(tuple(self.sizes[s] for s in var.shape))

    def rate_block(self, base: str) -> np.ndarray:
        """The input derivatives of input `base` (one that accepts them): a view into the
        store, shaped as declared (zero unless set for the coming step)."""
        return self._rate_views[base]

    def rows(self, bases: tuple[str, ...], rates: bool = False) -> np.ndarray:
        """The Real variables `bases`, consecutive in the store and of one size, as the rows of
        one (k, size) view of the values (of the input derivatives with `rates`): one check of
        it covers them all. Made once per call site's bases."""
        key = (bases, rates)
        view = self._rows.get(key)
        if view is None:
            blocks = [self.layout.blocks[b] for b in bases]
            slices = [sl for _, sl in blocks]
            if (
                any(kind != "Real" for kind, _ in blocks)
                or any(a.stop != b.start for a, b in itertools.pairwise(slices))
                or len({sl.stop - sl.start for sl in slices}) != 1
            ):
                raise ValueError(f"{', '.join(bases)} are not consecutive Real blocks of one size")
            store = self.rates if rates else self.reals
            view = store[slices[0].start : slices[-1].stop].reshape(len(bases), -1)
            self._rows[key] = view
        return view

    def parameters(self) -> dict[str, Any]:
        """Every parameter element by FMI name, as Python scalars."""
        out: dict[str, Any] = {}
        for e in self.layout.elements:
            if e.var.causality == "parameter":
                out[e.name] = self._element_value(e)
        return out

    def _element_value(self, e: Element) -> Any:
        if e.var.type == "String":
            return self.strings[e.slot]
        return self._store(e.var.type)[e.slot].item()

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Set parameters by FMI name (as a host would, one typed call per type)."""
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            e = self.layout.by_name.get(name)
            if e is None or e.var.causality != "parameter":
                raise ConfigError(name, "is not a parameter of this model")
            refs, vals = by_type.setdefault(e.var.type, ([], []))
            refs.append(e.vr)
            vals.append(value)
        for kind in TYPES:  # FmuSlave's order: a String choice set with its code wins
            if kind not in by_type:
                continue
            refs, vals = by_type[kind]
            vr = np.array(refs)
            if kind == "Real":
                self.set_real(vr, [float(v) for v in vals])
            elif kind == "Integer":
                self.set_integer(vr, [int(v) for v in vals])
            elif kind == "Boolean":
                self.set_boolean(vr, [bool(v) for v in vals])
            else:
                self.set_string(vr, [str(v) for v in vals])

    # -- block access by value reference ------------------------------------------------------
    def _resolve(self, vrs: Any, type_index: int) -> _Access:
        # The runtime passes memoryviews of the host's arrays, or its own uint32 buffers: their
        # bytes are the key as they are, tagged with the item format (so 2 uint32 never read
        # as 1 int64; a buffer and a view of the same references share the key).
        key: tuple[int, str, bytes] | None = None
        if type(vrs) is np.ndarray and vrs.dtype == _UINT32 and vrs.ndim == 1:
            key = (type_index, "I", vrs.tobytes())
        elif isinstance(vrs, memoryview):
            key = (type_index, vrs.format, vrs.tobytes())
        if key is not None:
            hit = self._access.get(key)
            if hit is not None:
                return hit
        arr = np.asarray(vrs, dtype=np.int64)
        if key is None:
            key = (type_index, "q", arr.tobytes())
            hit = self._access.get(key)
            if hit is not None:
                return hit
        layout = self.layout
        bad = (arr < 0) | (arr >= len(layout.elements))
        if bad.any():
            raise InputError(
                f"value reference {int(arr[bad][0])}",
                f"does not exist (this FMU's are 0..{len(layout.elements) - 1})",
            )
        wrong = layout.vr_type[arr] != type_index
        if wrong.any():
            e = layout.elements[int(arr[wrong][0])]
            raise InputError(e.name, f"is a {e.var.type} variable, not {TYPES[type_index]}")
        slots = layout.vr_slot[arr]
        elements = [layout.elements[int(v)] for v in arr]
        bases = frozenset(e.var.name for e in elements)
        causes = layout.vr_causality[arr]
        outs = [e.name for e in elements if e.var.causality == "output"]
        pars = [e.name for e in elements if e.var.causality == "parameter"]
        inputs = frozenset(e.var.name for e in elements if e.var.causality == "input")
        choices = frozenset(
            b
            for b in bases
            if (self._vars[b].spec is not None and self._vars[b].spec.choices)  # type: ignore[union-attr]
            or (b.endswith(CODE_SUFFIX) and b[: -len(CODE_SUFFIX)] in self._vars)
        )
        hit = _Access(
            slots,
            bool((causes == _OUTPUT).any()),
            outs[0] if outs else None,
            pars[0] if pars else None,
            inputs,
            bool(inputs & self.feedthrough),
            choices,
            next(
                (
                    e.name
                    for e, ok in zip(elements, self._accepts_rate[slots], strict=True)
                    if not ok
                ),
                None,
            ),
        )
        if len(self._access) >= 256:  # the oldest goes: one-off keys never crowd out the hot ones
            self._access.pop(next(iter(self._access)))
        self._access[key] = hit
        return hit

    def _check_settable(self, access: _Access) -> None:
        if access.first_output is not None:
            raise InputError(access.first_output, "is an output and cannot be set")
        if self.initialized and access.first_parameter is not None:
            raise ConfigError(
                access.first_parameter,
                "is a fixed parameter and cannot change after initialisation",
            )

    def _sync_choices(self, bases: frozenset[str]) -> None:
        """A choice and its code always read the same: the one just set sets the other."""
        for base in bases:
            var = self._vars[base]
            if var.spec is None:
                continue
            if var.spec.choices:
                name, code = base, base + CODE_SUFFIX
                self._codes_set_last.discard(code)
                text = self.block(name)
                if text in var.spec.choices:
                    self.ints[self.layout.blocks[code][1]] = var.spec.choices.index(text) + 1
                else:  # refused at initialisation, by the choice's own check
                    self.ints[self.layout.blocks[code][1]] = 0
            elif base.endswith(CODE_SUFFIX) and base[: -len(CODE_SUFFIX)] in self.layout.blocks:
                choice = self._vars[base[: -len(CODE_SUFFIX)]].spec
                assert choice is not None
                self._codes_set_last.add(base)
                k = int(self.block(base))
                slot = self.layout.blocks[choice.name][1].start
                # An unknown code keeps its number; the code's own check refuses it at
                # initialisation, and the choice then reads "" (no name for it).
                self.strings[slot] = choice.choices[k - 1] if 1 <= k <= len(choice.choices) else ""

    def _after_set(self, access: _Access) -> None:
        if access.choices:
            self._sync_choices(access.choices)
        if access.first_parameter is not None:
            self.core = None
            self._fresh = False
        if access.inputs:
            self.inputs_changed(access.inputs)
            if access.feedthrough:
                self._fresh = False

    def _set(self, vrs: Any, values: Any, type_index: int) -> None:
        access = self._resolve(vrs, type_index)
        self._check_settable(access)
        if type_index == _STR:
            for slot, v in zip(access.slots, values, strict=True):
                self.strings[int(slot)] = str(v)
        else:
            self._store(TYPES[type_index])[access.slots] = values
        self._after_set(access)

    def get_real(self, vrs: Any) -> np.ndarray:
        """Real values at the value references `vrs` (outputs refreshed first if stale)."""
        access = self._resolve(vrs, _REAL)
        if access.outputs and not self._fresh:
            self.refresh()
        return self.reals[access.slots]

    def get_real_into(self, vrs: Any, out: np.ndarray) -> None:
        """`get_real` written into `out` (no new array)."""
        access = self._resolve(vrs, _REAL)
        if access.outputs and not self._fresh:
            self.refresh()
        # The method, not np.take: its wrapper costs more than the copy. The slots were
        # checked when resolved, so 'clip' (which skips the bounds pass) changes nothing.
        self.reals.take(access.slots, out=out, mode="clip")

    def set_real(self, vrs: Any, values: Any) -> None:
        """Set Real parameters or inputs (`_set` for Reals, in one frame: called every step)."""
        access = self._resolve(vrs, _REAL)
        self._check_settable(access)
        self.reals[access.slots] = values
        self._after_set(access)

    def set_real_input_derivatives(self, vrs: Any, values: Any) -> None:
        """First time derivatives of Real inputs, for the next step only."""
        access = self._resolve(vrs, _REAL)
        if access.no_rate is not None:
            raise InputError(
                access.no_rate, "cannot be interpolated: no input derivative is accepted"
            )
        self.rates[access.slots] = values

    def get_integer(self, vrs: Any) -> np.ndarray:
        """Integer values."""
        return self.ints[self._resolve(vrs, _INT).slots]

    def set_integer(self, vrs: Any, values: Any) -> None:
        """Set Integer parameters or locals."""
        self._set(vrs, values, _INT)

    def get_boolean(self, vrs: Any) -> np.ndarray:
        """Boolean values."""
        return self.bools[self._resolve(vrs, _BOOL).slots]

    def set_boolean(self, vrs: Any, values: Any) -> None:
        """Set Boolean parameters."""
        self._set(vrs, values, _BOOL)

    def get_string(self, vrs: Any) -> list[str]:
        """String values."""
        return [self.strings[int(s)] for s in self._resolve(vrs, _STR).slots]

    def set_string(self, vrs: Any, values: Sequence[str]) -> None:
        """Set String parameters."""
        self._set(vrs, values, _STR)

    # -- life cycle ----------------------------------------------------------------------------
    def setup(self, start_time: float) -> None:
        """fmi2SetupExperiment: the start time t0 [s], which must be finite."""
        t0 = float(start_time)
        if not math.isfinite(t0):
            raise InputError("startTime", f"= {t0} is not finite; an experiment starts at a time")
        self.start_time = t0

    def check_parameters(self) -> None:
        """Every parameter against its own spec, whether the active options use it or not. A
        code set out of range leaves its choice without a name: the code is reported."""
        codes_first = [self.layout.by_name[n] for n in self._codes_set_last]
        for e in codes_first + list(self.layout.elements):
            if e.var.causality == "parameter":
                assert e.var.spec is not None
                e.var.spec.check(self._element_value(e), e.name)

    def ensure_core(self) -> Any:
        """The core, built from the parameters when there is none (e.g. in initialisation).
        An overflow while it is built (a history too large for its transforms) is not printed
        by numpy: the outputs it makes non-finite are reported by `refresh`."""
        if self.core is None:
            self.core = self.quietly(self.make_core)
            self._core_key = self._parameters_key()
            self.core_built()
        return self.core

    def _parameters_key(self) -> tuple[Any, ...]:
        """Every parameter's value, as bytes and strings (equal keys: an equal core)."""
        slots = self._param_slots
        return (
            self.reals[slots["Real"]].tobytes(),
            self.ints[slots["Integer"]].tobytes(),
            self.bools[slots["Boolean"]].tobytes(),
            tuple(self.strings[int(i)] for i in slots["String"]),
        )

    def initialize(self) -> None:
        """fmi2ExitInitializationMode: check every parameter and build the core anew."""
        self.check_parameters()
        self.core = None
        self._fresh = False
        self.ensure_core()
        self.refresh()
        self.time = self.start_time
        self.initialized = True

    def refresh(self) -> None:
        """Compute the outputs from the core and the inputs into the store; InputError naming
        the input that made one of them non-finite (an overflow)."""
        self.quietly(self._refresh)

    def quietly(self, fn: Callable[..., _T], *args: Any) -> _T:
        """fn(*args) with numpy's overflow and invalid warnings off: an overflow is detected and
        reported by the model (`refresh`), not printed by numpy. In the model's own context on
        numpy 2 (the host's error state is never touched); calls within it run as they are."""
        if self._quiet_entered:
            return fn(*args)
        if self._quiet is None:  # numpy 1: the error state is the thread's
            with np.errstate(over="ignore", invalid="ignore"):
                return fn(*args)
        self._quiet_entered = True
        try:
            return self._quiet.run(fn, *args)
        finally:
            self._quiet_entered = False

    def _refresh(self) -> None:
        self.ensure_core()
        reals, out = self.reals, self.compute_outputs()
        # The outputs' slices in the NamedTuple's field order, found once.
        order = self._field_slices.get(out._fields)
        if order is None:
            order = self._field_slices[out._fields] = [self._output_slices[f] for f in out._fields]
        for sl, values in zip(order, out, strict=True):
            reals[sl] = values
        outs = self._output_values
        if not all_finite(reals[self._output_slots] if outs is None else outs):
            self._fresh = False
            raise self._overflow()
        self._fresh = True

    def _overflow(self) -> InputError:
        """The error for outputs that became non-finite. It names the first such output and
        what drove it there: of the inputs, their derivatives, the Real parameters and what a
        model adds (`overflow_suspects`), the value farthest above its usual size (its default,
        at least 1), a non-finite one first."""
        outs = self.reals[self._output_slots]
        bad = self._output_names[int(np.flatnonzero(~np.isfinite(outs))[0])]
        ins, pars = self._input_slots, self._parameter_slots
        suspects = list(self.overflow_suspects())
        names = [
            *self._input_names,
            *(f"d{n}/dt" for n in self._input_names),
            *self._parameter_names,
            *(n for n, _, _ in suspects),
        ]
        if not names:
            return InputError(bad, "became non-finite")
        values = np.concatenate(
            [self.reals[ins], self.rates[ins], self.reals[pars], [v for _, v, _ in suspects]]
        )
        usual = np.concatenate(
            [self._usual[ins], np.ones(ins.size), self._usual[pars], [u for _, _, u in suspects]]
        )
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            score = np.abs(values) / usual  # an infinite limit (R = inf) at its usual: nan
        score = np.where(np.isnan(values), np.inf, np.nan_to_num(score, nan=0.0, posinf=np.inf))
        k = int(np.argmax(score))
        kind = "input" if k < 2 * ins.size else "parameter"
        return InputError(
            names[k],
            f"= {values[k]:g} made {bad} non-finite at t = {self.time:g} s (of the inputs and "
            f"parameters, the {kind} farthest above its usual size {usual[k]:g}: a finite "
            "value that overflows the model)",
        )

    def overflow_suspects(self) -> Iterable[tuple[str, float, float]]:
        """(name, value, usual size) of what else, beyond the inputs and Real parameters, can
        make an output overflow (e.g. a table's values)."""
        return ()

    def internal_steps(self, h: float) -> float:
        """How many internal steps a communication step h takes (the limit applies to it);
        inf when there are too many to count."""
        return 1.0

    def internal_step_rule(self, h: float) -> str:
        """What bounds the internal steps of a step h, for the limit's message."""
        return f"of at most dt_max = {float(self.block('dt_max')):g} s"

    def _check_step(self, t: float, h: float) -> None:
        if not (math.isfinite(h) and h > 0.0):
            raise InputError("communicationStepSize", f"= {h} must be finite and > 0")
        if not math.isfinite(t) or abs(t - self.time) > 1e-9 * max(1.0, abs(t)):
            raise InputError(
                "currentCommunicationPoint",
                f"= {t!r} does not continue from the model's time {self.time!r}: each step "
                "starts where the last one ended",
            )
        if not t + h > t:
            raise InputError(
                "communicationStepSize",
                f"= {h:g} s is below the resolution of the time t = {t!r} s (t + h == t): the "
                "step would not advance time",
            )
        # The limits depend on h and the parameters alone, which are fixed while the core
        # lives: each step size is checked once per core.
        core = self.core
        if core is None or self._limits_checked.get(h) is not core:
            self.check_step_limits(h)
            if core is not None:
                if len(self._limits_checked) >= 16:
                    self._limits_checked.clear()
                self._limits_checked[h] = core

    def check_step_limits(self, h: float) -> None:
        """InputError when a step of h would do more work than the limits allow (called once
        per step size and core)."""
        if "max_internal_steps" in self._vars:
            limit = int(self.block("max_internal_steps"))
            m = self.internal_steps(h)
            if m > limit:
                raise InputError(
                    "communicationStepSize",
                    f"= {h:g} s needs {m:.4g} internal steps {self.internal_step_rule(h)}, more "
                    f"than max_internal_steps = {limit}: take smaller steps or raise the limit",
                )

    def step(self, t: float, h: float) -> None:
        """fmi2DoStep from t to t + h; the input derivatives are used and then cleared."""
        if not self.initialized:
            raise InputError("fmi2DoStep", "called before fmi2ExitInitializationMode")
        t, h = float(t), float(h)
        self._check_step(t, h)
        try:
            self.quietly(self._advance_and_refresh, t, h)
        finally:
            self.rates[:] = 0.0  # FMI: input derivatives hold for one step

    def _advance_and_refresh(self, t: float, h: float) -> None:
        self.advance(t, h)
        self.time = t + h
        self._refresh()  # an output that overflowed ends the step with an error

    # -- FMU state ------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The whole state as JSON-able scalars plus numpy arrays (restorable bit-exactly)."""
        snap = self.core.snapshot() if self.core is not None else {}
        return {
            "meta": {
                "strings": list(self.strings),
                "start_time": self.start_time,
                "time": self.time,
                "initialized": self.initialized,
                "has_core": self.core is not None,
                **self.extra_state(),
            },
            "arrays": {
                "reals": self.reals.copy(),
                "ints": self.ints.copy(),
                "bools": self.bools.copy(),
                "rates": self.rates.copy(),
                **{f"core_{k}": v for k, v in snap.items()},
            },
        }

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Return to a state made by `get_state`, rebuilding the core from its parameters.

        The state may come from the host's bytes (fmi2DeSerializeFMUstate): one this model
        cannot have made is refused with InputError("state", …) saying what is wrong, and a
        refused state, like one whose parameters or core the rebuilt core refuses, changes
        nothing.
        """
        meta, arrays = self._checked_state(state)
        saved = (
            self.reals.copy(),
            self.ints.copy(),
            self.bools.copy(),
            self.rates.copy(),
            list(self.strings),
            (self.start_time, self.time, self.initialized, self.core, self._fresh, self._core_key),
            self.extra_state(),
        )
        # A kept core is restored in place: what it was goes back too if the state is refused.
        core_before = self.core.snapshot() if self.core is not None else None
        try:
            self._restore(meta, arrays)
        except BaseException:
            reals, ints, bools, rates, strings, scalars, extra = saved
            self.reals[:], self.ints[:], self.bools[:], self.rates[:] = reals, ints, bools, rates
            self.strings[:] = strings
            self.start_time, self.time, self.initialized, self.core, self._fresh = scalars[:5]
            self._core_key = scalars[5]
            if self.core is not None and core_before is not None:
                self.core.restore(core_before)
            self.after_restore(extra)
            raise

    def _checked_state(self, state: Any) -> tuple[Mapping[str, Any], Mapping[str, np.ndarray]]:
        """The metadata and arrays of a state, each of the type and shape get_state makes."""

        def bad(what: str) -> InputError:
            return InputError("state", f"is not a state of this model: {what}")

        meta = state.get("meta") if isinstance(state, dict) else None
        arrays = state.get("arrays") if isinstance(state, dict) else None
        if not isinstance(meta, dict) or not isinstance(arrays, dict):
            raise bad("it has no metadata or no arrays")
        counts = self.layout.counts
        for name, kinds, n in (
            ("reals", "f", counts["Real"]),
            ("ints", "iu", counts["Integer"]),
            ("bools", "b", counts["Boolean"]),
            ("rates", "f", counts["Real"]),
        ):
            a = arrays.get(name)
            if not isinstance(a, np.ndarray) or a.dtype.kind not in kinds or a.shape != (n,):
                held = "nothing" if a is None else f"{np.asarray(a).dtype} of shape {np.shape(a)}"
                raise bad(f"its {name} must be {n} values of kind {kinds!r}, not {held}")
        strings = meta.get("strings")
        if not (
            isinstance(strings, list)
            and len(strings) == counts["String"]
            and all(isinstance(x, str) for x in strings)
        ):
            raise bad(
                f"its strings must be a list of {counts['String']} strings, not {strings!r:.80}"
            )
        for key in ("start_time", "time"):
            v = meta.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(f"its {key} = {v!r:.40} is not a finite time")
        for key, value in {"initialized": False, "has_core": False, **self.extra_state()}.items():
            if type(meta.get(key)) is not type(value):
                raise bad(f"its {key} = {meta.get(key)!r:.40} is not a {type(value).__name__}")
        return meta, arrays

    def _restore(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        self.reals[:] = arrays["reals"]
        self.ints[:] = arrays["ints"]
        self.bools[:] = arrays["bools"]
        self.rates[:] = arrays["rates"]
        self.strings[:] = meta["strings"]
        self.start_time = float(meta["start_time"])
        self.time = float(meta["time"])
        self.initialized = meta["initialized"]
        self._fresh = False
        if not meta["has_core"]:
            self.core = None
        else:
            # The core is kept when the parameters are those it was built with: a checkpoint
            # of its own history then rolls back in place (core.restore checks everything
            # before it changes anything, so a refused state leaves the kept core as it was).
            if self.core is None or self._core_key != self._parameters_key():
                self.core = None
                self.ensure_core()
            assert self.core is not None
            prefix = "core_"
            self.core.restore(
                {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
            )
        self.after_restore(meta)

    # -- what each model provides -----------------------------------------------------------------
    @abstractmethod
    def make_core(self) -> Any:
        """Build the numerics core from the parameters (ConfigError names a bad one)."""

    @abstractmethod
    def compute_outputs(self) -> Any:
        """The outputs at the current time and inputs: a NamedTuple whose fields are output
        bases, each with its values."""

    @abstractmethod
    def advance(self, t: float, h: float) -> None:
        """Advance the core from t to t + h with the current inputs and rates."""

    def core_built(self) -> None:  # noqa: B027 (an optional hook)
        """Called after `ensure_core` built a new core."""

    def inputs_changed(self, bases: frozenset[str]) -> None:  # noqa: B027
        """Called after inputs of these bases were set."""

    def extra_state(self) -> dict[str, Any]:
        """Model-specific JSON-able flags to keep in the FMU state."""
        return {}

    def after_restore(self, meta: Mapping[str, Any]) -> None:  # noqa: B027
        """Model-specific work after a state was restored."""


_DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": bool}
