"""A fuzz worker: ``python -m fuzz.worker CATALOGUE RESULT_FD WATCHDOG WORKDIR``.

Extracts every FMU of the catalogue once (into WORKDIR), then reads trials (one JSON object per line) from
stdin and writes one JSON result per line to the file descriptor RESULT_FD; the first line
written is {"ready": …}. Its own stdout goes to stderr, so nothing an FMU prints can garble the
results. faulthandler writes the Python stack of a crash, and of a trial that runs close to
the watchdog, to stderr, where the supervisor picks it up.

It never imports the project's `fmus` package (see catalogue.py): the FMUs run their own copy.
"""

from __future__ import annotations

import ctypes
import faulthandler
import json
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from fuzz import host
from fuzz.host import Fmu
from fuzz.kinds import KINDS, prepare
from fuzz.trials import Trial
from fuzz.verdict import Stop


def _self_test(kind: str) -> None:
    """Kinds that exist to show the supervisor catches what it must."""
    if kind == "selftest_crash":
        ctypes.string_at(0)  # SIGSEGV
    elif kind == "selftest_hang":
        time.sleep(3600)
    elif kind == "selftest_exit":
        os._exit(3)


def run_trial(fmus: dict[str, Fmu], spec: dict[str, Any]) -> dict[str, Any]:
    """Run one trial and judge it."""
    t0 = time.perf_counter()
    kind = spec["kind"]
    if kind.startswith("selftest_"):
        _self_test(kind)
    trial = Trial(fmus[spec["fmu"]], kind, int(spec["ordinal"]), int(spec["seed"]), fmus)
    host.TRACE = [] if spec.get("trace") else None
    try:
        KINDS[kind](trial)
    except Stop:
        pass
    except Exception:  # the trial's own code failed: say where, as a violation to look at
        trial.verdict.violation(f"the trial raised:\n{traceback.format_exc(limit=8)}")
    finally:
        trial.pool.close()
    v = trial.verdict
    return {
        **spec,
        "outcome": v.outcome,
        "findings": v.findings,
        "calls": v.calls,
        "errors": v.errors,
        "seconds": round(time.perf_counter() - t0, 4),
        **({"trace": host.TRACE} if host.TRACE is not None else {}),
    }


def main(argv: list[str]) -> int:
    catalogue_path, fd, watchdog, workdir = argv[0], int(argv[1]), float(argv[2]), Path(argv[3])
    out = os.fdopen(fd, "w", buffering=1)
    sys.stdout = sys.stderr
    faulthandler.enable(file=sys.stderr, all_threads=True)
    info = json.loads(Path(catalogue_path).read_text(encoding="utf-8"))
    fmus = {name: Fmu(entry, workdir) for name, entry in info.items()}
    for fmu in fmus.values():
        prepare(fmu)
    out.write(json.dumps({"ready": os.getpid()}) + "\n")
    for line in sys.stdin:
        if not line.strip():
            continue
        spec = json.loads(line)
        print(
            f"--- trial {spec['fmu']}:{spec['kind']}:{spec['ordinal']}:{spec['seed']}",
            file=sys.stderr,
            flush=True,
        )
        faulthandler.dump_traceback_later(max(1.0, watchdog - 2.0), exit=False)
        result = run_trial(fmus, spec)
        faulthandler.cancel_dump_traceback_later()
        out.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
