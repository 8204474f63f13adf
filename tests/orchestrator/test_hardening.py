"""The command line against bad files, as an attacker or a careless user would give them: each
is refused (exit 2, one line, no traceback) or survived, nothing is written outside --out, and
no file's content reaches the output. Numbered as the defects of the hardening issue."""

from __future__ import annotations

import os
import shutil
import stat
import zipfile
from pathlib import Path

import pytest
from helpers import PAPER, ROOT, cli, paper_until, run_direct

from orchestrator.config.scenario import load_scenario
from orchestrator.files import TMP_MARK, atomic_path, remove_stale

SHORT = paper_until(0.05)


def scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


def refused(res, *phrases: str) -> None:
    """Exit 2 with the phrases on stderr, and no Python traceback anywhere."""
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr, res.stderr
    for phrase in phrases:
        assert phrase in res.stderr, res.stderr


def tree(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")} if folder.exists() else set()


# -- 1. output that escapes --out ----------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    [
        '[cases."../../ESCAPED_CASE"]\n',
        '[cases."/tmp/ESCAPED_ABS"]\n',
        '[scenario]\nname = "../../../X"\n[cases.a]\n',
        '[cases."a/b"]\n',
        '[cases.".hidden"]\n',
    ],
)
def test_names_that_are_not_one_safe_path_component_are_refused(tmp_path, text):
    work = tmp_path / "deep" / "er" / "work"
    work.mkdir(parents=True)
    path = scenario(work, "[master]\nstop_time = 0.05\n" + text)
    before = tree(tmp_path)
    res = run_direct(path, "--out", str(work / "out"), cwd=work)
    refused(res, "is refused: a name is 1 to 100 letters, digits")
    assert tree(tmp_path) - before == set()
    assert not Path("/tmp/ESCAPED_ABS").exists()


def test_a_sweep_name_that_escapes_is_refused(tmp_path):
    path = tmp_path / "w.toml"
    path.write_text(
        f'[sweep]\nname = "../../ESCAPED"\nscenario = "{PAPER}"\ncase = "mobile"\n'
        '[parameters]\n"agents.p" = [1.0]\n'
    )
    refused(cli("sweep", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path), "[sweep] name")
    assert not (tmp_path.parent / "ESCAPED").exists()


# -- 3. resource bombs ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("extra", "phrases"),
    [
        # The reproducer ran at the old default of 200 cells: 148 GiB.
        (
            "plant = { tau = 1e6, n_cells = 200 }",
            ("the delay history needs 149 GiB", "--max-memory"),
        ),
        ("plant = { dt_max = 1e-12 }", ("internal steps of the plant", "--max-internal-steps")),
        ("agents = { dt_max = 1e-12 }", ("internal steps of the agents", "--max-internal-steps")),
        ("master = { step = 1e-300 }", ("communication steps", "--max-steps")),
        ("master = { stop_time = 1e9 }", ("communication steps", "--max-steps")),
    ],
)
def test_a_run_past_the_limits_is_refused_naming_the_limit_and_its_option(tmp_path, extra, phrases):
    text = f"[master]\nstop_time = 1.0\nstep = 0.01\n[cases.a]\n{extra}\n"
    res = run_direct(scenario(tmp_path, text), "--out", str(tmp_path / "o"), cwd=tmp_path)
    refused(res, *phrases)


@pytest.mark.parametrize(
    ("extra", "option", "low", "enough", "phrase"),
    [
        ("", "--max-steps", "5", "10", "more than the limit 5"),  # 10 steps
        # 100 internal steps of the plant
        ("plant = { dt_max = 0.001 }", "--max-internal-steps", "50", "100", "the limit 50"),
        # a history of 3.1 MiB
        ("plant = { n_cells = 2000 }", "--max-memory", "2", "4", "the limit 2 MiB"),
    ],
)
def test_a_limit_raised_on_purpose_still_works(tmp_path, extra, option, low, enough, phrase):
    text = f"[master]\nstop_time = 0.1\nstep = 0.01\n[cases.a]\n{extra}\n"
    path = scenario(tmp_path, text)
    refused(run_direct(path, option, low, "--out", str(tmp_path / "o"), cwd=tmp_path), phrase)
    res = run_direct(
        path, option, enough, "--no-figures", "--out", str(tmp_path / "o"), cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr


# -- 4. tracebacks instead of errors -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("content", "phrase"),
    [
        (b"[master]\nstop_time = \xff\xfe\n", "not UTF-8 text (line 2, column 13: byte 21"),
        ("x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nest too deeply"),
        ("[master]\nn_agents = 9223372036854775807\n[cases.a]\n", "must be in 1..64"),
        ("", "the file is empty"),
    ],
)
def test_bad_bytes_deep_nesting_huge_numbers_and_empty_files_are_one_line_errors(
    tmp_path, content, phrase
):
    res = run_direct(scenario(tmp_path, content), "--out", str(tmp_path / "o"), cwd=tmp_path)
    refused(res, phrase)
    assert len(res.stderr.strip().splitlines()) <= 3, res.stderr  # one message, wrapped at most


