"""Errors of a co-simulation run."""

from __future__ import annotations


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
