"""``python -m fuzz``: run the fuzz trials against the built FMUs and print the counts.

    python -m fuzz [--fmus build/fmus] [--trials 1000] [--seed 1] [--workers 2] [--timeout 30]
                   [--kinds param,state,...] [--replay FMU:KIND:ORDINAL:SEED ...] [--json PATH]

--trials is per FMU; trial k of an FMU is of kind k mod (number of kinds), so the kinds get
equal shares, and its seed is drawn from --seed, the FMU and k. Exits 1 when a target is
missed: any outcome other than ok or refused (see fuzz/verdict.py).
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from fuzz.catalogue import catalogues
from fuzz.kinds import KINDS
from fuzz.supervisor import ROOT, Spec, run
from fuzz.verdict import OUTCOMES, PASSING

#: Column titles of the table.
TITLES = {
    "ok": "ok",
    "refused": "refused",
    "violation": "violation",
    "mismatch": "mismatch",
    "nonfinite": "non-finite",
    "fatal": "fatal",
    "hang": "hang",
    "crash": "crash",
}


def trial_specs(fmus: list[str], kinds: list[str], trials: int, seed: int) -> list[Spec]:
    """The trials of a run, interleaved across the FMUs."""
    out = []
    for k in range(trials):
        for fmu in fmus:
            kind = kinds[k % len(kinds)]
            s = random.Random(f"{seed}/{fmu}/{k}").getrandbits(48)
            out.append(Spec(fmu, kind, k // len(kinds), s))
    return out


def table(results: list[dict[str, Any]]) -> str:
    """Counts by FMU and kind (rows) and outcome (columns), with totals."""
    counts: Counter[tuple[str, str, str]] = Counter()
    seconds: Counter[tuple[str, str]] = Counter()
    fmus = list(dict.fromkeys(r["fmu"] for r in results))
    kinds = list(dict.fromkeys(r["kind"] for r in results))
    for r in results:
        counts[r["fmu"], r["kind"], r["outcome"]] += 1
        seconds[r["fmu"], r["kind"]] += r["seconds"]
    head = ["FMU", "kind", "trials", *TITLES.values(), "s/trial"]
    rows = []

    def row(fmu: str, kind: str, keys: list[tuple[str, str]]) -> list[str]:
        n = sum(counts[f, k, o] for f, k in keys for o in OUTCOMES)
        s = sum(seconds[f, k] for f, k in keys)
        return [
            fmu,
            kind,
            str(n),
            *(str(sum(counts[f, k, o] for f, k in keys)) for o in TITLES),
            f"{s / n:.3f}" if n else "-",
        ]

    for fmu in fmus:
        for kind in kinds:
            if any(counts[fmu, kind, o] for o in OUTCOMES):
                rows.append(row(fmu, kind, [(fmu, kind)]))
        rows.append(row(fmu, "all", [(fmu, k) for k in kinds]))
    rows.append(row("all", "all", [(f, k) for f in fmus for k in kinds]))
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    lines = [
        "  ".join(
            h.ljust(w) if i < 2 else h.rjust(w)
            for i, (h, w) in enumerate(zip(head, widths, strict=True))
        )
    ]
    lines.append("  ".join("-" * w for w in widths))
    for cells in rows:
        lines.append(
            "  ".join(
                x.ljust(w) if i < 2 else x.rjust(w)
                for i, (x, w) in enumerate(zip(cells, widths, strict=True))
            )
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--fmus",
        type=Path,
        default=ROOT / "build" / "fmus",
        help="folder of DpsPlant.fmu and DpsAgents.fmu",
    )
    parser.add_argument("--trials", type=int, default=1000, help="trials per FMU (default 1000)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--timeout", type=float, default=30.0, help="watchdog per trial [s]")
    parser.add_argument("--kinds", default=",".join(KINDS), help="comma-separated kinds")
    parser.add_argument(
        "--replay", nargs="+", metavar="FMU:KIND:ORDINAL:SEED", help="run only these trials"
    )
    parser.add_argument(
        "--trace", action="store_true", help="with --replay: print every FMI call of the trials"
    )
    parser.add_argument("--json", type=Path, help="write every trial's result here")
    parser.add_argument("--show", type=int, default=20, help="failed trials to print in full")
    args = parser.parse_args(argv)

    info = catalogues(args.fmus)
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = [k for k in kinds if k not in KINDS and not k.startswith("selftest_")]
    if unknown:
        parser.error(f"unknown kind {unknown[0]!r}; the kinds are {', '.join(KINDS)}")
    if args.replay:
        specs = [Spec.parse(t, args.trace) for t in args.replay]
    else:
        specs = trial_specs(list(info), kinds, args.trials, args.seed)
    work = Path(tempfile.mkdtemp(prefix="fuzz_run_"))
    catalogue = work / "catalogue.json"
    catalogue.write_text(json.dumps(info), encoding="utf-8")
    print(
        f"fuzz: {len(specs)} trials ({args.trials} per FMU)"
        if not args.replay
        else f"fuzz: replaying {len(specs)} trials",
        f"of {', '.join(info)}, seed {args.seed}, {args.workers} workers, watchdog {args.timeout:g} s",
        flush=True,
    )
    t0 = time.perf_counter()
    done = [0]
    step = max(1, len(specs) // 10)

    def progress(result: dict[str, Any]) -> None:
        done[0] += 1
        if done[0] % step == 0 and done[0] < len(specs):
            print(f"  {done[0]}/{len(specs)} trials, {time.perf_counter() - t0:.0f} s", flush=True)

    results, restarts = run(specs, catalogue, work, args.workers, args.timeout, progress)
    wall = time.perf_counter() - t0
    if args.json:
        args.json.write_text(json.dumps(results, indent=1), encoding="utf-8")
    print()
    print(table(results))
    failed = [r for r in results if r["outcome"] not in PASSING]
    print()
    for r in results:
        for line in r.get("trace", []):
            print(f"  {r['fmu']}:{r['kind']}:{r['ordinal']}  {line}")
    for r in failed[: args.show]:
        token = f"{r['fmu']}:{r['kind']}:{r['ordinal']}:{r['seed']}"
        print(
            f"{r['outcome']}  {token}  (replay: python -m fuzz --fmus {args.fmus} --replay {token})"
        )
        for f in r["findings"]:
            print("    " + f.replace("\n", "\n    "))
    if len(failed) > args.show:
        print(f"... and {len(failed) - args.show} more failed trials (--json keeps them all)")
    counts = Counter(r["outcome"] for r in results)
    missed = [o for o in OUTCOMES if o not in PASSING and counts[o]]
    calls = sum(r["calls"] for r in results)
    print(
        f"{len(results)} trials, {calls} FMI calls, {restarts} workers replaced, wall {wall:.1f} s"
    )
    targets = ", ".join(f"{TITLES[o]} {counts[o]}" for o in OUTCOMES if o not in PASSING)
    print(f"targets (all 0): {targets}: {'MISSED' if missed else 'met'}")
    if missed:
        print(f"worker logs kept in {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
