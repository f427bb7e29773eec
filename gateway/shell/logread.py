"""Reading a recorded session for analyze: any file, any damage, bounded memory.

What a log may do and what we make of it:

- not a regular file (a directory, a FIFO, a device): refused, one line (``-`` is stdin,
  a candump -L stream);
- a candump -L ``.log`` is read here, in binary, line by line (python-can's reader is
  text mode: one byte that is not UTF-8 would end the whole log). A line that does not
  parse (garbage, a byte that is not ASCII, a line longer than ``MAX_LINE``) is skipped
  and counted (``LogDamage.skipped``); a last line cut short is where the log broke. A
  file with no frame in its first ``SNIFF_BYTES`` (a 2 GB sparse file of zero bytes) is
  refused after reading that much, never read whole;
- every other format goes through python-can's ``LogReader``; a parse error of the reader
  (``BLFParseError``, ``struct.error``, ...) ends the log there (``LogDamage.broke``), and
  a BLF shorter than its header says is reported as truncated. A text format (.asc,
  .trc, .csv) with no line end in its first ``SNIFF_BYTES`` is refused.
- timestamps (``Timeline``): a frame whose time is not finite, or jumps more than
  ``JUMP_S`` forward or backward while the next frame is back on the old clock, is an
  outlier and takes the previous frame's time; a jump that persists is reported and the
  log continues on its new time (a backward one rebased onto the old, so that time never
  runs backwards by more than ``BACKWARD_TOLERANCE_S``).
"""

from __future__ import annotations

import io
import math
import stat
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import can

from gateway.errors import LogError

#: A candump -L line is at most ~150 bytes (CAN FD, 64 bytes of data): anything longer is
#: not a frame and is skipped without being held in memory whole.
MAX_LINE = 4096
#: How much of a file may hold no frame (or, for a text format, no line end) before it is
#: refused as not a CAN log.
SNIFF_BYTES = 1 << 20
#: A gap between two frames longer than this is a timestamp jump (reported).
JUMP_S = 10.0
#: Frames out of order by less than this are taken as they are (some formats interleave
#: channels); more is a jump.
BACKWARD_TOLERANCE_S = 1.0
#: Jumps and outliers listed one by one (the rest only counted).
JUMPS_LISTED = 20

_CAN_ERR_FLAG = 0x20000000
_CAN_ERR_BUSERROR = 0x00000080
_CANFD_BRS = 0x01
_CANFD_ESI = 0x02
_FLAGGED = ("#", "r", "R")  # after the ID's "#": CAN FD flags, a remote frame


@dataclass
class LogDamage:
    """What was wrong with a log that was read all the same."""

    broke: str | None = None  # where and why reading stopped early
    skipped: int = 0  # lines that were no frame, skipped
    first_skipped: str | None = None  # the first of them: line number and why
    jumps: list[dict] = field(default_factory=list)  # timestamp jumps and outliers
    jump_count: int = 0

    def skip(self, line_no: int, why: str) -> None:
        self.skipped += 1
        if self.first_skipped is None:
            self.first_skipped = f"line {line_no}: {why}"

    def jump(self, entry: dict) -> None:
        self.jump_count += 1
        if len(self.jumps) < JUMPS_LISTED:
            self.jumps.append(entry)


