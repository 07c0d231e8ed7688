"""Project exceptions of the encounter layer. The CLI turns each into one line and exit code 2."""

from __future__ import annotations


def one_line(text: str) -> str:
    """``text`` with every unprintable character (newline, tab, ...) written as its escape."""
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


class VisafeSimError(Exception):
    """Base of every user-facing error: its message is the one line the CLI prints.

    The message is kept to one line whatever it quotes: a newline or other control character
    taken from the input (a key, a value, a file name) is shown escaped.
    """

    def __str__(self) -> str:
        return one_line(super().__str__())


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
