"""The coupling: the connection table, expanded and ordered by the models' declared feedthroughs."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.run.coupling import CONNECTIONS, Connection, Coupling, layouts_for


def test_links_follow_the_direct_feedthroughs_theta_then_y_then_u():
    coupling = Coupling.of(layouts_for(2, 5))
    assert coupling.order == ("plant", "agents")
    got = [(k.src, k.dst, k.src_names, k.derivative) for k in coupling.links]
    assert got == [
        ("agents", "plant", ("theta[1]", "theta[2]", "theta_dot[1]", "theta_dot[2]"), False),
        (
            "plant",
            "agents",
            ("y[1]", "y[2]", "w_minus[1]", "w_minus[2]", "w_plus[1]", "w_plus[2]"),
            True,
        ),
        ("agents", "plant", ("u[1]", "u[2]"), True),
    ]
    assert [k.src_names for k in coupling.into("agents")] == [got[1][2]]
    # Every connection of the table, once per agent.
    assert len(coupling.element_connections()) == len(CONNECTIONS) * 2


def test_an_algebraic_loop_is_refused():
    # u feeds the plant's θ, whose y feeds the agents' y, on which u depends: a loop.
    loop = (Connection("agents", "u", "plant", "theta"), Connection("plant", "y", "agents", "y"))
    with pytest.raises(ValueError, match="algebraic loop"):
        Coupling.of(layouts_for(2, 5), loop)


@pytest.mark.parametrize(
    ("connection", "phrase"),
    [
        (Connection("plant", "theta", "agents", "y"), "joins an output to an input"),
        (Connection("plant", "w_norm", "agents", "y"), "of the same shape"),
        (Connection("plant", "nope", "agents", "y"), "no such variable"),
    ],
)
def test_a_connection_must_join_an_output_to_an_input_of_its_shape(connection, phrase):
    with pytest.raises(ValueError, match=phrase):
        Coupling.of(layouts_for(2, 5), (connection,))


def test_each_execution_gets_its_own_link_memory():
    coupling = Coupling.of(layouts_for(2, 5))
    a, b = coupling.fresh(), coupling.fresh()
    a.links[0].remember(np.ones(4))
    assert b.links[0].last is None and coupling.links[0].last is None
