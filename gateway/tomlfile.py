"""Reading a TOML file a person handed us, safely: the one home of it for every loader.

Crane parameter files and scenario files are small text files. What reaches the parser
is held to that, so that no input can hang a command, exhaust its memory or end in a
traceback; every refusal is a ``ConfigError`` naming the file (and the field, where
there is one):

* only a regular file is opened (a FIFO, /dev/zero, a directory or a terminal is
  refused before a byte is read: the open itself does not block on a FIFO);
* at most ``MAX_BYTES`` (1 MiB) are read; a longer file is refused;
* the bytes must be UTF-8 (a UTF-16 file is named as such: editors on Windows write it);
* nesting (tables and arrays) deeper than ``MAX_DEPTH`` is refused, without recursion;
* numbers: ``number`` takes an int or a float and gives a finite float or says why not
  (a 400-digit integer is "too large", not an OverflowError);
* ``quote`` shows at most ``QUOTE_CHARS`` characters of an offending value.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from gateway.errors import ConfigError

MAX_BYTES = 1 << 20  # 1 MiB: a parameter file is ~6 kB, a scenario ~1 kB
MAX_DEPTH = 8  # tables and arrays within each other: our files use 3
QUOTE_CHARS = 80  # of an offending value in an error line
MAX_MAGNITUDE = 1e12  # no number in our files is anywhere near; larger is no measure


def quote(value: Any, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (``...`` marks the cut)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        digits = len(str(abs(value)))
        return f"an integer of {digits} digits"
    if isinstance(value, list | dict) and len(value) > limit:
        value = (
            list(value)[:limit] if isinstance(value, list) else dict(list(value.items())[:limit])
        )
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def number(value: Any) -> float:
    """A finite float from a TOML int or float; ``ValueError(problem)`` if it is none."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"must be a number, got {type(value).__name__} {quote(value)}")
    if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:
        raise ValueError(f"must be a number of physical size, got {quote(value)}")
    if not math.isfinite(value):
        raise ValueError(f"must be a finite number, got {value!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise ValueError(f"must be a number of physical size, got {value:g}")
    return float(value)


def read_bytes(path: str | Path, max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` (else ConfigError)."""
    source = str(path)
    try:
        # O_NONBLOCK: opening a FIFO without a writer returns at once instead of waiting
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = (
                "a directory"
                if stat.S_ISDIR(mode)
                else "a FIFO"
                if stat.S_ISFIFO(mode)
                else "a device"
                if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                else "no regular file"
            )
            raise ConfigError(source, "", f"is {kind}, not a regular file")
        chunks = []
        left = max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise ConfigError(source, "", f"larger than {max_bytes:,} bytes: no such file is")
    return data


def decode_text(data: bytes, source: str) -> str:
    """UTF-8 text from ``data`` (a UTF-8 byte-order mark is allowed), else ConfigError."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(source, "", "is UTF-16 text: save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        byte = data[exc.start]
        raise ConfigError(
            source, "", f"not UTF-8 text: byte 0x{byte:02x} on line {line} (save it as UTF-8)"
        ) from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ConfigError(source, "", f"not a text file: a NUL byte on line {line}")
    return text


def _too_deep(table: dict) -> bool:
    stack: list[tuple[Any, int]] = [(table, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            return True
        children = value.values() if isinstance(value, dict) else value
        stack.extend((v, depth + 1) for v in children if isinstance(v, dict | list))
    return False


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The table of TOML ``text``; ConfigError (naming ``source``) if it is no good TOML
    or nested deeper than ``MAX_DEPTH``."""
    if len(text) > MAX_BYTES:
        raise ConfigError(source, "", f"longer than {MAX_BYTES:,} characters: no such file is")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(source, "", f"nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise ConfigError(source, "", f"not valid TOML: {quote(str(exc))}") from None
    if _too_deep(raw):
        raise ConfigError(source, "", f"nested deeper than {MAX_DEPTH} levels")
    return raw


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read, decode and parse the TOML file ``path`` with every check above."""
    source = str(path)
    return parse_toml(decode_text(read_bytes(path), source), source)


def read_text(path: str | Path) -> str:
    """The UTF-8 text of the small regular file ``path`` (for a loader that parses later)."""
    return decode_text(read_bytes(path), str(path))
