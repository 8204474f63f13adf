"""How a scenario's report names, compares and draws its cases: the scenario file's [report]
table (scenarios/paper.toml holds the paper's), so the report code itself knows no case names.

    [report]
    times = [0.0, 5.0, 10.0, 15.0, 20.0]   # ‖w(t)‖ and θ(t) in the summary
    reference = "fixed"                    # ratios are taken against this case
    compare = ["mobile", "mobile_as_printed"]  # the verdict decides between these two
    surfaces = ["uncontrolled", "mobile"]  # w(t, x) surfaces (Figs. 1, 2)
    profiles = ["fixed", "mobile"]         # w(t, ·) at profile_times (Fig. 4)
    profile_times = [0.0, 5.0, 10.0, 15.0]
    trajectories = ["mobile", …]           # θ(t) (Fig. 5)
    animate = "mobile"                     # the GIF
    [report.cases.fixed]
    label = "fixed agents"                 # legend and titles
    color = "tab:blue"                     # ‖w‖ plot (Fig. 3); cases without one are not drawn
    line = "-"
    width = 1.8
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

from pydantic import Field, StrictFloat, StrictInt, StrictStr

from orchestrator.config.fields import Table

if TYPE_CHECKING:
    from collections.abc import Mapping

Number = StrictFloat | StrictInt


class CaseStyle(Table):
    """How one case is labelled and drawn."""

    label: StrictStr | None = None
    color: StrictStr | None = None
    line: StrictStr = "-"
    width: Annotated[Number, Field(gt=0)] = 1.5
    #: the line style of its trajectories in the θ(t) plot
    trajectory: StrictStr = "-"


class Report(Table):
    """A scenario's [report] table; every part is optional."""

    times: tuple[Number, ...] = ()
    reference: StrictStr | None = None
    compare: Annotated[tuple[StrictStr, ...], Field(max_length=2)] = ()
    surfaces: tuple[StrictStr, ...] = ()
    profiles: tuple[StrictStr, ...] = ()
    profile_times: tuple[Number, ...] = ()
    trajectories: tuple[StrictStr, ...] = ()
    animate: StrictStr | None = None
    cases: dict[str, CaseStyle] = Field(default_factory=dict)

    @classmethod
    def of(cls, table: Mapping[str, Any] | Report | None) -> Report:
        """The report of a scenario's [report] table ({} or None: the defaults)."""
        if isinstance(table, Report):
            return table
        return cls.model_validate(dict(table or {}))

    def label(self, case: str) -> str:
        """The case's label (its name when it has none)."""
        style = self.cases.get(case)
        return style.label if style is not None and style.label else case

    def style(self, case: str) -> CaseStyle:
        """The case's style (the defaults when it has none)."""
        return self.cases.get(case) or CaseStyle()

    def drawn_cases(self) -> tuple[str, ...]:
        """Every case some figure draws, in the order the file names them."""
        seen: dict[str, None] = {}
        for group in (self.surfaces, self.profiles, self.trajectories, tuple(self.cases)):
            seen.update(dict.fromkeys(group))
        if self.animate:
            seen[self.animate] = None
        return tuple(seen)