@pytest.mark.parametrize("target", ["dir", "/dev/zero", "big"])
def test_a_sweep_whose_scenario_is_not_a_small_regular_file_is_refused(tmp_path, target):
    if target == "dir":
        (tmp_path / "dir").mkdir()
    if target == "big":
        (tmp_path / "big").write_bytes(b"#" * (2 << 20))
    path = tmp_path / "w.toml"
    path.write_text(f'[sweep]\nscenario = "{target}"\n[parameters]\n"agents.p" = [1.0]\n')
    phrase = "larger than 1 MiB" if target == "big" else "is not a regular file"
    refused(cli("sweep", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path), phrase)


@pytest.mark.parametrize(
    ("member", "mode"), [("/abs/evil.txt", 0o100644), ("resources/link", 0o120777)]
)
def test_an_fmu_archive_with_an_absolute_or_link_member_is_refused(
    tmp_path, paper_fmus, member, mode
):
    fmus = tmp_path / "crafted"
    shutil.copytree(paper_fmus["plant"].parent, fmus)
    with zipfile.ZipFile(fmus / "DpsPlant.fmu", "a") as zf:
        info = zipfile.ZipInfo(member)
        info.external_attr = mode << 16
        zf.writestr(info, "/etc/passwd")
    path = scenario(tmp_path, SHORT)
    res = cli(
        "run",
        str(path),
        "--case",
        "fixed",
        "--fmus",
        str(fmus),
        "--out",
        str(tmp_path / "o"),
        cwd=tmp_path,
    )
    refused(res, "FMU refused", repr(member))
    assert not Path("/abs/evil.txt").exists()


# -- 5. messages altered by Rich markup and emoji --------------------------------------------------------
@pytest.mark.parametrize("law", ["fast:x:slow :thumbs_up:", "daemon:x:1", "[red]x[/red]"])
def test_user_values_are_printed_as_they_are(tmp_path, law):
    res = run_direct(scenario(tmp_path, f'[cases.a]\nagents = {{ law = "{law}" }}\n'), cwd=tmp_path)
    refused(res, f"unknown value {law!r}")
    assert "❌" not in res.stderr and "👍" not in res.stderr


# -- 6. coupled parameters that disagree ------------------------------------------------------------------
def test_a_parameter_both_fmus_hold_must_agree(tmp_path):
    text = SHORT + "\n[cases.bad_l]\nagents = { l = 2.0 }\n"
    res = run_direct(
        scenario(tmp_path, text),
        "--case",
        "bad_l",
        "--no-figures",
        "--out",
        str(tmp_path / "o"),
        cwd=tmp_path,
    )
    # refused when the file is read, before anything runs
    assert res.returncode == 2, res.stdout + res.stderr
    assert "plant.l = 1 and agents.l = 2 differ" in " ".join(res.stderr.split())
    assert not (tmp_path / "o").exists()


def test_every_parameter_both_fmus_hold_is_checked_or_is_their_own_numerics():
    from orchestrator.run.coupling import MODEL_CLASSES, OWN_NUMERICS, SHARED_PARAMETERS

    held = [
        {v.name for v in model.variables if v.causality == "parameter"}
        for model in MODEL_CLASSES.values()
    ]
    both = held[0] & held[1]
    assert {"l", "eps"} <= set(SHARED_PARAMETERS)
    assert set(SHARED_PARAMETERS) | OWN_NUMERICS == both


def test_the_master_also_refuses_fmus_that_disagree(paper_fmus):
    """The same check on what the FMUs report, for values set behind the scenario's back."""
    import dataclasses

    from orchestrator.run.runner import run_case

    case = load_scenario(PAPER).case("mobile")
    bad = dataclasses.replace(case, agents={**case.agents, "l": 2.0})
    run = run_case(bad, "fmi", paper_fmus)
    assert not run.ok and "the plant's l = 1 and the agents' l = 2 differ" in str(run.error)


# -- 7. files left half-done or behind -----------------------------------------------------------------------
def test_a_failed_write_leaves_no_file_under_its_final_name(tmp_path):
    target = tmp_path / "fig.png"

    def draw_and_die() -> None:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"\x89PNG half")
            raise RuntimeError("killed while drawing")

    with pytest.raises(RuntimeError):
        draw_and_die()
    assert list(tmp_path.iterdir()) == []


