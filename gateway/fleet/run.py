"""One fleet run: find the sessions, analyse what is new as Dask tasks, keep the tables, report.

The client hashes each session file (SHA-256 of its bytes, a few threads reading ahead:
hundreds of MB/s against analyze's ~1 MB/s of candump text per core) and skips a session
whose row was computed from the same bytes, the same crane parameter file and the same
gateway version. The rest go to the cluster largest first (so a long shift does not
start last and hold up the end), one task each; their rows are kept as they come back. A
task that never comes back (its worker died, the scheduler went away) writes no row: it
is counted as ``lost`` and is computed again by the next run, whereas a session that
fails in its task is a row with its error and is not tried again until its bytes change.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import gateway
from gateway.fleet.cluster import open_client
from gateway.fleet.sessions import CraneNamer, Session, discover, file_sha256
from gateway.fleet.tables import SESSIONS, Key, Store
from gateway.fleet.task import Config, Job, Outcome, analyze_session, load_config

if TYPE_CHECKING:
    from distributed import Client

FLUSH_INTERVAL_S = 1.0  # at most this much finished work is lost to a kill -9
HASH_THREADS = 4
WORST = 20  # sessions in the report's table, with their analyze --plot figures


class Progress(Protocol):
    """What a run tells the person watching it (the CLI's progress bar)."""

    def start(self, total: int, done: int) -> None: ...
    def advance(self, row: dict[str, Any]) -> None: ...
    def phase(self, text: str, total: int) -> None: ...
    def step(self) -> None: ...


class _Quiet:
    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, row: dict[str, Any]) -> None:
        pass

    def phase(self, text: str, total: int) -> None:
        pass

    def step(self) -> None:
        pass


@dataclass
class Summary:
    out: str
    sessions: int = 0  # found under the PATHs
    submitted: int = 0  # analysis tasks submitted this run
    analysed: int = 0  # of them, come back with their row
    unchanged: int = 0  # kept from an earlier run
    errors: int = 0  # rows with an error among this run's sessions
    lost: int = 0  # tasks that never came back: no row, computed again next run
    frames: int = 0  # frames analysed this run
    analyse_s: float = 0.0  # hashing, the tasks and the tables
    report_s: float = 0.0  # the worst sessions' figures and report.html
    plotted: int = 0  # sessions whose figures were made this run
    cranes: int = 0  # in the whole table
    worst: dict[str, Any] | None = None  # the session with the lowest fused Wb_min
    notes: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


def _sha_or_error(session: Session) -> str | OSError:
    try:
        return file_sha256(session.path)
    except OSError as exc:
        return exc


def _meta(session: Session, sha: str | None, config: Config) -> dict[str, Any]:
    return {
        "crane": session.crane,
        "path": session.path,
        "file_sha256": sha,
        "size_bytes": session.size_bytes,
        "config_sha256": config.sha256,
    }


def _row(meta: dict[str, Any], outcome: Outcome) -> dict[str, Any]:
    return dict.fromkeys(SESSIONS.names) | meta | outcome.row


