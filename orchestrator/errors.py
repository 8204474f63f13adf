"""Errors of the orchestrator, by what the user can do about them.

The command line maps them to exit codes in one place (orchestrator/cli.py): a `UsageError`
(a refused file, option or value: fix the input) exits 2, a `CoSimError` (a run stopped) 1.
"""

from __future__ import annotations


class UsageError(ValueError):
    """The user's input is refused: a file, an option or a value; the message says which."""

    #: the words the command line prints before the message
    label = "refused"


class CoSimError(RuntimeError):
    """A run stopped: an FMU (or the direct engine) refused a call; carries its messages."""

    def __init__(self, instance: str, call: str, status: int, messages: list[str]) -> None:
        names = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
        detail = "; ".join(messages) if messages else "no message was logged"
        super().__init__(f"{instance}: {call} returned fmi2{names[status]}: {detail}")
        self.instance = instance
        self.call = call
        self.status = status
        self.messages = messages
