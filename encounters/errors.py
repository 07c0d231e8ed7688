"""Project exceptions of the encounter layer. The CLI turns each into one line and exit code 2."""

from __future__ import annotations


class VisafeSimError(Exception):
    """Base of every user-facing error: its message is the one line the CLI prints."""


class CardError(VisafeSimError, ValueError):
    """A card (or an override) is malformed: the message names the file, the key and what is allowed."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {problem}")


class OutputError(VisafeSimError):
    """The output directory cannot be used."""
