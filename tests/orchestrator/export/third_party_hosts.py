"""Run an exported case in a third-party master and write what it recorded as a CSV.

The tests run this as a script, in a subprocess: a master that crashes (SIGFPE, a C++ abort)
then fails one test instead of the whole pytest process, libcosim's worker threads never share
an interpreter with pytest, and cofmupy runs in the interpreter of its own venv (it pins
pythonfmu and fmpy). Only the standard library, numpy, fmpy and the host are imported here.

    python third_party_hosts.py libcosim     OSP_OR_SSP OUT N_STEPS NAME...
    python third_party_hosts.py ecos         SSP OUT N_STEPS STEP PARAMETER_SET NAME...
    python third_party_hosts.py fmucontainer SSP OUT N_STEPS STEP MODE
    python third_party_hosts.py cofmupy      SSP OUT N_STEPS STEP
    python third_party_hosts.py sofirpy      SSP OUT N_STEPS STEP

NAMEs are `component.variable` (e.g. `plant.w_norm`, `agents.u[1]`). The CSV has a `time`
column and one column per recorded variable (`component.variable`, or the system output's
name for a container), with 17 significant digits. Each host is used as its documentation
says, with what a user has from `dps-cosim export`: the .ssp, or the FMUs beside it.

- libcosim (libcosimpy): `CosimExecution.from_osp_config_file` for an OspSystemStructure.xml,
  `from_ssp_file` for an .ssp; a last-value observer is read after each `step()`. libcosim
  initialises in its first step, so the rows are t1..tN (no t0 row).
- ecos (ecospy, the same C++ library as the `ecos` command line): `EcosSimulation(step,
  ssp_path)`, `init(0, PARAMETER_SET)`, then `get_real("component::variable")` at t0 and after
  each `step()`, with full precision (the command line's CSV has six decimals).
- fmucontainer (fmu-manipulation-toolbox): `fmucontainer -container CASE.ssp:STEP` (MODE
  `sequential` adds `-sequential`, which 2.0 ignores for an .ssp) in a scratch folder beside
  OUT, the container run with `fmpy.simulate_fmu`; its outputs are the .ssp's system
  outputs. Rows t0..tN.
- cofmupy: a configuration written from the .ssp's connections, each FMU's "initialization"
  holding its inputs' start values (cofmupy starts every input at 0 otherwise);
  `Coordinator.start`, then `do_step(STEP)` N times. cofmupy records under t_k the outputs
  after the step from t_k: written here under t_(k+1), so rows are t1..tN.
- sofirpy: `sofirpy.simulate` with `connections_config` written from the .ssp's connections
  in their order, grouped by the input's component; no start values (the exported FMUs'
  defaults are the case). Rows t0..tN.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"


def _write(path: Path, names: list[str], rows: list[list[float]]) -> None:
    lines = [",".join(["time", *names])]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _ssd(ssp: Path) -> ET.Element:
    with zipfile.ZipFile(ssp) as z:
        return ET.fromstring(z.read("SystemStructure.ssd"))


def _fmu_paths(ssp: Path) -> dict[str, Path]:
    """component -> the exported FMU beside the .ssp (the one its archive also carries)."""
    return {
        c.get("name"): ssp.parent / Path(c.get("source")).name
        for c in _ssd(ssp).iter(f"{SSD}Component")
    }


def _connections(ssp: Path) -> list[tuple[str, str, str, str]]:
    """(start element, start connector, end element, end connector) between components."""
    return [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in _ssd(ssp).iter(f"{SSD}Connection")
        if c.get("startElement") and c.get("endElement")
    ]


def run_libcosim(system: Path, out: Path, n_steps: int, names: list[str]) -> None:
    """Step the exported system in libcosim and record NAMEs after each step."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    if system.suffix == ".ssp":
        execution = CosimExecution.from_ssp_file(str(system))
    else:
        execution = CosimExecution.from_osp_config_file(str(system))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    refs = {
        name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
        for name, i in index.items()
    }
    wanted = [n.split(".", 1) for n in names]
    rows = []
    for _ in range(n_steps):
        if not execution.step():
            raise SystemExit(f"libcosim: a step failed at t = {len(rows)} steps")
        t = execution.status().current_time * 1e-9  # libcosim's clock is in nanoseconds
        row = [t]
        for component, variable in wanted:
            row += observer.last_real_values(index[component], [refs[component][variable]])
        rows.append(row)
    _write(out, names, rows)


def run_ecos(
    ssp: Path, out: Path, n_steps: int, step: float, parameter_set: str, names: list[str]
) -> None:
    """Initialise the .ssp in ecos with its parameter set, record NAMEs at t0 and each step."""
    from ecospy import EcosSimulation

    ids = [n.replace(".", "::", 1) for n in names]
    sim = EcosSimulation(step, ssp_path=str(ssp))
    if not sim.init(0.0, parameter_set):
        raise SystemExit("ecos: init failed")
    rows = [[sim.get_time(), *(sim.get_real(i) for i in ids)]]
    for _ in range(n_steps):
        t = sim.step()
        rows.append([t, *(sim.get_real(i) for i in ids)])
    sim.terminate()
    _write(out, names, rows)


