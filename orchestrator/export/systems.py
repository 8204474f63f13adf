"""Export a case for other co-simulation tools: an SSP 1.0 archive and an OSP system structure.

`export_case` writes, into one folder (each file atomically: a temporary name, then a rename):

- `<case>.ssp`: a zip with `SystemStructure.ssd` and `resources/DpsPlant.fmu`,
  `resources/DpsAgents.fmu`. The SSD holds the two components with every input, output and
  bound parameter as a typed connector, the interface connections for each agent i, the case's
  parameter values as inline ParameterBindings (one `ssv:ParameterSet` per component, named
  after the case), and the DefaultExperiment (start and stop time). The step size is given the
  way each tool reads it: libcosim reads `osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize` in
  the DefaultExperiment's `com.opensimulationplatform` annotation (libcosim
  `src/cosim/ssp/ssp_parser.cpp`); OMSimulator reads
  `oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster@stepSize` in the System's
  `org.openmodelica` annotation (OMSimulator `System::importFromSSD`, SSP 1.0 tags). ecos takes
  the step and the parameter set on its command line (`--stepSize`, `--parameterSet <case>`).
- `OspSystemStructure.xml` next to copies of both FMUs, for libcosim
  (`src/cosim/osp_config_parser.cpp`, schema `OspSystemStructure.xsd` 0.1): `fixedStep`,
  `BaseStepSize`, both simulators with every parameter of the case as a typed InitialValue, and
  one VariableConnection per interface connection.

The parsers of libcosim (boost property tree) and ecos (pugixml) match element names with their
prefixes literally, so the documents use exactly the prefixes `ssd`, `ssc`, `ssv`, `osp` and
`oms`. Reals are written with 17 significant digits (`repr`), infinity as `INF` (xs:double) in
the OSP file and as the largest double in the SSD, which libcosim's SSP parser can read (see
`fmi_value`).
"""

from __future__ import annotations

import json
import math
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.etree import ElementTree as ET

from fmpy import read_model_description

from fmus.common import names
from fmus.common.model import PARAMETERS_FILE
from fmus.common.params import CODE_SUFFIX
from orchestrator.config.scenario import SPECS
from orchestrator.errors import UsageError
from orchestrator.files import atomic_path, write_bytes
from orchestrator.run.coupling import CONNECTIONS, SYSTEM_OUTPUTS
from orchestrator.run.runner import initial_inputs

if TYPE_CHECKING:
    from collections.abc import Mapping

    from orchestrator.config.scenario import Case

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_SSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OSP = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

for _prefix, _uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP_SSP), ("oms", OMS)):
    ET.register_namespace(_prefix, _uri)

#: The two components, in the order the FMUs are stepped.
COMPONENTS = ("plant", "agents")
#: FMI 2.0 types the exports can carry.
FMI_TYPES = ("Real", "Integer", "Boolean", "String")
OSP_FILE = "OspSystemStructure.xml"


class ExportError(UsageError):
    """A case cannot be exported (a parameter the FMU does not have, or of a type it cannot take)."""

    label = "export refused"


@dataclass(frozen=True)
class Export:
    """What `export_case` wrote."""

    ssp: Path
    #: the same system with its outputs unconnected, for libcosim and ecos
    flat_ssp: Path
    osp: Path
    fmus: dict[str, Path]


@dataclass(frozen=True)
class Variable:
    """One variable of an FMU as the exports need it."""

    name: str
    causality: str
    type: str


def fmi_value(value: Any, fmi_type: str, *, finite: bool = False) -> str:
    """A value as the XML attribute text of its FMI type: reals with 17 significant digits, ±INF
    and NaN as in xs:double, integers without a fraction, booleans as true/false.

    With `finite`, ±∞ is written as ±1.7976931348623157e308 (the largest double): libcosim's SSP
    parser reads reals with boost property_tree, which has no spelling of infinity ("conversion
    of data to type double failed"). For the parameters that take ∞ (the agents' R, v_max and
    f_max: no neighbour limit, no speed or force limit) the largest double means the same.
    """
    if fmi_type == "Real":
        x = float(value)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            if finite:
                return repr(math.copysign(sys.float_info.max, x))
            return "INF" if x > 0 else "-INF"
        return repr(x)
    if fmi_type == "Integer":
        if isinstance(value, bool) or int(value) != value:
            raise ExportError(f"{value!r} is not an integer")
        return str(int(value))
    if fmi_type == "Boolean":
        return "true" if bool(value) else "false"
    if fmi_type == "String":
        return str(value)
    raise ExportError(f"FMI type {fmi_type!r} cannot be exported")


