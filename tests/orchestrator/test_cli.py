"""The `dps-cosim` command line, end to end on a short version of the paper's scenario."""

from __future__ import annotations

import json

import pytest
from fmpy.util import read_csv
from helpers import PAPER_CASES, ROOT, cli, paper_until, run_direct

from orchestrator.run.coupling import Coupling, layouts_for
from orchestrator.run.direct import direct_slave
from orchestrator.run.master import Execution, GaussSeidel
from orchestrator.run.observers import ProgressBar


def test_run_writes_results_summary_and_figures(tmp_path, paper_fmus):
    scenario = tmp_path / "short.toml"
    scenario.write_text(paper_until(2.0))
    out = tmp_path / "out"
    res = cli(
        "run",
        str(scenario),
        "--out",
        str(out),
        "--fmus",
        str(paper_fmus["plant"].parent),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    for case in PAPER_CASES:
        r = read_csv(out / case / "results.csv")
        assert r.dtype.names[0] == "time" and len(r) == 201  # one row per step, t = 0 included
        for col in ("w_norm", "theta[1]", "theta_dot[2]", "u[1]", "y[2]", "f[1]", "w_profile[101]"):
            assert col in r.dtype.names
    s = json.loads((out / "summary.json").read_text())
    assert set(s["cases"]) >= {"fixed", "mobile"} and s["engine"] == "fmi"
    assert s["cases"]["mobile"]["ratios_to_fixed"]["int_w2"] is not None
    assert (out / "summary.md").read_text().startswith("# Summary")
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert figs == [
        "agents.gif",
        "fig1_uncontrolled_surface.png",
        "fig2_mobile_surface.png",
        "fig3_norms.png",
        "fig4_profiles.png",
        "fig5_trajectories.png",
    ]
    assert "mobile" in res.stdout and "∫‖w‖²/fixed" in res.stdout


def test_run_refuses_a_bad_scenario_with_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\na1 = 0.003\ntau_max = 3\n[cases.x]\n")
    res = cli("run", str(bad), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2
    assert "unknown key 'tau_max' in table [plant]" in res.stderr.replace("\n", " ")


def test_direct_engine_runs_the_same_scenario(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(paper_until(0.5))
    res = run_direct(
        scenario, "--case", "mobile", "--no-figures", "--out", str(tmp_path / "o"), cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["engine"] == "direct"


def test_progress_bar_appears_only_for_runs_longer_than_its_delay():
    def run(delay: float) -> bool:
        bar = ProgressBar("probe", delay=delay)
        ex = Execution(
            slaves={"plant": direct_slave("plant", 2, 5), "agents": direct_slave("agents", 2)},
            coupling=Coupling.of(layouts_for(2, 5)),
            start_time=0.0,
            step_size=0.01,
            n_steps=30,
            algorithm=GaussSeidel(),
            observers=[bar],
        )
        assert ex.run() is None
        return bar.shown

    assert run(0.0) is True
    assert run(60.0) is False


def test_build_standalone_builds_into_its_folder_and_reports_sizes_and_time(
    tmp_path, monkeypatch, capsys
):
    from pathlib import Path

    from orchestrator import cli as cli_mod
    from orchestrator.fmu.build import FmuReport

    calls = []

    def fake(model, options, out, force=False):
        calls.append((model, options, out))
        return FmuReport(out / f"{model}.fmu", options.standalone, 20 << 20, 60 << 20, 4.25, True)

    monkeypatch.setattr(cli_mod, "build_fmu_report", fake)
    monkeypatch.chdir(tmp_path)
    assert cli_mod.invoke(["build", "--standalone"]) == 0
    assert {out for _, _, out in calls} == {Path("build/fmus/standalone")}
    assert all(options.standalone for _, options, _ in calls)
    out = capsys.readouterr().out
    assert "plant: build/fmus/standalone/plant.fmu (standalone): 20.0 MiB, 60.0 MiB unpacked" in out
    assert "built in 4.2 s" in out


@pytest.mark.parametrize(
    ("args", "folder"),
    [
        ([], "build/fmus"),
        (["--agents", "3"], "build/fmus/n3_K101"),
        (["--agents", "3", "--standalone"], "build/fmus/n3_K101/standalone"),
    ],
)
def test_build_puts_fmus_where_run_looks_for_them(tmp_path, monkeypatch, args, folder):
    from pathlib import Path

    from orchestrator import cli as cli_mod
    from orchestrator.fmu.build import FmuReport, fmu_folder

    calls = []

    def fake(model, options, out, force=False):
        calls.append((options, out))
        return FmuReport(out / f"{model}.fmu", options.standalone, 1 << 20, 1 << 20, 1.0, True)

    monkeypatch.setattr(cli_mod, "build_fmu_report", fake)
    monkeypatch.chdir(tmp_path)
    assert cli_mod.invoke(["build", *args]) == 0
    assert {out for _, out in calls} == {Path(folder)}
    # the folder fmus_for reads for a case of these sizes
    assert fmu_folder(Path("build/fmus"), calls[0][0]) == Path(folder)


def test_the_summary_table_heads_its_columns_with_the_report_times_and_reference():
    from orchestrator.cli import summary_table

    case = {
        "status": "ok",
        "w_norm_at": {"0": 0.3, "2.5": 0.2},
        "ratios_to_fixed": {"int_w2": 0.9, "int_u2": 1.0},
        "wall_seconds": 1.0,
    }
    summary = {
        "scenario": "s",
        "engine": "fmi",
        "cases": {"a": case},
        "claims": {"reference": "ref"},
    }
    heads = [c.header for c in summary_table(summary).columns]
    assert heads == ["case", "status", "‖w(0)‖", "‖w(2.5)‖", "∫‖w‖²/ref", "∫|u|²/ref", "wall s"]


def test_export_standalone_exports_the_standalone_build(tmp_path, monkeypatch, paper_fmus):
    from orchestrator import cli as cli_mod
    from orchestrator.run import runner

    asked = []

    def fake(case, fmu_dir, *, standalone=False):
        asked.append(standalone)
        return paper_fmus

    monkeypatch.setattr(runner, "fmus_for", fake)
    args = ["export", str(ROOT / "scenarios" / "paper.toml"), "--case", "mobile"]
    assert cli_mod.invoke([*args, "--out", str(tmp_path / "a"), "--standalone"]) == 0
    assert cli_mod.invoke([*args, "--out", str(tmp_path / "b")]) == 0
    assert asked == [True, False]
    assert (tmp_path / "a" / "mobile.ssp").is_file()