def test_results_get_the_umask_mode_not_0600(tmp_path):
    path = scenario(tmp_path, SHORT)
    old = os.umask(0o022)
    try:
        res = run_direct(
            path, "--case", "fixed", "--no-figures", "--out", str(tmp_path / "o"), cwd=tmp_path
        )
    finally:
        os.umask(old)
    assert res.returncode == 0, res.stderr
    for name in ("fixed/results.csv", "summary.json", "summary.md"):
        assert stat.S_IMODE((tmp_path / "o" / name).stat().st_mode) == 0o644, name


def test_stale_temporary_files_and_dead_processes_extractions_are_removed(tmp_path):
    from orchestrator.fmu import extract

    (tmp_path / f".results.csv.123.abcd{TMP_MARK}.csv").write_text("half")
    (tmp_path / "keep.csv").write_text("whole")
    assert [p.name for p in remove_stale(tmp_path)] == [f".results.csv.123.abcd{TMP_MARK}.csv"]
    dead = tmp_path / "dps_fmus_999999999_x"
    mine = tmp_path / f"dps_fmus_{os.getpid()}_y"
    dead.mkdir()
    mine.mkdir()
    assert extract.remove_stale(tmp_path) == [dead]
    assert mine.is_dir() and (tmp_path / "keep.csv").is_file()


def _hidden_temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(f".*{TMP_MARK}*") if p.is_file()]


def _whole(path: Path) -> None:
    """`path` is a complete file of its kind (AssertionError or a parse error otherwise)."""
    import json

    import numpy as np
    import PIL.Image

    assert path.stat().st_size > 0, path
    if path.suffix in (".png", ".gif"):
        with PIL.Image.open(path) as image:
            for frame in range(getattr(image, "n_frames", 1)):
                image.seek(frame)
                image.load()
    elif path.suffix == ".json":
        json.loads(path.read_text())
    elif path.suffix == ".csv":
        rows = np.genfromtxt(path, delimiter=",", names=True)
        assert rows.size >= 1 and np.isfinite(rows["time"]).all(), path


