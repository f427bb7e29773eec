"""One exception hierarchy for people: bad configuration, bad DBC, bad files, bus trouble.

Faults of the crane's inputs are *values* (see the validation module), never exceptions;
these are for bugs in what a person handed us. The CLI maps every ``GatewayError`` to a
one-line ``error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations


class GatewayError(Exception):
    """Root of every error meant for a person rather than a traceback."""


class ConfigError(GatewayError):
    """A parameter or scenario file is unusable.

    Examples: an unknown or missing key, a wrong type, a negative mass, a joint range
    upside down. The message names the file and the field (``file: field: problem``).
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        # one line, whatever a file put into a key or a value: a key of 5,000 characters
        # or one with a newline in it is shown cut and escaped
        self.source = source
        self.field = _one_line(field, 120)
        self.problem = _one_line(problem, 240)
        field, problem = self.field, self.problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


def _one_line(text: str, limit: int) -> str:
    """``text`` without line breaks or control characters, at most ``limit`` characters."""
    if not text.isprintable():
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class DbcError(GatewayError):
    """The DBC does not hold what the gateway relies on (a message, a signal, an attribute)."""


class LogError(GatewayError):
    """A recorded session cannot be read at all (a partial read is reported, not raised)."""


class BusError(GatewayError):
    """The CAN bus cannot be opened or used (unknown interface, missing channel)."""
