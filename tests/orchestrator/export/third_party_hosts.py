"""Run an exported system in a third-party master and write what it recorded as a CSV.

The tests run this as a script, in a subprocess: a master that crashes (SIGFPE, a C++ abort)
then fails one test instead of the whole pytest process, and libcosim's worker threads never
share an interpreter with pytest.

    python third_party_hosts.py libcosim OSP_OR_SSP OUT_CSV N_STEPS NAME...
    python third_party_hosts.py ecos SSP OUT_CSV N_STEPS STEP PARAMETER_SET NAME...

NAMEs are `component.variable` (e.g. `plant.w_norm`, `agents.u[1]`). The CSV has a `time`
column and one column per NAME, with 17 significant digits.

- libcosim (libcosimpy): `CosimExecution.from_osp_config_file` for an OspSystemStructure.xml,
  `from_ssp_file` for an .ssp; a last-value observer is read after each `step()`. libcosim
  initialises in its first step, so the rows are t1..tN (no t0 row).
- ecos (ecospy, the same C++ library as the `ecos` command line): `EcosSimulation(step,
  ssp_path)`, `init(0, PARAMETER_SET)`, then `get_real("component::variable")` at t0 and after
  each `step()`, with full precision (the command line's CSV has six decimals).
"""

from __future__ import annotations

import sys
from pathlib import Path


def _write(path: Path, names: list[str], rows: list[list[float]]) -> None:
    lines = [",".join(["time", *names])]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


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


def main(argv: list[str]) -> None:
    host = argv[0]
    if host == "libcosim":
        run_libcosim(Path(argv[1]), Path(argv[2]), int(argv[3]), argv[4:])
    elif host == "ecos":
        run_ecos(Path(argv[1]), Path(argv[2]), int(argv[3]), float(argv[4]), argv[5], argv[6:])
    else:
        raise SystemExit(f"unknown host {host!r}")


if __name__ == "__main__":
    main(sys.argv[1:])
