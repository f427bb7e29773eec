"""What a Dask worker does with one session: ``analyze``'s core, reduced to a row and events.

The per-session work is exactly ``crane-gateway analyze``'s: ``analyze_log`` with the
crane model of the given parameter file, then ``Analysis.as_json()``. The row is a pure
function of that JSON (``row_from_json``), so a fleet row equals ``analyze --json`` of
the same file. Only the limit episodes need the decision series, which the JSON does not
hold; they are taken from the Analysis here, in the worker, because the Analysis itself
(per-decision lists, some 800 bytes a decision) must never travel back to the client.

A session that cannot be analysed is a row with its ``error``: a task never raises for
its session's sake, so one bad file cannot cost the run.
"""

from __future__ import annotations

import functools
import hashlib
import math
import tempfile
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import gateway
from gateway.crane.params import default_params_path, parse_params
from gateway.crane.stability import CraneModel
from gateway.errors import GatewayError
from gateway.shell.analysis import Analysis, analyze_log, mode_name
from gateway.tomlfile import decode_text, read_bytes

# A first frame before this is a log clock that counts from the start of the recording,
# not a date: the session has no start time.
_EPOCH_FLOOR_S = datetime(2000, 1, 1, tzinfo=UTC).timestamp()


@dataclass(frozen=True, slots=True)
class Config:
    """The crane parameter file, sent with every task: the workers need no copy of it."""

    text: str
    source: str
    sha256: str


def load_config(path: str | None) -> Config:
    """Read and check the parameter file on the client (the shipped default for None)."""
    file = Path(path) if path is not None else default_params_path()
    data = read_bytes(file)  # a regular file, capped: gateway/tomlfile.py
    text = decode_text(data, str(file))
    parse_params(text, str(file))  # bad input fails here, once, not in every task
    return Config(text, str(file), hashlib.sha256(data).hexdigest())


@dataclass(frozen=True, slots=True)
class Job:
    path: str
    config: Config


@dataclass(frozen=True, slots=True)
class Outcome:
    """A task's answer: the row's analysis columns and the session's events."""

    row: dict[str, Any]
    events: list[dict[str, Any]]


@functools.lru_cache(maxsize=4)
def _model(config: Config) -> CraneModel:
    """One crane model per worker process and parameter file (a task reuses it)."""
    return CraneModel(parse_params(config.text, config.source))


def analyze_session(job: Job) -> Outcome:
    try:
        analysis = analyze_log(job.path, _model(job.config))
    except Exception as exc:  # the session's own failure: a row, never a lost run
        return Outcome(error_row(exc), [])
    js = analysis.as_json()
    row = row_from_json(js)
    row["start"] = start_time(js["start"])
    return Outcome(row, events_from_json(js) + limit_episodes(analysis))


def plot_session(job: Job) -> dict[str, bytes]:
    """``analyze --plot`` of one session: {file name: PNG bytes}, for the report."""
    from gateway.study.figures import analysis_figures  # matplotlib: only where figures are made

    model = _model(job.config)
    analysis = analyze_log(job.path, model)
    with tempfile.TemporaryDirectory() as tmp:
        return {p.name: p.read_bytes() for p in analysis_figures(analysis, model, tmp)}


def worker_version() -> str:
    return gateway.__version__


def error_row(exc: BaseException) -> dict[str, Any]:
    why = str(exc) if isinstance(exc, GatewayError) else f"{type(exc).__name__}: {exc}"
    return {"error": why, "gateway_version": gateway.__version__}


def _counts(values: Iterable[str]) -> dict[str, int]:
    return dict(sorted(Counter(values).items()))


def _sums(pairs: Iterable[tuple[str, int]]) -> dict[str, int]:
    total: Counter[str] = Counter()
    for key, n in pairs:
        total[key] += n
    return dict(sorted(total.items()))


def row_from_json(js: dict[str, Any]) -> dict[str, Any]:
    """The analysis columns of a row: a function of ``analyze --json`` alone."""
    wb = js["wb"]
    stops, faults = js["stops"], js["faults"]
    row: dict[str, Any] = {
        "error": None,
        "gateway_version": gateway.__version__,
        "duration_s": js["duration_s"],
        "frames": js["frames"],
        "own_frames_skipped": js["own_frames_skipped"],
        "limit_time_s": js["limit_time_s"],
        "stops": len(stops),
        "stops_by_reason": _counts(s["reason"] for s in stops),
        "faults": len(faults),
        "faults_by_kind": _counts(f["kind"] for f in faults),
        "faults_by_sensor": _counts(f["message"] for f in faults),
        "broke": js["broke"],
    }
    for channel in ("model", "measured", "fused"):
        row[f"wb_{channel}_min"] = wb[channel]["min"]
        row[f"wb_{channel}_t_s"] = wb[channel]["t_s"]
    rejected = js.get("rejected")  # analyze reports it from the version that has it
    if rejected is None:
        row.update(rejected_frames=None, rejected_by_kind=None, rejected_by_sensor=None)
    else:
        row["rejected_frames"] = sum(r["count"] for r in rejected)
        row["rejected_by_kind"] = _sums((r["kind"], r["count"]) for r in rejected)
        row["rejected_by_sensor"] = _sums((r["message"], r["count"]) for r in rejected)
    return row


def events_from_json(js: dict[str, Any]) -> list[dict[str, Any]]:
    """The stops, faults and rejected frames of ``analyze --json`` as events."""
    events: list[dict[str, Any]] = [
        {"event": "stop", "t_s": s["t_s"], "reason": s["reason"]} for s in js["stops"]
    ]
    events += [
        {"event": "fault", "t_s": f["t_s"], "message": f["message"], "kind": f["kind"]}
        for f in js["faults"]
    ]
    events += [
        {
            "event": "rejected",
            "t_s": r["first_s"],
            "end_s": r["last_s"],
            "message": r["message"],
            "kind": r["kind"],
            "count": r["count"],
        }
        for r in js.get("rejected") or ()
    ]
    return events


def limit_episodes(analysis: Analysis) -> list[dict[str, Any]]:
    """Stretches with any direction below 100 %, counted as ``limit_time_s`` counts them
    (a decision's limits hold until the next decision), so their lengths add up to it."""
    return [
        {
            "event": "limit",
            "t_s": float(start),
            "end_s": float(end),
            "min_limit_pct": float(pct),
            "mode": mode_name(mode),  # the strictest mode in it
        }
        for start, end, pct, mode in analysis.limit_episodes
    ]


def start_time(first_s: float | None) -> datetime | None:
    """The first frame's time (``analyze --json``'s ``start``) as a date (UTC), None where
    the log's clock is relative."""
    if first_s is None or not math.isfinite(first_s) or first_s < _EPOCH_FLOOR_S:
        return None
    try:
        return datetime.fromtimestamp(first_s, UTC)
    except (OverflowError, OSError, ValueError):  # beyond the calendar's years
        return None