def run_fleet(
    paths: Iterable[str],
    out: str | Path,
    client: Client | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    config_path: str | None = None,
    crane_from: str | None = None,
    report: bool = True,
    worst: int = WORST,
    progress: Progress | None = None,
    quiet: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> Summary:
    """Analyse the sessions under ``paths`` into ``out`` on ``client``'s cluster, or
    without one on a cluster of ``open_client(scheduler, workers)``: started only once the
    inputs are known to be good, so a typo fails at once."""
    progress = progress or _Quiet()
    namer = CraneNamer(crane_from)
    sessions = discover(paths, namer)
    config = load_config(config_path)
    summary = Summary(out=str(out), sessions=len(sessions))
    if namer.unmatched:
        summary.notes.append(
            f"{namer.unmatched} session(s) not matched by --crane-from: named by the "
            "sidecar or their directory"
        )
    t0 = clock()
    with contextlib.ExitStack() as stack:
        store = stack.enter_context(Store(out))
        if client is None:
            client = stack.enter_context(open_client(scheduler, workers, quiet=quiet))
        _run(sessions, config, store, client, summary, progress, clock)
        summary.analyse_s = clock() - t0
        _tally(summary, store, {s.path for s in sessions})
        if report:
            from gateway.fleet.report import write_report

            t1 = clock()
            summary.plotted = write_report(store, client, config, worst, progress, summary.notes)
            summary.report_s = clock() - t1
    return summary


def _run(
    sessions: list[Session],
    config: Config,
    store: Store,
    client: Client,
    summary: Summary,
    progress: Progress,
    clock: Callable[[], float],
) -> None:
    """The analysis tasks of the sessions not in ``store`` yet, their rows into it."""
    from distributed import as_completed

    summary.notes += store.notes
    futures: dict[Any, tuple[Session, str]] = {}
    progress.start(len(sessions), 0)
    # largest first: hashed and submitted in that order, so the workers start at once;
    # a few threads hash ahead (hashlib lets go of the GIL), reading files in parallel
    order = sorted(sessions, key=lambda s: -s.size_bytes)
    pool = ThreadPoolExecutor(HASH_THREADS)
    try:
        for session, sha in zip(order, pool.map(_sha_or_error, order), strict=True):
            if isinstance(sha, OSError):
                why = f"{session.path}: cannot read: {sha.strerror or sha}"
                row = _row(_meta(session, None, config), Outcome({"error": why}, []))
                row["gateway_version"] = gateway.__version__
                store.add(row, [])
                progress.advance(row)
                continue
            if store.current(session.path, Key(sha, config.sha256, gateway.__version__)):
                store.rename(session.path, session.crane)
                summary.unchanged += 1
                progress.advance({})
                continue
            job = Job(session.path, config)
            future = client.submit(analyze_session, job, pure=False, priority=session.size_bytes)
            futures[future] = (session, sha)
        summary.submitted = len(futures)
        lost: list[str] = []
        last_flush = clock()
        for future in as_completed(list(futures), loop=client.loop):
            session, sha = futures.pop(future)
            try:
                outcome: Outcome = future.result()
            except Exception as exc:  # the task never came back: no row, next run
                lost.append(f"{session.path} ({type(exc).__name__})")
                progress.advance({})
                continue
            finally:
                future.release()
            row = _row(_meta(session, sha, config), outcome)
            store.add(row, outcome.events)
            summary.analysed += 1
            summary.frames += row["frames"] or 0
            progress.advance(row)
            if clock() - last_flush >= FLUSH_INTERVAL_S:
                store.flush()
                last_flush = clock()
    finally:  # interrupted: no more hashing, and what still runs is not wanted any more
        pool.shutdown(wait=False, cancel_futures=True)
        if futures:
            client.cancel(list(futures))
    if lost:
        summary.lost = len(lost)
        summary.notes.append(f"{len(lost)} session(s) not analysed: {abbreviated(lost)}")
    store.flush()
    store.compact()


def abbreviated(items: list[str], shown: int = 3) -> str:
    """A few of ``items`` and how many more: a note stays one line for a thousand."""
    more = f" and {len(items) - shown} more" if len(items) > shown else ""
    return ", ".join(items[:shown]) + more


def _tally(summary: Summary, store: Store, paths: set[str]) -> None:
    """The summary's counts over the table as it now is."""
    columns = store.sessions.select(["crane", "path", "error", "wb_fused_min"]).to_pydict()
    rows = list(zip(*columns.values(), strict=True))
    summary.cranes = len({crane for crane, *_ in rows})
    summary.errors = sum(1 for _, path, error, _ in rows if path in paths and error is not None)
    ranked = [r for r in rows if r[2] is None and r[3] is not None]
    if ranked:
        crane, path, _, wb = min(ranked, key=lambda r: (r[3], r[1]))
        summary.worst = {"crane": crane, "path": path, "wb_fused_min": wb}
