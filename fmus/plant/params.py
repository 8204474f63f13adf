"""The plant's parameters (specs with their bounds) and the one builder of its PlantConfig."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec, structured, work_limit_spec
from fmus.plant.config import MAX_CELLS, SENSOR_MODELS, PlantConfig
from fmus.plant.delay import (
    DELAY_KINDS,
    ConstantDelay,
    DelayProfile,
    SineDelay,
    TableDelay,
    parse_table,
)
from fmus.plant.history import (
    HISTORY_KINDS,
    History,
    ModeHistory,
    PaperHistory,
    ZeroHistory,
    load_history_table,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

_D = PlantConfig()

PLANT_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "l", _D.l, "domain length l [m], > 0", "m", "the domain length l", gt=0.0,
        doc="domain length",
    ),
    ParamSpec(
        "a1", _D.a1, "diffusion coefficient a1 [m2/s], > 0", "m2/s",
        "the diffusion coefficient a1", gt=0.0, doc="diffusion coefficient",
    ),
    ParamSpec(
        "a2", _D.a2, "reaction coefficient a2 [1/s]", "1/s", "the reaction coefficient a2",
        doc="reaction coefficient",
    ),
    ParamSpec(
        "a3", _D.a3, "delayed reaction coefficient a3 [1/s]", "1/s",
        "the delayed reaction coefficient a3", doc="delayed reaction coefficient",
    ),
    ParamSpec(
        "eps", _D.eps, "box half-width eps [m], 0 < 2 eps < l", "m", "the box half-width ε",
        gt=0.0, rule="2ε < l", doc="box half-width ε",
    ),
    ParamSpec(
        "delay_profile",
        "constant",
        "tau(t): 'constant' (tau), 'sine' (tau + tau_amp sin(tau_omega t + tau_phase)), "
        "'table' (tau_table)",
        choices=DELAY_KINDS,
        doc="form of τ(t)",
    ),
    ParamSpec(
        "tau", 2.0, "delay tau [s] (the mean tau0 for 'sine'), >= 0", "s", "the delay τ", ge=0.0,
        doc="τ, or the mean τ0 of `sine`",
    ),
    ParamSpec(
        "tau_amp", 0.0, "sine delay amplitude [s], |tau_amp| <= tau", "s",
        "the sine delay amplitude", rule="\\|A\\| ≤ τ0", doc="`sine`: τ = τ0 + A sin(ωt + φ)",
    ),
    ParamSpec(
        "tau_omega", 1.0, "sine delay angular frequency [rad/s], |tau_amp tau_omega| < 1",
        "rad/s", "the sine delay frequency", rule="\\|Aω\\| < 1", doc="`sine`: ω",
    ),
    ParamSpec(
        "tau_phase", 0.0, "sine delay phase [rad]", "rad", "the sine delay phase",
        doc="`sine`: φ",
    ),
    ParamSpec(
        "tau_table", "0:2", "table delay 't:tau, t:tau, ...' [s:s], tau >= 0, slopes < 1",
        rule='`"t:τ, t:τ, …"`, τ ≥ 0, slopes < 1',
        doc="`table`: piecewise-linear τ(t), constant outside",
    ),
    ParamSpec(
        "history",
        "paper",
        "phi(t,x) on [-tau_max, 0]: 'paper', 'zero', 'mode', 'table'",
        choices=HISTORY_KINDS,
        doc="φ on [−τ_max, 0]",
    ),
    ParamSpec(
        "history_amp", 1.0, "mode history amplitude A", meaning="the mode amplitude A",
        doc="`mode`: A in A e^{λt} sin(kπx/l)",
    ),
    ParamSpec(
        "history_lambda", 0.0, "mode history rate lambda [1/s]: A e^(lambda t) sin(k pi x/l)",
        "1/s", "the mode rate λ", doc="`mode`: λ",
    ),
    ParamSpec(
        "history_k", 1, "mode history mode number k >= 1", meaning="the mode number k", ge=1,
        doc="`mode`: k",
    ),
    ParamSpec(
        "history_table", "", "CSV 't, x1, x2, ...' for the 'table' history (relative to resources)",
        rule="CSV path relative to the FMU's resources (and inside them)",
        doc="`table`: header `t, x1, x2, …`, rows `t, φ(t,x1), …`, covering [−τ_max, 0]",
    ),
    ParamSpec(
        "n_cells", _D.n_cells, "number of uniform cells, >= l/eps", meaning="the number of cells",
        ge=4, le=MAX_CELLS, rule="≥ l/ε", doc="grid cells",
    ),
    ParamSpec(
        "dt_max", _D.dt_max, "largest internal time step [s], > 0", "s",
        "the largest internal step dt_max", gt=0.0, doc="largest internal step",
    ),
    ParamSpec(
        "sensor",
        _D.sensor,
        "y_i: 'exact' box integral or 'two_point' eps (w(th-eps)+w(th+eps))",
        choices=SENSOR_MODELS,
        doc="sensor model: the exact box integral or the paper's two-point rule",
    ),
    work_limit_spec(10_000, "internal steps"),
    ParamSpec(
        "max_cell_steps", 1.2e7,
        "refuse a communication step of more internal steps times cells (a few seconds)", "",
        meaning="the limit of internal steps times cells per communication step", gt=0.0,
        doc="a step h whose ⌈h/dt_max⌉ internal steps times n_cells exceed this is refused "
        "(fmi2Error): the work of a step grows with both",
    ),
    ParamSpec(
        "max_history_mib", 2048.0,
        "refuse a delay history (n_cells, tau, dt_max) needing more memory [MiB]", "",
        meaning="the limit of the delay history's memory", gt=0.0,
        doc="a τ, dt_max or step whose delay history would need more MiB is refused (fmi2Error)",
    ),
)  # fmt: skip


def _delay(q: Mapping[str, Any]) -> DelayProfile:
    kind = q["delay_profile"]
    if kind == "constant":
        return ConstantDelay(q["tau"])
    if kind == "sine":
        return SineDelay(q["tau"], q["tau_amp"], q["tau_omega"], q["tau_phase"])
    return TableDelay(*parse_table("tau_table", q["tau_table"]))


def _history(q: Mapping[str, Any], base: Path | None, roots: tuple[Path, ...]) -> History:
    kind = q["history"]
    if kind == "paper":
        return PaperHistory()
    if kind == "zero":
        return ZeroHistory()
    if kind == "mode":
        return ModeHistory(q["history_amp"], q["history_lambda"], q["history_k"])
    if not q["history_table"]:
        raise ConfigError("history_table", "is empty but history = 'table'")
    path = Path(q["history_table"])
    if not path.is_absolute() and base is not None:
        path = base / path
    return load_history_table(path, roots or ((base,) if base is not None else ()))


def plant_config(
    q: Mapping[str, Any],
    n_agents: int,
    n_profile: int,
    base: Path | None = None,
    roots: tuple[Path, ...] = (),
) -> PlantConfig:
    """The PlantConfig of a full, spec-checked parameter mapping (FMI names). A relative
    history_table resolves against `base`, and the table must lie inside one of `roots`
    (default: inside `base`; an FMU passes its resources folder). The one place a PlantConfig
    is built."""
    v = structured(q, PLANT_PARAMETERS, {"n": n_agents, "K": n_profile})
    # A tau_table is checked whatever the profile: every parameter against its own bounds.
    TableDelay(*parse_table("tau_table", v["tau_table"]))
    return PlantConfig(
        n_agents=n_agents,
        n_profile=n_profile,
        delay=_delay(v),
        history=_history(v, base, roots),
        **{k: v[k] for k in ("l", "a1", "a2", "a3", "eps", "n_cells", "dt_max", "sensor")},
    )