def parse_candump_line(text: str) -> can.Message:
    """One candump -L line as python-can's CanutilsLogReader makes it (ValueError or
    IndexError when it is no frame)."""
    fields = text.split()
    if len(fields) == 4:
        timestamp_string, channel_string, frame, direction = fields
        direction = direction.lower()
        if direction != "r" and direction != "t":
            raise ValueError("no direction")
        is_rx = direction == "r"
    else:
        timestamp_string, channel_string, frame = fields
        is_rx = True
    if timestamp_string[0] != "(" or timestamp_string[-1] != ")":
        raise ValueError("no (timestamp)")
    timestamp = float(timestamp_string[1:-1])
    can_id_string, data = frame.split("#", maxsplit=1)
    channel: int | str = int(channel_string) if channel_string.isdigit() else channel_string
    is_extended = len(can_id_string) > 3
    can_id = int(can_id_string, 16)
    if can_id <= 0x1FFFFFFF and not len(data) % 2 and data[:1] not in _FLAGGED:
        # a classic data frame with no flag in its ID, nearly every line of a log
        payload = bytearray.fromhex(data)
        return can.Message(
            timestamp=timestamp,
            arbitration_id=can_id,
            is_extended_id=is_extended,
            is_rx=is_rx,
            dlc=len(payload),
            data=payload,
            channel=channel,
        )
    is_fd = brs = esi = False
    if data and data[0] == "#":
        is_fd = True
        fd_flags = int(data[1])
        brs = bool(fd_flags & _CANFD_BRS)
        esi = bool(fd_flags & _CANFD_ESI)
        data = data[2:]
    if data and data[0].lower() == "r":
        is_remote = True
        dlc = int(data[1:]) if len(data) > 1 else 0
        data_bin = None
    else:
        is_remote = False
        dlc = len(data) // 2
        data_bin = bytearray.fromhex(data) if len(data) % 2 == 0 else _odd_hex(data)
    if can_id & _CAN_ERR_FLAG and can_id & _CAN_ERR_BUSERROR:
        return can.Message(timestamp=timestamp, is_error_frame=True)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id & 0x1FFFFFFF,
        is_extended_id=is_extended,
        is_remote_frame=is_remote,
        is_fd=is_fd,
        is_rx=is_rx,
        bitrate_switch=brs,
        error_state_indicator=esi,
        dlc=dlc,
        data=data_bin,
        channel=channel,
    )


def _odd_hex(data: str) -> bytearray:
    out = bytearray()
    for i in range(0, len(data), 2):
        out.append(int(data[i : i + 2], 16))
    return out


def read_candump(stream: BinaryIO, damage: LogDamage, name: str) -> Iterator[can.Message]:
    """The frames of a candump -L stream; bad lines skipped and counted in ``damage``."""
    line_no = 0
    frames = 0
    offset = 0
    while True:
        raw = stream.readline(MAX_LINE)
        if not raw:
            return
        line_no += 1
        offset += len(raw)
        complete = raw.endswith(b"\n")
        if not complete and len(raw) >= MAX_LINE:  # an overlong line: skip to its end
            while raw and not raw.endswith(b"\n"):
                raw = stream.readline(MAX_LINE)
                offset += len(raw)
                if frames == 0 and offset > SNIFF_BYTES:
                    raise LogError(
                        f"{name}: no candump -L frame in its first {SNIFF_BYTES:,} bytes"
                    )
            damage.skip(line_no, f"longer than {MAX_LINE} bytes")
            continue
        try:
            text = raw.decode("ascii").strip()
            if not text:
                continue
            msg = parse_candump_line(text)
        except (ValueError, IndexError) as exc:
            why = "not ASCII" if isinstance(exc, UnicodeDecodeError) else "not a candump -L frame"
            if not complete:  # the last line, cut short
                damage.broke = f"after frame {frames}: line {line_no} truncated ({why})"
                return
            damage.skip(line_no, why)
            if frames == 0 and offset > SNIFF_BYTES:
                raise LogError(
                    f"{name}: no candump -L frame in its first {SNIFF_BYTES:,} bytes"
                ) from None
            continue
        frames += 1
        yield msg


def _guarded(reader, damage: LogDamage, path: Path) -> Iterator[can.Message]:
    """python-can's reader, its parse errors turned into where the log broke."""
    frames = 0
    iterator = iter(reader)
    try:
        while True:
            try:
                msg = next(iterator)
            except StopIteration:
                break
            except Exception as exc:  # the reader's own parse error: keep what we have
                damage.broke = f"after frame {frames}: {_why(exc)}"
                return
            frames += 1
            yield msg
        if damage.broke is None and isinstance(reader, can.BLFReader):
            damage.broke = _blf_truncated(reader, path, frames)
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()


def _blf_truncated(reader: can.BLFReader, path: Path, frames: int) -> str | None:
    size = path.stat().st_size
    declared = getattr(reader, "file_size", 0) or 0
    if getattr(reader, "_tail", b""):
        return f"after frame {frames}: truncated inside an object ({size:,} bytes)"
    if declared > size:
        return f"after frame {frames}: truncated: {size:,} of {declared:,} bytes"
    return None