def run_fmucontainer(ssp: Path, out: Path, n_steps: int, step: float, mode: str) -> None:
    """Build a container FMU from the .ssp with fmucontainer, and simulate it with fmpy."""
    import fmpy
    import numpy as np

    work = out.with_suffix(".container")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    shutil.copyfile(ssp, work / ssp.name)
    command = [str(Path(sys.executable).with_name("fmucontainer"))]
    command += ["-container", f"{ssp.name}:{step!r}"]
    if mode == "sequential":
        command.append("-sequential")
    res = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=300)
    log = res.stdout + res.stderr
    (work / "fmucontainer.log").write_text(log, encoding="utf-8")
    if res.returncode != 0 or "ERROR" in log:
        raise SystemExit(f"fmucontainer failed ({res.returncode}):\n{log}")
    container = work / f"{ssp.name.removesuffix('.ssp')}.fmu"
    md = fmpy.read_model_description(str(container))
    names = [v.name for v in md.modelVariables if v.causality == "output"]
    if not names:
        raise SystemExit(f"the container has no outputs:\n{log}")
    result = fmpy.simulate_fmu(
        str(container),
        start_time=0.0,
        stop_time=n_steps * step,
        step_size=step,
        output_interval=step,
        output=names,
    )
    rows = np.column_stack([result["time"], *(result[n] for n in names)])
    _write(out, names, rows.tolist())


def run_cofmupy(ssp: Path, out: Path, n_steps: int, step: float) -> None:
    """The two FMUs in cofmupy's Jacobi master, their inputs started at their start values."""
    import fmpy
    from cofmupy import Coordinator

    paths = _fmu_paths(ssp)
    initialization = {}
    for component, path in paths.items():
        md = fmpy.read_model_description(str(path))
        initialization[component] = {
            v.name: float(v.start) for v in md.modelVariables if v.causality == "input"
        }
    config = {
        "fmus": [
            {"id": c, "path": str(p.resolve()), "initialization": initialization[c]}
            for c, p in paths.items()
        ],
        "connections": [
            {"source": {"id": a, "variable": av}, "target": {"id": b, "variable": bv}}
            for a, av, b, bv in _connections(ssp)
        ],
        "cosim_method": "jacobi",
        "iterative": False,
    }
    config_path = out.with_suffix(".cofmupy.json")
    config_path.write_text(json.dumps(config, indent=1), encoding="utf-8")
    coordinator = Coordinator()
    coordinator.start(str(config_path))
    for _ in range(n_steps):  # not run_simulation: it sums the step in floating point
        coordinator.do_step(step)
    results = coordinator.get_results()
    keys = [k for k in results if isinstance(k, tuple) and not k[1].startswith("w_profile")]
    names = [f"{c}.{v}" for c, v in keys]
    rows = [
        [float(t) + step, *(float(results[k][j]) for k in keys)]
        for j, t in enumerate(results["time"])
    ]
    _write(out, names, rows)


def run_sofirpy(ssp: Path, out: Path, n_steps: int, step: float) -> None:
    """The two FMUs in sofirpy, connected as the .ssp connects them, nothing else set."""
    import fmpy
    import sofirpy

    paths = _fmu_paths(ssp)
    connections: dict[str, list[dict[str, str]]] = {}
    for a, av, b, bv in _connections(ssp):
        connections.setdefault(b, []).append(
            {"parameter_name": bv, "connect_to_system": a, "connect_to_external_parameter": av}
        )
    log = {}
    for component, path in paths.items():
        md = fmpy.read_model_description(str(path))
        log[component] = [
            v.name
            for v in md.modelVariables
            if v.causality == "output" and not v.name.startswith("w_profile")
        ]
    frame = sofirpy.simulate(
        stop_time=n_steps * step,
        step_size=step,
        fmu_paths={c: str(p) for c, p in paths.items()},
        connections_config=connections,
        parameters_to_log=log,
    )
    names = [c for c in frame.columns if c != "time"]
    rows = [[float(v) for v in row] for row in frame[["time", *names]].to_numpy()]
    _write(out, names, rows)


def main(argv: list[str]) -> None:
    host, system, out, n = argv[0], Path(argv[1]), Path(argv[2]), int(argv[3])
    if host == "libcosim":
        run_libcosim(system, out, n, argv[4:])
    elif host == "ecos":
        run_ecos(system, out, n, float(argv[4]), argv[5], argv[6:])
    elif host == "fmucontainer":
        run_fmucontainer(system, out, n, float(argv[4]), argv[5])
    elif host == "cofmupy":
        run_cofmupy(system, out, n, float(argv[4]))
    elif host == "sofirpy":
        run_sofirpy(system, out, n, float(argv[4]))
    else:
        raise SystemExit(f"unknown host {host!r}")


if __name__ == "__main__":
    main(sys.argv[1:])