@pytest.mark.parametrize("phase", ["results", "figures", "gif"])
def test_a_run_killed_while_writing_leaves_whole_files_and_the_next_run_cleans_up(
    phase, tmp_path, paper_fmus
):
    """SIGKILL the moment a temporary file of the phase appears (a write under way): every
    file under its final name is whole; the next run removes the temporaries and the killed
    process's FMU extraction."""
    import subprocess
    import sys
    import time

    text = SHORT.replace("[cases.mobile]", "[cases.mobile]").replace(
        "stop_time = 0.05", "stop_time = 0.3"
    )
    path = scenario(tmp_path, text)
    out, temp = tmp_path / "o", tmp_path / "tmp"
    temp.mkdir()
    fmus = Path(next(iter(paper_fmus.values()))).parent
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out)]
    command += ["--fmus", str(fmus)]
    env = {**os.environ, "TMPDIR": str(temp)}
    wanted = {"results": ".results.csv", "figures": ".png", "gif": ".agents.gif"}[phase]
    proc = subprocess.Popen(
        command, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 300
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if out.is_dir() and any(wanted in p.name for p in _hidden_temporaries(out)):
                proc.kill()
                break
            time.sleep(0.001)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -9, f"the run ended ({proc.returncode}) before a {phase} write"
    assert _hidden_temporaries(out), "killed during a write, so a temporary was left"
    for f in out.rglob("*"):
        if f.is_file() and not f.name.startswith("."):
            _whole(f)
    assert any(p.name.startswith(f"dps_fmus_{proc.pid}_") for p in temp.iterdir())

    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert _hidden_temporaries(out) == []
    assert not any(p.name.startswith(f"dps_fmus_{proc.pid}_") for p in temp.iterdir())
    for f in out.rglob("*"):
        if f.is_file():
            _whole(f)


def test_the_repository_has_no_escaped_files():
    # The tests above run in tmp_path; none may write next to the project.
    assert not list(ROOT.glob("ESCAPED*")) and not list(ROOT.parent.glob("ESCAPED*"))


# -- 2. a file's content in the errors ------------------------------------------------------------------
SECRET = "daemon:x:1:1:the secret content:/usr/sbin:/usr/sbin/nologin"


def table_case(table: str) -> str:
    return SHORT + f'\n[cases.tab]\nplant = {{ history = "table", history_table = "{table}" }}\n'


def test_a_table_outside_the_scenarios_folder_is_refused_unread(tmp_path):
    res = run_direct(scenario(tmp_path, table_case("/etc/passwd")), "--case", "tab", cwd=tmp_path)
    refused(res, "history_table", "is outside")
    assert "daemon:" not in res.stderr and "root:x:" not in res.stderr


@pytest.mark.parametrize("name", ["table.csv", "manifest.csv"])
def test_a_table_that_does_not_parse_is_named_with_line_and_column_never_its_content(
    tmp_path, name
):
    (tmp_path / name).write_text(f"t, 0.0, 1.0\n{SECRET}\n")
    res = run_direct(scenario(tmp_path, table_case(name)), "--case", "tab", cwd=tmp_path)
    refused(res, f"{name}: line 2, column 1: not a number")
    assert "the secret content" not in res.stderr and "daemon" not in res.stderr


def test_a_sweep_over_a_table_that_does_not_parse_never_shows_its_content(tmp_path):
    """The issue's sweep case: a table named manifest.csv (as a sweep's own output is), read
    for each sample; the console and the sweep's manifest name the line, never the content."""
    (tmp_path / "manifest.csv").write_text(f"t, 0.0, 1.0\n{SECRET}\n")
    scenario(tmp_path, SHORT, "paper.toml")
    path = tmp_path / "w.toml"
    path.write_text(
        '[sweep]\nscenario = "paper.toml"\ncase = "mobile"\n'
        '[overrides]\n"plant.history" = "table"\n"plant.history_table" = "manifest.csv"\n'
        '[parameters]\n"agents.p" = [1.0, 2.0]\n'
    )
    out = tmp_path / "o"
    res = cli("sweep", str(path), "--out", str(out), "--workers", "1", cwd=tmp_path)
    shown = res.stdout + res.stderr
    assert "manifest.csv: line 2, column 1: not a number" in " ".join(shown.split()), shown
    written = "".join(p.read_text(errors="replace") for p in out.rglob("*") if p.is_file())
    for text in (shown, written):
        assert "the secret content" not in text and "daemon" not in text


def test_a_folder_named_with_tables_may_be_read_and_its_content_still_never_shown(tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "bad.csv").write_text(f"t, {SECRET}\n0, 1\n")
    work = tmp_path / "work"
    work.mkdir()
    path = scenario(work, table_case(str(outside / "bad.csv")))
    refused(run_direct(path, "--case", "tab", cwd=work), "outside")
    res = run_direct(path, "--case", "tab", "--tables", str(outside), cwd=work)
    refused(res, "bad.csv: line 1, column 2: not a number")
    assert "the secret content" not in res.stderr


def test_a_good_table_runs_the_same_in_both_engines_and_travels_in_the_export(tmp_path, paper_fmus):
    import numpy as np
    from fmpy.util import read_csv

    xs = np.linspace(0.0, 1.0, 11)
    rows = [", ".join(["t", *(f"{x:g}" for x in xs)])]
    for t in (-2.0, 0.0):
        rows.append(", ".join([f"{t:g}", *(f"{np.sin(np.pi * x) * (1 + t / 4):.6f}" for x in xs)]))
    (tmp_path / "phi.csv").write_text("\n".join(rows) + "\n")
    path = scenario(tmp_path, table_case("phi.csv"))
    fmus = str(paper_fmus["plant"].parent)
    for engine in ("fmi", "direct"):
        res = cli(
            "run",
            str(path),
            "--case",
            "tab",
            "--engine",
            engine,
            "--fmus",
            fmus,
            "--no-figures",
            "--out",
            str(tmp_path / engine),
            cwd=tmp_path,
        )
        assert res.returncode == 0, res.stdout + res.stderr
    a = read_csv(tmp_path / "fmi" / "tab" / "results.csv")
    b = read_csv(tmp_path / "direct" / "tab" / "results.csv")
    # The same table in both engines: the same field at t0, then the direct engine's finer
    # coupling (8 substeps) differs from the FMI master's by far less than the field changes.
    assert a["w_norm"][0] > 0.1 and a["w_norm"][0] == b["w_norm"][0]
    assert np.allclose(a["w_norm"], b["w_norm"], rtol=1e-4)
    res = cli(
        "export",
        str(path),
        "--case",
        "tab",
        "--fmus",
        fmus,
        "--out",
        str(tmp_path / "x"),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    with zipfile.ZipFile(tmp_path / "x" / "DpsPlant.fmu") as z:
        tables = [n for n in z.namelist() if n.startswith("resources/tables/")]
    assert len(tables) == 1 and tables[0].endswith(".csv")
