"""The two Parquet tables of a fleet run and how they are kept: written as the run goes.

``sessions.parquet`` has one row per session file (keyed by its absolute ``path``),
``events.parquet`` every stop, fault, limit episode and run of rejected frames, joined to
its session on (``path``, ``file_sha256``). docs/fleet.md describes every column.

A run appends what it finishes, every second or so, as a numbered pair of part files
under ``DIR/.fleet-parts/`` (events first, then sessions by an atomic rename: a sessions
part commits its pair); at its end, or on an interrupt, the parts are merged into the two
tables (again by atomic renames) and removed. A run killed outright leaves its parts, and
the next run merges them first: nothing finished is lost, and it is not computed again.
A row replaces the earlier row of the same path, with its events. A lock file keeps two
runs from writing the same DIR.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gateway.errors import ConfigError

_COUNTS = pa.map_(pa.string(), pa.int64())

SESSIONS = pa.schema(
    [
        ("crane", pa.string()),
        ("path", pa.string()),
        ("file_sha256", pa.string()),
        ("size_bytes", pa.int64()),
        ("config_sha256", pa.string()),
        ("gateway_version", pa.string()),
        ("error", pa.string()),
        ("start", pa.timestamp("us", tz="UTC")),
        ("duration_s", pa.float64()),
        ("frames", pa.int64()),
        ("own_frames_skipped", pa.int64()),
        ("wb_model_min", pa.float64()),
        ("wb_model_t_s", pa.float64()),
        ("wb_measured_min", pa.float64()),
        ("wb_measured_t_s", pa.float64()),
        ("wb_fused_min", pa.float64()),
        ("wb_fused_t_s", pa.float64()),
        ("limit_time_s", pa.float64()),
        ("stops", pa.int64()),
        ("stops_by_reason", _COUNTS),
        ("faults", pa.int64()),
        ("faults_by_kind", _COUNTS),
        ("faults_by_sensor", _COUNTS),
        ("rejected_frames", pa.int64()),
        ("rejected_by_kind", _COUNTS),
        ("rejected_by_sensor", _COUNTS),
        ("broke", pa.string()),
    ]
)

EVENTS = pa.schema(
    [
        ("path", pa.string()),
        ("file_sha256", pa.string()),
        ("event", pa.string()),  # stop | fault | limit | rejected
        ("t_s", pa.float64()),
        ("end_s", pa.float64()),
        ("reason", pa.string()),
        ("message", pa.string()),
        ("kind", pa.string()),
        ("count", pa.int64()),
        ("min_limit_pct", pa.float64()),
        ("mode", pa.string()),
    ]
)

SESSIONS_FILE = "sessions.parquet"
EVENTS_FILE = "events.parquet"
PARTS_DIR = ".fleet-parts"
LOCK_FILE = ".fleet.lock"


class Key(NamedTuple):
    """What a row was computed from: equal keys, equal rows."""

    file_sha256: str | None
    config_sha256: str | None
    gateway_version: str | None


def _write(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _replace(base: pa.Table, new: pa.Table, events: pa.Table, new_events: pa.Table):
    """``base`` and ``events`` with the rows of ``new``'s paths replaced by ``new``'s."""
    gone = pc.is_in(base["path"], value_set=new["path"])
    base = pa.concat_tables([base.filter(pc.invert(gone)), new])
    gone_events = pc.is_in(events["path"], value_set=new["path"])
    events = pa.concat_tables([events.filter(pc.invert(gone_events)), new_events])
    return base, events


class Store:
    """The tables in ``out``, open for one run (a context manager holding DIR's lock)."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.parts = self.out / PARTS_DIR
        self.notes: list[str] = []  # for the person running it: what was found and done
        self._created = not self.out.exists()
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.out / LOCK_FILE, "a")  # noqa: SIM115 (held for the run)
            probe = self.out / ".fleet.probe"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise ConfigError("--out", "", f"{out}: cannot write: {exc.strerror or exc}") from exc
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            self._lock.close()
            raise ConfigError("--out", "", f"{out}: another fleet run is writing it") from exc
        self.sessions = self._read(SESSIONS_FILE, SESSIONS)
        self.events = self._read(EVENTS_FILE, EVENTS)
        self.changed = False
        self._pending: list[dict[str, Any]] = []
        self._pending_events: list[dict[str, Any]] = []
        self._renamed: dict[str, str] = {}
        self._next_part = 0
        self._merge_leftover_parts()
        self.keys = self._index()

    def __enter__(self) -> Store:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self.flush()
            self.compact()
            with contextlib.suppress(OSError):
                self.parts.rmdir()  # only when empty: a torn part stays for the next run
        finally:
            self._lock.close()
        if self._created and not (self.out / SESSIONS_FILE).exists():
            with contextlib.suppress(OSError):  # a run that failed before any row: no trace
                (self.out / LOCK_FILE).unlink()
                self.out.rmdir()

    def _read(self, name: str, schema: pa.Schema) -> pa.Table:
        path = self.out / name
        if not path.exists():
            return schema.empty_table()
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise ConfigError(str(path), "", f"not a readable Parquet file: {exc}") from exc
        if not table.schema.equals(schema, check_metadata=False):
            self.notes.append(f"{path}: another schema (an older version?); computed anew")
            self.changed = True
            return schema.empty_table()
        return table

    def _merge_leftover_parts(self) -> None:
        """Parts a killed run left: merged first, in the order they were written."""
        numbers = sorted(int(p.name.split(".")[0]) for p in self.parts.glob("*.sessions.parquet"))
        for n in numbers:
            try:
                rows = pq.read_table(self.parts / f"{n:06d}.sessions.parquet")
                events = pq.read_table(self.parts / f"{n:06d}.events.parquet")
            except (OSError, pa.ArrowException):
                continue  # a part torn by the kill: its sessions are simply computed again
            self.sessions, self.events = _replace(self.sessions, rows, self.events, events)
            self._next_part = n + 1
        if numbers:
            self.notes.append(f"merged {len(numbers)} part(s) an interrupted run left")
            self.changed = True

    def _index(self) -> dict[str, tuple[Key, str]]:
        columns = self.sessions.select(
            ["path", "file_sha256", "config_sha256", "gateway_version", "crane"]
        ).to_pydict()
        return {
            path: (Key(sha, config, version), crane)
            for path, sha, config, version, crane in zip(*columns.values(), strict=True)
        }

    def current(self, path: str, key: Key) -> bool:
        """Whether ``path`` has a row computed from ``key`` (then it is not computed again)."""
        have = self.keys.get(path)
        return have is not None and key.file_sha256 is not None and have[0] == key

    def rename(self, path: str, crane: str) -> None:
        """A kept row whose crane is named otherwise now (a sidecar or --crane-from)."""
        if self.keys[path][1] != crane:
            self._renamed[path] = crane
            self.changed = True

    def add(self, row: dict[str, Any], events: list[dict[str, Any]]) -> None:
        missing = set(SESSIONS.names) - set(row)
        extra = set(row) - set(SESSIONS.names)
        assert not missing and not extra, f"row columns: missing {missing}, unknown {extra}"
        self._pending.append(row)
        key = {"path": row["path"], "file_sha256": row["file_sha256"]}
        self._pending_events += [key | e for e in events]
        self.changed = True

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self) -> None:
        """The pending rows as a part pair on disk (survives a kill of this process)."""
        if not self._pending:
            return
        rows = pa.Table.from_pylist(self._pending, schema=SESSIONS)
        events = pa.Table.from_pylist(self._pending_events, schema=EVENTS)
        n = self._next_part
        self._next_part += 1
        _write(events, self.parts / f"{n:06d}.events.parquet")
        _write(rows, self.parts / f"{n:06d}.sessions.parquet")  # commits the pair
        self.sessions, self.events = _replace(self.sessions, rows, self.events, events)
        self._pending, self._pending_events = [], []

    def compact(self) -> None:
        """Parts into the two tables; untouched when nothing changed (same bytes)."""
        if not self.changed:
            return
        if self._renamed:
            cranes = [
                self._renamed.get(p, c)
                for p, c in zip(
                    self.sessions["path"].to_pylist(),
                    self.sessions["crane"].to_pylist(),
                    strict=True,
                )
            ]
            i = SESSIONS.get_field_index("crane")
            self.sessions = self.sessions.set_column(i, "crane", pa.array(cranes, pa.string()))
            self._renamed = {}
        self.sessions = self.sessions.sort_by([("crane", "ascending"), ("path", "ascending")])
        self.events = self.events.sort_by([("path", "ascending"), ("t_s", "ascending")])
        _write(self.events, self.out / EVENTS_FILE)
        _write(self.sessions, self.out / SESSIONS_FILE)
        for part in self.parts.iterdir():
            part.unlink()
        self.changed = False
