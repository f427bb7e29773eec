"""Structured log lines: ``key=value`` pairs (logfmt), one line per record (journald takes
them from stderr)."""

from __future__ import annotations

import logging
import time
import traceback

_ESCAPES = (("\\", "\\\\"), ('"', '\\"'), ("\n", "\\n"), ("\t", "\\t"))


def _logfmt_value(value: object) -> str:
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    if text and not any(c in text for c in ' ="\\\n\t'):
        return text
    for plain, escaped in _ESCAPES:
        text = text.replace(plain, escaped)
    return f'"{text}"'


def logfmt(fields: dict[str, object]) -> str:
    """``key=value key="two words"`` (values quoted and escaped where needed)."""
    return " ".join(f"{key}={_logfmt_value(value)}" for key, value in fields.items())


class LogfmtFormatter(logging.Formatter):
    """``ts=... level=... logger=... <fields>``, one line per record.

    Our records carry their fields in ``extra={"kv": {...}}``; any other record (python-can,
    a library) becomes ``msg="..."``. A traceback is one escaped ``traceback=`` field.
    """

    def format(self, record: logging.LogRecord) -> str:
        created = time.gmtime(record.created)
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S", created) + f".{int(record.msecs):03d}Z"
        fields: dict[str, object] = {
            "ts": stamp,
            "level": record.levelname.lower(),
            "logger": record.name,
        }
        kv = getattr(record, "kv", None)
        if isinstance(kv, dict):
            fields.update(kv)
        else:
            fields["msg"] = record.getMessage()
        if record.exc_info:
            fields["traceback"] = "".join(traceback.format_exception(*record.exc_info)).strip()
        return logfmt(fields)
