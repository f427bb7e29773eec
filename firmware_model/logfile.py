"""Recorded sessions on disk: candump -L (.log), Vector ASC (.asc), BLF (.blf), PEAK TRC
(.trc) and python-can's CSV (.csv): every format python-can writes.

Timestamps are absolute, from a fixed epoch (``EPOCH_S``, 2024-01-01T00:00:00Z), so the
same scenario and seed always give the same file, byte for byte:

* ``.log``: exactly what ``candump -L`` writes, ``(1704067200.001230) vcan0 110#3B158C3C``
  (no direction suffix: python-can's ``CanutilsLogWriter`` appends `` R``/`` T``, which
  Wireshark and older can-utils do not read; python-can's ``CanutilsLogReader`` reads
  both);
* ``.asc``: python-can's ``ASCWriter``, with the header dates set to the epoch (in UTC)
  instead of the wall clock at writing; channel 1 for ``vcan0``/``can0`` (ASC and BLF
  count channels from 1);
* ``.blf``: python-can's ``BLFWriter`` (its header holds the first and last timestamp);
* ``.trc``, ``.csv``: python-can's ``TRCWriter`` (version 2.1, its start time the first
  frame's) and ``CSVWriter``.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path

import can

from firmware_model.virtual_bus import BusFrame
from gateway.shell.recorder import candump_line

EPOCH_S = 1_704_067_200.0  # 2024-01-01T00:00:00Z
FORMATS = (".log", ".asc", ".blf", ".trc", ".csv")


class _FixedDateASCWriter(can.ASCWriter):
    """ASCWriter whose header dates are the session's epoch, not the time of writing."""

    def __init__(self, file: str | Path, epoch_s: float, channel: int = 1) -> None:
        self._epoch = datetime.fromtimestamp(epoch_s, tz=UTC).replace(tzinfo=None)
        super().__init__(file, channel=channel)

    def _format_header_datetime(self, dt: datetime) -> str:  # python-can's hook
        return super()._format_header_datetime(self._epoch)


def log_format(path: str | Path) -> str | None:
    """The suffix of ``path`` if it is one we write, else None."""
    suffix = Path(path).suffix.lower()
    return suffix if suffix in FORMATS else None


def write_log(
    frames: Iterable[BusFrame],
    path: str | Path,
    *,
    channel: str = "vcan0",
    epoch_s: float = EPOCH_S,
) -> int:
    """Write ``frames`` to ``path`` in the format of its suffix; returns the frame count."""
    path = Path(path)
    suffix = log_format(path)
    if suffix is None:
        raise ValueError(f"{path}: unknown log format (use one of {', '.join(FORMATS)})")
    count = 0
    if suffix == ".log":
        with path.open("w", encoding="ascii", newline="\n") as out:
            lines = []
            for f in frames:
                lines.append(
                    candump_line(epoch_s + f.t_s, channel, f.frame.arbitration_id, f.frame.data)
                )
                count += 1
            out.writelines(lines)
        return count
    writers = {
        ".asc": lambda: _FixedDateASCWriter(path, epoch_s),
        ".blf": lambda: can.BLFWriter(path),
        ".trc": lambda: can.TRCWriter(path),
        ".csv": lambda: can.CSVWriter(path),
    }
    writer: can.io.MessageWriter = writers[suffix]()
    try:
        for f in frames:
            writer.on_message_received(
                can.Message(
                    timestamp=round(epoch_s + f.t_s, 6),
                    arbitration_id=f.frame.arbitration_id,
                    is_extended_id=f.frame.is_extended_id,
                    data=f.frame.data,
                    channel=channel,
                )
            )
            count += 1
    finally:
        writer.stop()
    return count
