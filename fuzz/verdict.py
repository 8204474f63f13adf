"""The judgement of one trial: its outcome, the worst thing seen, and why.

Outcomes, best first. A trial's outcome is the worst of what its calls showed:

- ok: every call succeeded and every check held;
- refused: some calls ended in fmi2Error, each with a message naming the thing, and the
  instance was usable afterwards for the calls FMI allows (fmi2Reset, fmi2SetFMUstate);
- violation: another promise broken: an fmi2Error without a message, or whose message does not
  name the thing, or that is an internal error (a traceback); a valid call refused; a finite
  input refused; an invalid value accepted; a step that did not advance time; an instance not
  usable after an error; a call refused by the state machine where FMI allows it (or the other
  way round);
- mismatch: a state round trip (get/set, serialize/deserialize) that is not bit-exact;
- nonfinite: an output that is not finite after a call that succeeded (a silent non-finite);
- fatal: a call returned fmi2Fatal (or fmi2Pending, which nothing here may return);
- hang: the trial overran its watchdog (found by the supervisor);
- crash: the worker died during the trial (found by the supervisor).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fuzz.host import DISCARD, ERROR, FATAL, OK, WARNING

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from fuzz.host import Call

OUTCOMES = ("ok", "refused", "violation", "mismatch", "nonfinite", "fatal", "hang", "crash")
#: The outcomes the issue's targets allow (every other one must count 0).
PASSING = ("ok", "refused")
_RANK = {o: k for k, o in enumerate(OUTCOMES)}


class Stop(Exception):  # noqa: N818 (a control-flow signal, not an error)
    """Ends a trial early: what followed would only repeat the finding."""


def names_in(text: str, name: str) -> bool:
    """Does `text` name the variable `name` (not merely a longer name that starts with it)?"""
    return re.search(rf"(?<![\w\[]){re.escape(name)}(?![\w])", text) is not None


def internal(text: str) -> bool:
    """An internal error: an exception that escaped the model's own checks."""
    return "Traceback" in text or ": internal " in text


@dataclass
class Verdict:
    """The outcome of a trial and the findings that made it."""

    outcome: str = "ok"
    findings: list[str] = field(default_factory=list)
    calls: int = 0
    errors: int = 0

    def raise_to(self, outcome: str, finding: str) -> None:
        if _RANK[outcome] > _RANK[self.outcome]:
            self.outcome = outcome
        if outcome != "refused" and len(self.findings) < 8:
            self.findings.append(f"{outcome}: {finding}")

    # -- every call ----------------------------------------------------------------------------
    def seen(self, call: Call, allow_discard: bool = False) -> Call:
        """Checks every call must pass: never fatal, an error has a message that is not an
        internal error, fmpy itself did not fail."""
        self.calls += 1
        if call.status >= FATAL:
            self.raise_to("fatal", call.describe())
            raise Stop
        if call.status == DISCARD and not allow_discard:
            self.raise_to("violation", f"unexpected fmi2Discard: {call.describe()}")
        if call.status == ERROR:
            self.errors += 1
            errors = call.errors()
            if call.exception is not None and not errors:
                self.raise_to("violation", f"fmpy failed without a message: {call.exception}")
            elif not errors:
                self.raise_to("violation", f"fmi2Error without a message: {call.describe()}")
        for m in call.messages:
            if m.status >= WARNING and internal(m.text):
                self.raise_to("violation", f"internal error in {call.name}: {m.text[:900]}")
        return call

    # -- expectations ----------------------------------------------------------------------------
    def ok(self, call: Call, what: str = "") -> Call:
        """A call that must succeed (valid arguments, in a state that allows it)."""
        self.seen(call)
        if not call.ok:
            self.raise_to("violation", f"valid call refused{what}: {call.describe()}")
            raise Stop
        return call

    def refused(self, call: Call, names: Iterable[str], what: str = "") -> Call:
        """A call that must end in fmi2Error with a message naming one of `names`."""
        self.seen(call)
        if call.ok:
            self.raise_to("violation", f"accepted{what}: {call.describe()}")
            return call
        self.named(call, names, what)
        return call

    def allowed(self, call: Call, names: Iterable[str], what: str = "") -> Call:
        """A call that may succeed, or fail with an fmi2Error naming one of `names`."""
        self.seen(call)
        if not call.ok:
            self.named(call, names, what)
        return call

    def named(self, call: Call, names: Iterable[str], what: str = "") -> None:
        if call.status != ERROR:
            return
        self.raise_to("refused", call.describe())
        wanted = list(names)
        errors = call.errors()
        if errors and not any(names_in(e, n) for e in errors for n in wanted):
            self.raise_to(
                "violation",
                f"the error does not name {' or '.join(wanted[:6])}{what}: {call.describe()}",
            )

    def finite(self, call: Call, labels: Sequence[str], what: str = "") -> None:
        """After a successful fmi2GetReal of outputs: every value is finite."""
        if call.status == OK or call.status == WARNING:
            bad = [
                f"{labels[k]} = {v!r}"
                for k, v in enumerate(call.value or [])
                if not math.isfinite(v)
            ]
            if bad:
                self.raise_to("nonfinite", f"{', '.join(bad[:4])}{what}")
                raise Stop

    def mismatch(self, finding: str) -> None:
        self.raise_to("mismatch", finding)

    def violation(self, finding: str) -> None:
        self.raise_to("violation", finding)
