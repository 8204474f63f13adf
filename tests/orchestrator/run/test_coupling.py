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


def test_outputs_are_read_with_the_last_get_only_where_no_later_set_feeds_them():
    coupling = Coupling.of(layouts_for(2, 5))
    recorded = ("y[1]", "w_norm", "w_profile[3]")
    # The plant is last read for y, w± (link 1); the u set after it feeds none of its outputs.
    assert coupling.read_with("plant", recorded) == 1
    assert coupling.read_with("agents", ("theta[1]", "u[2]", "f[1]")) == 2
    # θ set after the plant's y was read: y (which depends on θ) must be read after the
    # exchange; ‖w‖ (which depends on no input) still comes with the read.
    y_link, theta_link = coupling.links[1], coupling.links[0]
    reordered = Coupling(coupling.order, (y_link, theta_link), coupling.depends)
    assert reordered.read_with("plant", ("y[1]",)) is None
    assert reordered.read_with("plant", ("w_norm",)) == 0
    # An input, or a slave the exchange never reads, is never read with a link.
    assert coupling.read_with("plant", ("theta[1]",)) is None
    assert (
        Coupling(coupling.order, (theta_link,), coupling.depends).read_with("plant", ("w_norm",))
        is None
    )
