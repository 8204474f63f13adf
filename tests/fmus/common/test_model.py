"""The model runtime: value references from the table, block access, refusals, FMU state."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fmus.agents.model import AgentsModel
from fmus.common.errors import ConfigError, InputError
from fmus.common.model import Layout
from fmus.common.state import state_from_bytes, state_to_bytes
from fmus.plant.model import PlantModel

SIZES = {"n": 2, "K": 5}


def test_value_references_follow_the_table_and_each_type_has_its_slots():
    layout = Layout.of(PlantModel.variables, SIZES)
    assert [e.vr for e in layout.elements] == list(range(len(layout.elements)))
    kind, block = layout.blocks["theta"]
    assert kind == "Real" and [
        layout.elements[v].name for v in layout.vrs(["theta[1]", "theta[2]"])
    ] == ["theta[1]", "theta[2]"]
    assert block.stop - block.start == 2
    assert layout.counts["String"] == sum(1 for v in PlantModel.variables if v.type == "String")
    assert layout.dependencies(layout.by_name["y[2]"]) == ("theta[2]",)
    agents = Layout.of(AgentsModel.variables, SIZES)
    assert agents.dependencies(agents.by_name["f[1]"]) == (
        "y[1]",
        "y[2]",
        "w_minus[1]",
        "w_plus[1]",
    )


def test_references_as_the_runtimes_buffers_or_views_share_one_lookup():
    """uint32 arrays (the runtime's io buffers) and 'I' memoryviews of the same references are
    one key; int64 arrays and lists another; all read the same values."""
    m = PlantModel(SIZES)
    m.initialize()
    names = ["y[2]", "w_norm", "u[1]"]
    refs = m.layout.vrs(names)
    as_u32 = np.asarray(refs, dtype=np.uint32)
    before = len(m._access)
    got = [
        m.get_real(as_u32),
        m.get_real(memoryview(as_u32.copy())),
        m.get_real([int(r) for r in refs]),
        m.get_real(np.asarray(refs, dtype=np.int64)),
    ]
    assert all(np.array_equal(g, got[0]) for g in got)
    assert len(m._access) == before + 2
    with pytest.raises(InputError, match="does not exist"):
        m.get_real(np.array([10**6], dtype=np.uint32))


def test_consecutive_blocks_are_rows_of_one_view_and_others_are_refused():
    m = AgentsModel(SIZES)
    rows = m.rows(("y", "w_minus", "w_plus"))
    rates = m.rows(("y", "w_minus", "w_plus"), rates=True)
    m.set_real(m.layout.vrs(["w_minus[2]", "w_plus[1]"]), [3.0, 4.0])
    m.set_real_input_derivatives(m.layout.vrs(["y[1]"]), [5.0])
    assert rows.shape == (3, 2) and rows[1, 1] == 3.0 and rows[2, 0] == 4.0
    assert rates[0, 0] == 5.0 and np.count_nonzero(rates) == 1
    assert m.rows(("y", "w_minus", "w_plus")) is rows  # made once
    for bad in (("y", "w_plus"), ("w_plus", "y"), ("theta", "R")):
        with pytest.raises(ValueError, match="not consecutive Real blocks of one size"):
            m.rows(bad)


@pytest.mark.parametrize(
    ("name", "rate", "key"),
    [("w_plus[2]", False, "w_plus[2]"), ("w_minus[1]", True, "dw_minus/dt[1]")],
)
def test_a_non_finite_agents_input_or_rate_is_named(name, rate, key):
    """The model checks its input block at once; the core then names the culprit."""
    m = AgentsModel(SIZES)
    m.initialize()
    vr = m.layout.vrs([name])
    if rate:
        m.set_real_input_derivatives(vr, [math.inf])
    else:
        m.set_real(vr, [math.nan])
    with pytest.raises(InputError) as err:
        m.step(0.0, 0.01)
    assert err.value.key == key and "not finite" in str(err.value)


def test_whole_blocks_are_read_and_written_and_outputs_follow_the_inputs():
    m = PlantModel(SIZES)
    m.initialize()
    vrs = m.layout.vrs(["y[1]", "y[2]", "w_norm"])
    before = m.get_real(vrs).copy()
    m.set_real(m.layout.vrs(["theta[1]"]), [0.5])  # y depends on θ directly
    after = m.get_real(vrs)
    assert after[0] != before[0] and after[1] == before[1] and after[2] == before[2]


@pytest.mark.parametrize(
    ("call", "names_", "values", "error", "phrase"),
    [
        ("set_real", ["y[1]"], [1.0], InputError, "y[1]: is an output and cannot be set"),
        ("set_real", ["law"], [1.0], InputError, "law: is a String variable, not Real"),
        ("set_real_input_derivatives", ["theta[1]"], [1.0], InputError, "cannot be interpolated"),
    ],
)
def test_wrong_calls_are_refused_naming_the_variable(call, names_, values, error, phrase):
    m = AgentsModel(SIZES) if "law" in names_ else PlantModel(SIZES)
    with pytest.raises(error) as err:
        getattr(m, call)(m.layout.vrs(names_), values)
    assert phrase in str(err.value)


def test_a_fixed_parameter_cannot_change_after_initialisation():
    m = PlantModel(SIZES)
    m.initialize()
    with pytest.raises(ConfigError, match="a1: is a fixed parameter"):
        m.set_parameters({"a1": 0.1})


def test_every_parameter_is_checked_even_when_its_option_is_not_used():
    m = PlantModel(SIZES)
    m.set_parameters({"history_amp": math.inf})  # the history is 'paper': not used
    with pytest.raises(ConfigError, match="history_amp: = inf is not finite"):
        m.initialize()


def test_the_state_round_trip_is_bit_exact_through_bytes():
    m = AgentsModel(SIZES)
    m.initialize()
    ins = m.layout.vrs(["y[1]", "y[2]", "w_minus[1]", "w_plus[1]"])
    m.set_real(ins, [0.04, 0.001, 0.6, 0.5])
    m.step(0.0, 0.01)
    state = state_from_bytes(state_to_bytes(m.get_state()))
    out = m.layout.vrs(["theta[1]", "theta_dot[1]", "u[1]", "f[2]"])
    m.step(0.01, 0.01)
    want = m.get_real(out).copy()
    m.set_state(state)
    m.step(0.01, 0.01)
    assert np.array_equal(m.get_real(out), want)


def test_a_choice_and_its_code_always_read_the_same_and_the_last_set_wins():
    m = AgentsModel(SIZES)
    law, code = m.layout.vrs(["law"]), m.layout.vrs(["law_code"])
    assert m.get_string(law) == ["theorem1"] and m.get_integer(code).tolist() == [1]
    m.set_string(law, ["fixed"])
    assert m.get_integer(code).tolist() == [5]
    m.set_integer(code, [6])
    assert m.get_string(law) == ["off"]
    m.set_integer(code, [9])
    with pytest.raises(
        ConfigError, match=r"law_code: = 9 is invalid: the code of law must be in 1..6"
    ):
        m.initialize()


def _stepped(model_class):
    m = model_class(SIZES)
    m.initialize()
    if model_class is AgentsModel:
        m.set_real(m.layout.vrs(["y[1]", "w_minus[1]", "w_plus[1]"]), [0.04, 0.6, 0.5])
    else:
        m.set_real(m.layout.vrs(["u[1]"]), [1.0])
    m.step(0.0, 0.01)
    return m


def _same_state(a, b) -> bool:
    # Compared as serialized: a state holds the plant's history as a copy-on-write checkpoint.
    a, b = (state_from_bytes(state_to_bytes(s)) for s in (a, b))
    return (
        a["meta"] == b["meta"]
        and a["arrays"].keys() == b["arrays"].keys()
        and all(np.array_equal(a["arrays"][k], b["arrays"][k]) for k in a["arrays"])
    )


def _set(state, path, value):
    part, key = path.split(".")
    state[part][key] = value(state[part][key]) if callable(value) else value


@pytest.mark.parametrize(
    ("model_class", "path", "value", "phrase"),
    [
        (AgentsModel, "meta.time", "soon", "its time = 'soon' is not a finite time"),
        (AgentsModel, "meta.time", math.nan, "its time = nan is not a finite time"),
        (AgentsModel, "meta.strings", 5, "its strings must be a list of 1 strings"),
        (AgentsModel, "meta.initialized", "yes", "its initialized = 'yes' is not a bool"),
        (AgentsModel, "arrays.reals", lambda a: a[:-1], "its reals must be 37 values"),
        (AgentsModel, "arrays.ints", lambda a: a.astype(float), "its ints must be 2 values"),
        (AgentsModel, "arrays.core_theta", np.array([0.2, math.nan]), "not 2 finite numbers"),
        (AgentsModel, "arrays.core_wall_reported", np.array([7]), "not in 0..1"),
        (PlantModel, "arrays.core_coefficients", lambda a: a[:, :-1], "holds coefficients of"),
        (PlantModel, "arrays.core_coefficients", lambda a: a * math.inf, "not finite"),
        (PlantModel, "arrays.core_times", lambda a: a[::-1].copy(), "finite times in order"),
        (PlantModel, "meta.time", 5.0, "its time 5.0 is not that of its field"),
        (PlantModel, "meta.positions_stale", 1, "its positions_stale = 1 is not a bool"),
        # the state's parameters are checked when the core is rebuilt
        (
            PlantModel,
            "arrays.reals",
            lambda a: np.where(np.arange(a.size) == 2, math.nan, a),
            "a2: = nan",
        ),
    ],
)
def test_a_state_the_model_cannot_have_made_is_refused_and_changes_nothing(
    model_class, path, value, phrase
):
    m = _stepped(model_class)
    bad = state_from_bytes(state_to_bytes(m.get_state()))
    _set(bad, path, value)
    m.step(0.01, 0.01)
    before = m.get_state()
    out = m.layout.vrs(m.layout.names_of("output"))
    want = m.get_real(out).copy()
    with pytest.raises((InputError, ConfigError), match=phrase):
        m.set_state(bad)
    assert _same_state(before, m.get_state())
    assert np.array_equal(m.get_real(out), want)
    m.step(0.02, 0.01)  # and it goes on


@pytest.mark.parametrize(
    ("model_class", "params", "inputs", "culprit"),
    [
        # a parameter drives the overflow: it is named, not the input of the largest size
        (PlantModel, {"a3": 1e300}, {}, "a3: = 1e+300 made"),
        (PlantModel, {"a3": -1e300}, {"u[1]": 2.0}, "a3: = -1e+300 made"),
        (AgentsModel, {"Gamma[1,1]": 1e308}, {"y[1]": 100.0}, "Gamma[1,1]: = 1e+308 made"),
        # an input far above its usual size is still the one named
        (PlantModel, {}, {"u[1]": 1e308}, "u[1]: = 1e+308 made"),
        (AgentsModel, {"Gamma[1,1]": 40.0}, {"y[1]": 1e308}, "y[1]: = 1e+308 made"),
    ],
)
def test_an_overflow_names_the_value_farthest_above_its_usual_size(
    model_class, params, inputs, culprit
):
    m = model_class(SIZES)
    m.set_parameters(params)
    if inputs:
        m.set_real(m.layout.vrs(list(inputs)), list(inputs.values()))

    def run() -> None:
        m.initialize()
        for k in range(5):
            m.step(0.01 * k, 0.01)

    with pytest.raises(InputError) as err:
        run()
    assert culprit in str(err.value) and "non-finite" in str(err.value)


@pytest.mark.parametrize("errstate", ["context", "thread"])
def test_an_overflow_is_the_models_error_whatever_the_hosts_numpy_error_state(errstate):
    """The model's numerics run with overflow and invalid ignored (in a context of its own on
    numpy 2, or np.errstate on numpy 1's per-thread state): a host that raises on every
    floating-point error, or turns warnings into errors, still gets the model's InputError, and
    its own error state is as it was afterwards."""
    m = AgentsModel(SIZES)
    if errstate == "thread":
        m._quiet = None  # numpy 1's way
    m.set_parameters({"Gamma[1,1]": 40.0})
    m.initialize()
    m.step(0.0, 0.01)
    m.set_real(m.layout.vrs(["y[1]"]), [1e308])
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        host = np.geterr()
        with pytest.raises(InputError, match=r"y\[1\]: = 1e\+308 made \S+ non-finite"):
            m.step(0.01, 0.01)
        assert np.geterr() == host


def test_the_models_numerics_leave_the_hosts_error_state_alone():
    """Stepping a model, reading its outputs and building its core change nothing in the
    caller's numpy error state, and a call inside another runs as it is (no nesting error)."""
    before = np.geterr()
    m = PlantModel(SIZES)
    m.initialize()
    m.step(0.0, 0.01)
    m.set_real(m.layout.vrs(["theta[1]"]), [0.4])
    m.get_real(m.layout.vrs(["y[1]"]))
    assert m.quietly(m.quietly, np.geterr)["over"] == "ignore"
    assert np.geterr() == before


def test_an_overflow_from_a_history_table_names_the_table(tmp_path):
    (tmp_path / "huge.csv").write_text("t, 0.25, 0.75\n-3, 1e308, -1e308\n0, 1e308, 1e308\n")
    m = PlantModel(SIZES, tmp_path)
    m.set_parameters({"history": "table", "history_table": "huge.csv"})
    with pytest.raises(InputError, match=r"history_table: = 1e\+308 made \S+ non-finite"):
        m.initialize()