def fmu_variables(fmu: Path) -> dict[str, Variable]:
    """The FMU's variables by name (its modelDescription.xml)."""
    md = read_model_description(str(fmu))
    return {v.name: Variable(v.name, v.causality, v.type) for v in md.modelVariables}


def case_parameters(case: Case) -> dict[str, Mapping[str, Any]]:
    """The parameter values of each component, as the FMI engine sets them, with every choice
    also as its Integer code (law and law_code, …: tools that drop Strings apply the code)."""
    out: dict[str, Mapping[str, Any]] = {}
    for c in COMPONENTS:
        params = dict(case.parameters(c))
        for spec in SPECS[c].values():
            if spec.choices:
                params[spec.name + CODE_SUFFIX] = spec.choices.index(params[spec.name]) + 1
        out[c] = params
    return out


def typed_parameters(
    case: Case, variables: dict[str, dict[str, Variable]], *, finite: bool = False
) -> dict[str, list[tuple[Variable, str]]]:
    """Every parameter of the case with its FMU variable and its value as text (`fmi_value`)."""
    out: dict[str, list[tuple[Variable, str]]] = {}
    for component, params in case_parameters(case).items():
        rows = []
        for name, value in params.items():
            var = variables[component].get(name)
            if var is None or var.causality != "parameter":
                raise ExportError(
                    f"case {case.name!r}: the {component} FMU has no parameter {name!r}"
                )
            try:
                rows.append((var, fmi_value(value, var.type, finite=finite)))
            except ExportError as exc:
                raise ExportError(f"case {case.name!r}: {component}.{name}: {exc}") from exc
        out[component] = rows
    return out


def connections(n_agents: int) -> list[tuple[str, str, str, str]]:
    """The interface connections (shared/interface.md) for agents 1..n: (from, var, to, var)."""
    return [
        (src, names.element(sv, (i,)), dst, names.element(dv, (i,)))
        for src, sv, dst, dv in CONNECTIONS
        for i in range(1, n_agents + 1)
    ]


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _sub(parent: ET.Element, ns: str, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, _q(ns, tag), {k: v for k, v in attrs.items() if v is not None})


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def system_outputs(n_agents: int) -> list[tuple[str, str]]:
    """The system's own outputs, per element: (component, connector), named as the connector."""
    return [
        (comp, name)
        for comp, base in SYSTEM_OUTPUTS
        for name in ((base,) if base == "w_norm" else names.indexed(base, n_agents))
    ]


