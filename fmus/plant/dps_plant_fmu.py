"""The plant FMU: registration only; the model is fmus.plant.model.PlantModel.

The class line must read `(Fmi2Slave)`: pythonfmu's builder finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's table-driven slave under that name.
"""

from __future__ import annotations

# First: in a C host this puts the build's site-packages (numpy, scipy) on sys.path.
import fmus.common.environment  # noqa: F401

# isort: split

from fmus.common.slave import TableSlave as Fmi2Slave
from fmus.plant.model import PlantModel


class DpsPlant(Fmi2Slave):
    """Delayed 1-D reaction–diffusion plant with n moving box actuators/sensors."""

    model_class = PlantModel