def _sniff_text(path: Path) -> None:
    with path.open("rb") as f:
        head = f.read(SNIFF_BYTES)
    if head and b"\n" not in head:
        raise LogError(f"{path}: no line end in its first {len(head):,} bytes: not a text CAN log")


def open_log(path: str | Path, damage: LogDamage) -> Iterator[can.Message]:
    """The frames of the log at ``path`` (``-``: a candump -L stream on stdin)."""
    if str(path) == "-":
        return read_candump(sys.stdin.buffer, damage, "stdin")
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise LogError(f"{path}: is a directory, not a log (fleet reads directories)")
    if not stat.S_ISREG(mode):
        raise LogError(f"{path}: not a regular file")
    suffix = path.suffix.lower()
    if suffix == ".log":
        try:
            stream = path.open("rb")
        except OSError as exc:
            raise LogError(f"{path}: {exc.strerror or exc}") from None
        return _closing(read_candump(stream, damage, str(path)), stream)
    if suffix in (".asc", ".trc", ".csv"):
        _sniff_text(path)
    try:
        reader = can.LogReader(str(path))
    except LogError:
        raise
    except Exception as exc:  # BLFParseError, struct.error, ValueError, UnicodeDecodeError
        raise LogError(f"{path}: cannot read as a CAN log: {_why(exc)}"[:200]) from exc
    return _guarded(reader, damage, path)


def _closing(frames: Iterator[can.Message], stream: io.IOBase) -> Iterator[can.Message]:
    try:
        yield from frames
    finally:
        stream.close()


class Timeline:
    """Frames with times that are safe to decide on (see the module docstring)."""

    def __init__(self, frames: Iterator[can.Message], damage: LogDamage) -> None:
        self.frames = frames
        self.damage = damage

    def __iter__(self) -> Iterator[tuple[can.Message, float]]:
        damage = self.damage
        frames = self.frames
        last_raw: float | None = None  # the last raw time on the clock we follow
        last_t = 0.0  # the last time handed out
        offset = first = 0.0
        pending: can.Message | None = None
        n = 0
        while True:
            if pending is not None:
                msg, pending = pending, None
            else:
                following = next(frames, None)
                if following is None:
                    return
                msg = following
            n += 1
            raw = msg.timestamp
            if last_raw is None:
                if not math.isfinite(raw):  # the clock starts at the next frame's time
                    pending = next(frames, None)
                    later = math.nan if pending is None else pending.timestamp
                    damage.jump({"frame": n, "t_s": 0.0, "kind": "outlier", "jump_s": _num(raw)})
                    raw = later if math.isfinite(later) else 0.0
                last_raw = first = last_t = raw
                yield msg, raw
                continue
            step = raw - last_raw if math.isfinite(raw) else math.nan
            if -BACKWARD_TOLERANCE_S <= step <= JUMP_S:
                last_raw = raw
                last_t = raw + offset
                yield msg, last_t
                continue
            pending = next(frames, None)
            back = pending is None or (
                math.isfinite(pending.timestamp)
                and -BACKWARD_TOLERANCE_S <= pending.timestamp - last_raw <= JUMP_S
            )
            where = {"frame": n, "t_s": last_t - first}  # s from the first frame
            if not math.isfinite(raw) or back:  # one frame off the clock: the last time
                damage.jump({**where, "kind": "outlier", "jump_s": _num(step)})
                yield msg, last_t
                continue
            damage.jump({**where, "kind": "forward" if step > 0 else "backward", "jump_s": step})
            if step < 0:  # rebased: the log goes on from where it was
                offset += last_raw - raw
            last_raw = raw
            last_t = raw + offset
            yield msg, last_t


def _why(exc: BaseException) -> str:
    """``BLFParseError: ...``, ``struct.error: ...``: the exception in a few words."""
    kind = type(exc)
    name = kind.__name__ if kind.__module__ in ("builtins", "can.io.blf") else kind.__qualname__
    if name == "error":
        name = f"{kind.__module__}.error"
    return f"{name}: {exc}".rstrip(": ")[:120]


def _num(value: float) -> float | str:
    return value if math.isfinite(value) else str(value)