def ssd_document(
    case: Case,
    variables: dict[str, dict[str, Variable]],
    sources: dict[str, str],
    *,
    system_name: str,
    connect_outputs: bool = True,
) -> bytes:
    """SystemStructure.ssd (SSP 1.0) of the case; `sources` are the FMUs' paths in the archive.

    The system declares its own outputs (‖w‖; θ, u, y per agent); with `connect_outputs` they
    are connected from the components as SSP 1.0 writes it (a Connection with no endElement),
    which containers and SSP tools that record system outputs need. libcosim and ecos refuse
    any connection that does not join two components, so their variant leaves them unconnected.
    """
    m = case.master
    params = typed_parameters(case, variables, finite=True)
    root = ET.Element(
        _q(SSD, "SystemStructureDescription"), {"name": system_name, "version": "1.0"}
    )
    about = {"description": case.description} if case.description else {}
    system = _sub(root, SSD, "System", name=system_name, **about)
    outs = system_outputs(m.n_agents)
    sys_connectors = _sub(system, SSD, "Connectors")
    for owner, name in outs:
        conn = _sub(sys_connectors, SSD, "Connector", name=name, kind="output")
        _sub(conn, SSC, variables[owner][name].type)
    elements = _sub(system, SSD, "Elements")
    for component in COMPONENTS:
        comp = _sub(
            elements,
            SSD,
            "Component",
            name=component,
            type="application/x-fmu-sharedlibrary",
            source=sources[component],
        )
        connectors = _sub(comp, SSD, "Connectors")
        bound = {var.name for var, _ in params[component]}
        for var in variables[component].values():
            if var.causality in ("input", "output") or var.name in bound:
                if var.type not in FMI_TYPES:
                    continue
                kind = var.causality if var.causality in ("input", "output") else "parameter"
                conn = _sub(connectors, SSD, "Connector", name=var.name, kind=kind)
                _sub(conn, SSC, var.type)
        bindings = _sub(comp, SSD, "ParameterBindings")
        binding = _sub(bindings, SSD, "ParameterBinding")
        values = _sub(binding, SSD, "ParameterValues")
        pset = _sub(values, SSV, "ParameterSet", version="1.0", name=case.name)
        plist = _sub(pset, SSV, "Parameters")
        for var, text in params[component]:
            p = _sub(plist, SSV, "Parameter", name=var.name)
            _sub(p, SSV, var.type, value=text)
    conns = _sub(system, SSD, "Connections")
    for src, sv, dst, dv in connections(m.n_agents):
        _sub(
            conns,
            SSD,
            "Connection",
            startElement=src,
            startConnector=sv,
            endElement=dst,
            endConnector=dv,
        )
    if connect_outputs:
        for owner, name in outs:
            _sub(
                conns, SSD, "Connection", startElement=owner, startConnector=name, endConnector=name
            )
    # OMSimulator: the fixed-step master of a weakly coupled (co-simulation) system.
    annotations = _sub(system, SSD, "Annotations")
    oms = _sub(annotations, SSC, "Annotation", type="org.openmodelica")
    info = _sub(_sub(oms, OMS, "Annotations"), OMS, "SimulationInformation")
    _sub(info, OMS, "FixedStepMaster", description="oms-ma", stepSize=repr(m.step))
    # libcosim: the fixed-step algorithm and its base step.
    experiment = _sub(
        root, SSD, "DefaultExperiment", startTime=repr(m.start_time), stopTime=repr(m.stop_time)
    )
    ex_annotations = _sub(experiment, SSD, "Annotations")
    osp = _sub(ex_annotations, SSC, "Annotation", type="com.opensimulationplatform")
    algorithm = _sub(osp, OSP_SSP, "Algorithm")
    _sub(algorithm, OSP_SSP, "FixedStepAlgorithm", baseStepSize=repr(m.step))
    return _xml_bytes(root)


def osp_document(
    case: Case, variables: dict[str, dict[str, Variable]], sources: dict[str, str]
) -> bytes:
    """OspSystemStructure.xml (libcosim's OSP system structure, version 0.1) of the case."""
    m = case.master
    params = typed_parameters(case, variables)
    # Plain tags under a default namespace declared by hand: ElementTree's default_namespace
    # refuses the unqualified attributes the schema uses.
    root = ET.Element("OspSystemStructure", {"xmlns": OSP, "version": "0.1"})
    for tag, text in (
        ("StartTime", repr(m.start_time)),
        ("EndTime", repr(m.stop_time)),
        ("BaseStepSize", repr(m.step)),
        ("Algorithm", "fixedStep"),
    ):
        ET.SubElement(root, tag).text = text
    simulators = ET.SubElement(root, "Simulators")
    for component in COMPONENTS:
        sim = ET.SubElement(
            simulators, "Simulator", {"name": component, "source": sources[component]}
        )
        initial = ET.SubElement(sim, "InitialValues")
        for var, text in params[component]:
            iv = ET.SubElement(initial, "InitialValue", {"variable": var.name})
            ET.SubElement(iv, var.type, {"value": text})
    conns = ET.SubElement(root, "Connections")
    for src, sv, dst, dv in connections(m.n_agents):
        vc = ET.SubElement(conns, "VariableConnection")
        ET.SubElement(vc, "Variable", {"simulator": src, "name": sv})
        ET.SubElement(vc, "Variable", {"simulator": dst, "name": dv})
    return _xml_bytes(root)


