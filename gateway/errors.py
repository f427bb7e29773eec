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
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class DbcError(GatewayError):
    """The DBC does not hold what the gateway relies on (a message, a signal, an attribute)."""


class LogError(GatewayError):
    """A recorded session cannot be read at all (a partial read is reported, not raised)."""


class BusError(GatewayError):
    """The CAN bus cannot be opened or used (unknown interface, missing channel)."""
