"""Which files are sessions, which crane each belongs to, and what its bytes hash to.

A PATH is a file, a directory (searched recursively) or a glob (``*``, ``?``, ``[``,
``**``). A file is a session when python-can reads its suffix (``.log`` candump -L,
``.asc``, ``.blf``, ``.trc``, ``.csv``, ``.db``, ``.mf4``, each also gzipped as ``.gz``):
the formats ``analyze`` reads, from python-can's own table. Anything else (sidecars, our
own Parquet and HTML) is passed over.

The crane, first rule that applies:

1. ``--crane-from REGEX``, searched in the session's absolute path: the group named
   ``crane``, else the first group, else the whole match;
2. a sidecar ``crane.txt`` in the session's directory: its first line;
3. the name of the session's directory (the convention ``CRANE_ID/session.log``).
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from can.io.player import MESSAGE_READERS

from gateway.errors import ConfigError

SIDECAR = "crane.txt"
_GLOB_CHARS = re.compile(r"[*?\[]")


@dataclass(frozen=True, slots=True)
class Session:
    """A log found on the client's disk (the workers see it under the same path)."""

    path: str  # absolute, symlinks resolved: one row per file, however it was named
    crane: str
    size_bytes: int


def is_log(path: Path) -> bool:
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes[-1:] == [".gz"]:
        suffixes = suffixes[:-1]
    return bool(suffixes) and suffixes[-1] in MESSAGE_READERS


def _walk(directory: Path) -> Iterator[Path]:
    for root, dirs, files in os.walk(directory):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))  # our .fleet-parts too
        for name in sorted(files):
            yield Path(root, name)


def _expand(pattern: str) -> tuple[list[Path], bool]:
    """(the files under ``pattern``, whether it names something that exists)."""
    if _GLOB_CHARS.search(pattern) and not Path(pattern).exists():
        hits = [Path(p) for p in sorted(glob.glob(pattern, recursive=True))]
        return [f for h in hits for f in (_walk(h) if h.is_dir() else [h])], True
    path = Path(pattern)
    if path.is_dir():
        return list(_walk(path)), True
    return [path], path.is_file()


class CraneNamer:
    """The crane of a session by the rules in the module docstring."""

    def __init__(self, crane_from: str | None = None) -> None:
        self.pattern: re.Pattern[str] | None = None
        if crane_from is not None:
            try:
                self.pattern = re.compile(crane_from)
            except re.error as exc:
                raise ConfigError("--crane-from", "", f"{crane_from!r}: {exc}") from exc
        self.unmatched = 0  # sessions --crane-from did not match (named by the next rule)
        self._sidecars: dict[Path, str | None] = {}

    def __call__(self, path: Path) -> str:
        if self.pattern is not None:
            match = self.pattern.search(path.as_posix())
            if match:
                if "crane" in self.pattern.groupindex:
                    return match.group("crane")
                return match.group(1) if self.pattern.groups else match.group(0)
            self.unmatched += 1
        directory = path.parent
        if directory not in self._sidecars:
            self._sidecars[directory] = _read_sidecar(directory / SIDECAR)
        return self._sidecars[directory] or directory.name


def _read_sidecar(path: Path) -> str | None:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    return (lines[0].strip() or None) if lines else None


def discover(paths: Iterable[str], namer: CraneNamer) -> list[Session]:
    """The sessions under ``paths``, each once, sorted by path.

    A path that names nothing is an error (a typo would otherwise drop a crane silently);
    a directory or glob without logs is not, as long as some PATH gave a session.
    """
    given = list(paths)
    found: dict[str, Session] = {}
    for pattern in given:
        files, exists = _expand(pattern)
        if not exists:
            raise ConfigError(pattern, "", "no such file or directory")
        for file in files:
            if not is_log(file) or not file.is_file():
                continue
            resolved = file.resolve()
            key = str(resolved)
            if key not in found:
                found[key] = Session(key, namer(resolved), resolved.stat().st_size)
    if not found:
        raise ConfigError(" ".join(given), "", "no sessions found (no file with a CAN log suffix)")
    return [found[k] for k in sorted(found)]


def file_sha256(path: str | Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()
