"""`dps-cosim export`: the SSP archive and the OSP system structure of a case, read back."""

from __future__ import annotations

import dataclasses
import sys
import zipfile
from xml.etree import ElementTree as ET

import fmpy
import pytest
from helpers import PAPER, cli

from orchestrator.config.scenario import SPECS, load_scenario
from orchestrator.export.systems import OMS, OSP, OSP_SSP, SSC, SSD, SSV, ExportError, export_case
from orchestrator.run import runner

NS = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP_SSP, "oms": OMS, "o": OSP}


@pytest.fixture(scope="module")
def case():
    return load_scenario(PAPER).case("mobile_tau_varying")


@pytest.fixture(scope="module")
def exported(case, paper_fmus, tmp_path_factory):
    return export_case(case, paper_fmus, tmp_path_factory.mktemp("export"))


def parsed_value(text: str, fmi_type: str):
    if fmi_type == "Real":
        return float(text)
    if fmi_type == "Integer":
        return int(text)
    return text


def with_codes(params):
    """A case's parameters as the export writes them: every choice also as its code."""
    out = dict(params)
    for spec in (*SPECS["plant"].values(), *SPECS["agents"].values()):
        if spec.choices and spec.name in params:
            out[spec.name + "_code"] = spec.choices.index(params[spec.name]) + 1
    return out


