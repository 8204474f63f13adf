"""The agents FMU: registration only; the model is fmus.agents.model.AgentsModel.

The class line must read `(Fmi2Slave)`: pythonfmu's builder finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's table-driven slave under that name.
"""

from __future__ import annotations

# First: in a C host this puts the build's site-packages (numpy, scipy) on sys.path.
import fmus.common.environment  # noqa: F401

# isort: split

from fmus.agents.model import AgentsModel
from fmus.common.slave import TableSlave as Fmi2Slave


class DpsAgents(Fmi2Slave):
    """Mobile actuator–sensor network: m θ'' = f by the guidance law, u = −Γ y over N_i."""

    model_class = AgentsModel
