"""Parameter specs: types, bounds and choices, with messages that name the key and the bound."""

from __future__ import annotations

import math

import pytest

from fmus.agents.params import AGENTS_PARAMETERS
from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec, structured
from fmus.plant.params import PLANT_PARAMETERS

POSITIVE = ParamSpec("a1", 1.0, "", meaning="the diffusion coefficient a1", gt=0.0)
LIMIT = ParamSpec("R", math.inf, "", meaning="the neighbour radius", gt=0.0, allow_inf=True)
COUNT = ParamSpec("n", 2, "", meaning="the number of agents", ge=1, le=64)
CHOICE = ParamSpec("law", "a", "", choices=("a", "b"))


@pytest.mark.parametrize(
    ("spec", "value", "phrase"),
    [
        (POSITIVE, -1.0, "a1: = -1 is invalid: the diffusion coefficient a1 must be > 0"),
        (POSITIVE, math.nan, "a1: = nan is not finite"),
        (POSITIVE, True, "a1: = True has the wrong type: it must be a real number"),
        (LIMIT, math.nan, "R: = nan is invalid: the neighbour radius must be > 0 (∞ allowed)"),
        (LIMIT, -math.inf, "must be > 0"),
        (COUNT, 65, "n: = 65 is invalid: the number of agents must be in 1..64"),
        (COUNT, 2.0, "must be an integer"),
        (CHOICE, "c", "law: unknown value 'c'; valid values are 'a', 'b'"),
    ],
)
def test_a_value_out_of_its_spec_is_refused_with_the_rule(spec, value, phrase):
    with pytest.raises(ConfigError) as err:
        spec.check(value)
    assert phrase in str(err.value)


def test_values_inside_are_returned_typed():
    assert POSITIVE.check(2) == 2.0 and isinstance(POSITIVE.check(2), float)
    assert LIMIT.check(math.inf) == math.inf
    assert COUNT.check(64) == 64 and CHOICE.check("b") == "b"


def test_every_default_of_both_fmus_passes_its_own_spec():
    sizes = {"n": 3, "K": 7}
    for specs in (PLANT_PARAMETERS, AGENTS_PARAMETERS):
        for spec in specs:
            default = spec.default_array(sizes)
            flat = default if isinstance(default, list) else [default]
            for v in (x for row in flat for x in (row if isinstance(row, list) else [row])):
                spec.check(v)


def test_structured_gives_tuples_per_agent_and_rows_per_matrix():
    q = {"m[1]": 1.0, "m[2]": 2.0, "G[1,1]": 1.0, "G[1,2]": 2.0, "G[2,1]": 3.0, "G[2,2]": 4.0}
    specs = (
        ParamSpec("m", 1.0, "", shape=("n",), gt=0.0),
        ParamSpec("G", 0.0, "", shape=("n", "n")),
    )
    assert structured(q, specs, {"n": 2}) == {"m": (1.0, 2.0), "G": ((1.0, 2.0), (3.0, 4.0))}
    with pytest.raises(ConfigError, match=r"m\[2\]: = -2 is invalid"):
        structured({**q, "m[2]": -2.0}, specs, {"n": 2})
