"""The READMEs' generated parts: the variable tables (from the models' variable tables), the
connections (from the coupling's table) and the paper's results section (from a run).

Each part sits between `<!-- NAME:start … -->` and `<!-- NAME:end -->` markers and is rewritten
by `dps-cosim docs` (tables) and `dps-cosim readme` (results); a test checks the tables are
current, so a README never disagrees with the FMUs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from fmus.agents.model import AgentsModel
from fmus.plant.model import PlantModel
from orchestrator.run.coupling import CONNECTIONS

if TYPE_CHECKING:
    from collections.abc import Iterable
    from pathlib import Path

    from fmus.common.model import Model, Var

#: The sizes the READMEs show defaults for (the paper's case).
DOC_SIZES = {"n": 2, "K": 101}


def marker(name: str, tool: str) -> tuple[str, str]:
    """The start and end markers of a generated block."""
    return f"<!-- {name}:start (written by `{tool}`; do not edit) -->", f"<!-- {name}:end -->"


def replace_block(text: str, name: str, block: str, tool: str) -> str:
    """`text` with the block `name` replaced by `block`; ValueError without the markers."""
    start, end = marker(name, tool)
    i, j = text.find(f"<!-- {name}:start"), text.find(end)
    if i < 0 or j < 0:
        raise ValueError(f"no {start} … {end} markers")
    return text[:i] + start + "\n\n" + block.rstrip("\n") + "\n\n" + text[j:]


def _name(var: Var) -> str:
    index = {0: "", 1: "[i]", 2: "[i,j]"}[len(var.shape)]
    if var.shape == ("K",):
        index = "[k]"
    return f"`{var.name}{index}`"


def _value(v: Any) -> str:
    if isinstance(v, float):
        if math.isinf(v):
            return "INF" if v > 0 else "-INF"
        return f"{v:g}"
    if isinstance(v, str):
        return f"`{v}`" if v else '`""`'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _range(var: Var) -> str:
    spec = var.spec
    assert spec is not None
    unit = spec.unit.replace("m2", "m²").replace("N.s", "N·s") if spec.unit else ""
    if spec.choices:
        rng = ", ".join(f"`{c}`" for c in spec.choices)
    else:
        rng = spec.rule or spec.bounds_text()
        if spec.rule and spec.bounds_text() != "finite":
            rng = f"{spec.bounds_text()}, {spec.rule}"
        if spec.kind is int:
            rng = f"integer, {rng}"
    default = spec.default_array(DOC_SIZES)
    if isinstance(default, list) and default and not isinstance(default[0], list):
        shown = "(" + ", ".join(_value(x) for x in default) + ")"
        if len(set(default)) == 1:
            shown = _value(default[0])
    else:
        shown = _value(default)
    return ", ".join(p for p in (unit, rng) if p) + f" ({shown})"


def _unit(var: Var) -> str:
    unit = var.doc_unit or var.unit
    return (unit or "–").replace("N.s", "N·s").replace("m2", "m²")


def _depends(model: type[Model], var: Var) -> str:
    if not var.depends:
        return ""
    parts = [
        f"`{d.input}[i]`" if d.mode == "same" else f"every `{d.input}[j]`" for d in var.depends
    ]
    return "; depends directly on " + ", ".join(parts)


def variable_table(model: type[Model]) -> str:
    """The FMU README's table: every variable but the internal ones, in table order."""
    rows = [
        "| name | causality | variability | unit / range (default) | meaning |",
        "|---|---|---|---|---|",
    ]
    for var in model.variables:
        if var.causality == "local":
            continue
        meaning = (var.doc or var.description) + (
            _depends(model, var) if var.causality == "output" else ""
        )
        if var.causality == "parameter":
            rng = _range(var)
        elif var.causality == "input":
            start = var.start(DOC_SIZES) if callable(var.start) else [var.start]
            rng = f"{_unit(var)} ({', '.join(_value(float(x)) for x in start)})"
        else:
            rng = _unit(var)
        rows.append(f"| {_name(var)} | {var.causality} | {var.variability} | {rng} | {meaning} |")
    return "\n".join(rows)


MODELS: dict[str, type[Model]] = {"plant": PlantModel, "agents": AgentsModel}


def interface_table() -> str:
    """The main README's table of both FMUs' inputs and outputs."""
    rows = ["| FMU | name | causality | unit | meaning |", "|---|---|---|---|---|"]
    for fmu, model in MODELS.items():
        for var in model.variables:
            if var.causality in ("input", "output"):
                meaning = (var.doc or var.description) + (
                    _depends(model, var) if var.causality == "output" else ""
                )
                rows.append(
                    f"| {fmu} | {_name(var)} | {var.causality} | {_unit(var)} | {meaning} |"
                )
    return "\n".join(rows)


def connections_text() -> str:
    """The connections, one line each, as shared/interface.md writes them."""
    lines = ["For each agent i = 1..n:", "", "```"]
    width = max(len(f"{c.src}.{c.src_var}[i]") for c in CONNECTIONS)
    for c in CONNECTIONS:
        lines.append(f"{f'{c.src}.{c.src_var}[i]':<{width}} -> {c.dst}.{c.dst_var}[i]")
    lines.append("```")
    return "\n".join(lines)


TOOL = "dps-cosim docs"


def generated(root: Path) -> dict[Path, dict[str, str]]:
    """{README path: {block name: text}} of every generated table."""
    return {
        root / "README.md": {"interface": interface_table(), "connections": connections_text()},
        root / "fmus" / "plant" / "README.md": {"variables": variable_table(PlantModel)},
        root / "fmus" / "agents" / "README.md": {"variables": variable_table(AgentsModel)},
    }


def render(root: Path) -> dict[Path, str]:
    """Each README's text with its generated blocks rewritten."""
    out = {}
    for path, blocks in generated(root).items():
        text = path.read_text(encoding="utf-8")
        for name, block in blocks.items():
            text = replace_block(text, name, block, TOOL)
        out[path] = text
    return out


def stale(root: Path) -> list[Path]:
    """The READMEs whose generated blocks are not current."""
    return [p for p, text in render(root).items() if p.read_text(encoding="utf-8") != text]


def results_block(
    summary: dict[str, Any], pngs: Iterable[Path], gif: Path | None, rel: Path
) -> str:
    """The README's results section of a run: the summary table, the verdict, the figures."""
    from orchestrator.report.summary import summary_markdown

    block = [f"Scenario `{summary['scenario']}`, engine `{summary['engine']}`:\n"]
    block.append(summary_markdown(summary))
    for p in pngs:
        block.append(f"![{p.stem}]({rel / p.name})\n")
    if gif is not None:
        block.append(f"![agents moving over the field]({rel / gif.name})\n")
    return "\n".join(block)