def test_ssp_archive_holds_the_system_the_fmus_and_the_case(case, exported, paper_fmus):
    with zipfile.ZipFile(exported.ssp) as zf:
        assert sorted(zf.namelist()) == [
            "SystemStructure.ssd",
            "resources/DpsAgents.fmu",
            "resources/DpsPlant.fmu",
        ]
        # The FMUs as exported for the case (its defaults inside), the same as beside the OSP.
        for model, name in (("plant", "DpsPlant.fmu"), ("agents", "DpsAgents.fmu")):
            assert zf.read(f"resources/{name}") == exported.fmus[model].read_bytes()
        text = zf.read("SystemStructure.ssd").decode()
    # libcosim and ecos match the prefixes literally.
    for prefix, uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP_SSP), ("oms", OMS)):
        assert f'xmlns:{prefix}="{uri}"' in text
    root = ET.fromstring(text)
    assert root.get("version") == "1.0"
    comps = {c.get("name"): c for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    assert list(comps) == ["plant", "agents"]
    assert comps["plant"].get("source") == "resources/DpsPlant.fmu"
    assert {c.get("type") for c in comps.values()} == {"application/x-fmu-sharedlibrary"}

    def connector(comp, name):
        (c,) = [
            x
            for x in comps[comp].iterfind("ssd:Connectors/ssd:Connector", NS)
            if x.get("name") == name
        ]
        (t,) = list(c)
        return c.get("kind"), t.tag.split("}")[1]

    assert connector("plant", "theta[2]") == ("input", "Real")
    assert connector("plant", "w_profile[101]") == ("output", "Real")
    assert connector("agents", "u[1]") == ("output", "Real")
    assert connector("plant", "n_cells") == ("parameter", "Integer")
    assert connector("agents", "law") == ("parameter", "String")
    assert connector("agents", "law_code") == ("parameter", "Integer")
    for comp, params in (("plant", with_codes(case.plant)), ("agents", with_codes(case.agents))):
        (pset,) = comps[comp].findall(
            "ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet", NS
        )
        assert pset.get("name") == case.name
        got = {}
        for p in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
            (typed,) = list(p)
            fmi_type = typed.tag.split("}")[1]
            assert connector(comp, p.get("name")) == ("parameter", fmi_type)
            got[p.get("name")] = parsed_value(typed.get("value"), fmi_type)
        # Every parameter of the case, with its value; ∞ as the largest double (export.py).
        want = {k: sys.float_info.max if v == float("inf") else v for k, v in params.items()}
        assert got == want
    assert got["R"] == sys.float_info.max and case.agents["R"] == float("inf")
    conns = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    ends = {
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in conns
    }
    # 6 per agent between the components, and the system's own outputs (no endElement).
    assert len(conns) == len(ends) == 6 * 2 + 1 + 3 * 2
    assert ("agents", "theta_dot[2]", "plant", "theta_dot[2]") in ends
    assert ("plant", "w_plus[1]", "agents", "w_plus[1]") in ends
    assert ("plant", "w_norm", None, "w_norm") in ends and ("agents", "u[2]", None, "u[2]") in ends
    outputs = root.findall("ssd:System/ssd:Connectors/ssd:Connector", NS)
    assert {c.get("name") for c in outputs} == {e[3] for e in ends if e[2] is None}
    assert {c.get("kind") for c in outputs} == {"output"}
    # The flat variant (libcosim, ecos): the same, its outputs declared but not connected.
    with zipfile.ZipFile(exported.flat_ssp) as zf:
        flat = ET.fromstring(zf.read("SystemStructure.ssd"))
    flat_conns = flat.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    assert len(flat_conns) == 12 and all(c.get("endElement") for c in flat_conns)
    assert len(flat.findall("ssd:System/ssd:Connectors/ssd:Connector", NS)) == len(outputs)
    ex = root.find("ssd:DefaultExperiment", NS)
    assert (float(ex.get("startTime")), float(ex.get("stopTime"))) == (0.0, 20.0)
    fixed = ex.find(
        "ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"
        "/osp:Algorithm/osp:FixedStepAlgorithm",
        NS,
    )
    assert float(fixed.get("baseStepSize")) == 0.01
    oms = root.find(
        "ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']"
        "/oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
        NS,
    )
    assert oms.get("description") == "oms-ma" and float(oms.get("stepSize")) == 0.01


def test_osp_file_follows_libcosims_schema_order_with_typed_initial_values(case, exported):
    root = ET.parse(exported.osp).getroot()
    assert root.tag == f"{{{OSP}}}OspSystemStructure" and root.get("version") == "0.1"
    assert [c.tag.split("}")[1] for c in root] == [
        "StartTime",
        "EndTime",
        "BaseStepSize",
        "Algorithm",
        "Simulators",
        "Connections",
    ]
    assert root.findtext("o:Algorithm", namespaces=NS) == "fixedStep"
    assert float(root.findtext("o:BaseStepSize", namespaces=NS)) == 0.01
    sims = {s.get("name"): s for s in root.findall("o:Simulators/o:Simulator", NS)}
    assert {n: s.get("source") for n, s in sims.items()} == {
        "plant": "DpsPlant.fmu",
        "agents": "DpsAgents.fmu",
    }
    for model in ("plant", "agents"):
        assert (exported.osp.parent / sims[model].get("source")).is_file()
    for comp, params in (("plant", case.plant), ("agents", case.agents)):
        got = {}
        for iv in sims[comp].iterfind("o:InitialValues/o:InitialValue", NS):
            (typed,) = list(iv)
            got[iv.get("variable")] = parsed_value(typed.get("value"), typed.tag.split("}")[1])
        assert got == with_codes(params)  # INF (xs:double) reads back as inf
    assert got["R"] == float("inf") and got["law"] == "theorem1"
    pairs = [
        tuple((v.get("simulator"), v.get("name")) for v in vc)
        for vc in root.findall("o:Connections/o:VariableConnection", NS)
    ]
    assert len(pairs) == 12 and (("agents", "u[2]"), ("plant", "u[2]")) in pairs
    assert not list(exported.osp.parent.glob(".*.tmp"))


def test_export_refuses_a_case_for_other_fmus(paper_fmus, tmp_path):
    case = load_scenario(PAPER).case("mobile")
    three = dataclasses.replace(case, master=dataclasses.replace(case.master, n_agents=3))
    with pytest.raises(ExportError, match="n = 2 agents"):
        export_case(three, paper_fmus, tmp_path)
    extra = dataclasses.replace(case, plant={**case.plant, "tau_max": 3.0})
    with pytest.raises(ExportError, match="no parameter 'tau_max'"):
        export_case(extra, paper_fmus, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_export_command_writes_the_default_folder(paper_fmus, tmp_path):
    fmu_dir = str(paper_fmus["plant"].parent)
    res = cli(
        "export",
        str(PAPER),
        "--case",
        "fixed",
        "--fmus",
        fmu_dir,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    out = tmp_path / "results" / "paper" / "export" / "fixed"
    assert sorted(p.name for p in out.iterdir()) == [
        "DpsAgents.fmu",
        "DpsPlant.fmu",
        "OspSystemStructure.xml",
        "fixed.flat.ssp",
        "fixed.ssp",
    ]
    assert "--parameterSet fixed" in res.stdout.replace("\n", " ")
    bad = cli("export", str(PAPER), "--case", "nope", cwd=tmp_path)
    assert bad.returncode == 2
    assert "no case 'nope'" in bad.stderr.replace("\n", " ")


def test_an_exported_fmu_runs_its_case_with_no_parameter_set(case, exported):
    """The FMUs beside the OSP (and in the archives) have the case's values as their defaults:
    in the modelDescription's start values and in the model itself."""
    from fmu_helpers import start

    md = {
        v.name: v.start
        for v in fmpy.read_model_description(str(exported.fmus["plant"])).modelVariables
    }
    assert md["delay_profile"] == "sine" and int(md["delay_profile_code"]) == 2
    assert float(md["tau_amp"]) == case.plant["tau_amp"] == 0.5
    fmu = start(exported.fmus["plant"])  # sets nothing
    vr = fmu.vr
    code, cells = fmu.call(
        "get", lambda: fmu.slave.getInteger([vr["delay_profile_code"], vr["n_cells"]])
    )
    assert list(fmu.get(("tau_amp",))) == [0.5]
    assert (code, cells) == (2, case.plant["n_cells"])
    fmu.free()


def test_an_exported_fmus_inputs_start_at_the_cases_consistent_t0_values(
    case, exported, paper_fmus
):
    """A host that steps before it sets an input (sofirpy) starts from what our master's
    initialisation would have set: the input start values are the fmi engine's t0 inputs."""
    from fmu_helpers import start

    short = dataclasses.replace(case, master=dataclasses.replace(case.master, stop_time=0.01))
    run = runner.run_case(short, "fmi", paper_fmus)
    assert run.ok, run.error
    t0 = run.result[0]
    for component, link_inputs in (("plant", ("theta", "theta_dot", "u")), ("agents", ("y",))):
        md = fmpy.read_model_description(str(exported.fmus[component]))
        inputs = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
        for name, value in inputs.items():
            base = name.split("[")[0]
            if base in link_inputs:  # recorded by our master under the same name
                assert value == t0[name], (component, name)
        fmu = start(exported.fmus[component])  # sets nothing: the model holds them too
        assert list(fmu.get(tuple(inputs))) == list(inputs.values())
        fmu.free()
    assert t0["u[1]"] != 0.0  # u0 = −Γ y0: not the FMU's generic start value