def case_fmu(
    fmu: Path,
    case: Case,
    component: str,
    target: Path,
    inputs: dict[str, float] | None = None,
) -> None:
    """Write a copy of `fmu` that runs `case` as itself with no parameter set: its defaults are
    the case's (resources/dps_parameters.json, which the model reads, and the start values of
    its modelDescription), its inputs start at the case's consistent t0 values
    (`initial_inputs`, for hosts that step before they set an input), and the case's tables
    are in its resources."""
    params = case_parameters(case)[component]
    inputs = initial_inputs(case)[component] if inputs is None else inputs
    starts = {**params, **inputs}
    with zipfile.ZipFile(fmu) as src:
        md = ET.fromstring(src.read("modelDescription.xml"))
        for sv in md.iter("ScalarVariable"):
            name = sv.get("name", "")
            if name in starts:
                typed = sv[0]
                typed.set("start", fmi_value(starts[name], typed.tag))
        ET.indent(md, space="  ")
        description = ET.tostring(md, encoding="utf-8", xml_declaration=True)
        files = case.files(component)
        added = {"modelDescription.xml", f"resources/{PARAMETERS_FILE}"}
        added |= {f"resources/{name}" for name in files}
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename not in added:
                    dst.writestr(info, src.read(info))
            dst.writestr("modelDescription.xml", description)
            document = {"case": case.name, "parameters": params, "inputs": inputs}
            dst.writestr(f"resources/{PARAMETERS_FILE}", json.dumps(document, indent=1))
            for name, source in files.items():
                dst.write(source, f"resources/{name}")


def export_case(case: Case, fmus: dict[str, Path], out_dir: Path) -> Export:
    """Write into out_dir `<case>.ssp` (SSP 1.0, the system's outputs connected),
    `<case>.flat.ssp` (the same, outputs unconnected: libcosim, ecos), `OspSystemStructure.xml`
    and the two FMUs as the case needs them (`case_fmu`), which the archives carry too."""
    out_dir = Path(out_dir)
    variables = {c: fmu_variables(fmus[c]) for c in COMPONENTS}
    for component in COMPONENTS:
        n = sum(1 for name in variables[component] if name.startswith("theta["))
        if n != case.master.n_agents:
            raise ExportError(
                f"the {component} FMU has n = {n} agents but case {case.name!r} has "
                f"n_agents = {case.master.n_agents}"
            )
    names = {c: Path(fmus[c]).name for c in COMPONENTS}
    in_archive = {c: f"resources/{names[c]}" for c in COMPONENTS}
    osp = osp_document(case, variables, names)

    copies = {}
    inputs = initial_inputs(case)
    for c in COMPONENTS:
        copies[c] = out_dir / names[c]
        with atomic_path(copies[c]) as tmp:
            case_fmu(fmus[c], case, c, tmp, inputs[c])
    archives = {}
    for suffix, connect in ((".ssp", True), (".flat.ssp", False)):
        ssd = ssd_document(
            case, variables, in_archive, system_name=case.name, connect_outputs=connect
        )
        archives[suffix] = out_dir / f"{case.name}{suffix}"
        with (
            atomic_path(archives[suffix]) as tmp,
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf,
        ):
            zf.writestr("SystemStructure.ssd", ssd)
            for c in COMPONENTS:
                # FMUs are zips already: store them as they are.
                zf.write(copies[c], in_archive[c], compress_type=zipfile.ZIP_STORED)
    osp_path = write_bytes(out_dir / OSP_FILE, osp)
    return Export(ssp=archives[".ssp"], flat_ssp=archives[".flat.ssp"], osp=osp_path, fmus=copies)
