"""analyze's own candump -L parser (gateway/shell/logread.py) makes the frames python-can's
CanutilsLogReader makes, line for line: classic, extended, CAN FD, remote, error frames,
odd hex, a direction column, channels by name or number."""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.shell.logread import parse_candump_line

SLOTS = tuple(s for s in can.Message.__slots__ if not s.startswith("_") and s != "__weakref__")

hex_bytes = st.binary(max_size=64).map(lambda b: b.hex().upper())
data_part = st.one_of(
    hex_bytes,  # a data frame
    hex_bytes.map(lambda h: h + "A"),  # odd hex
    st.integers(0, 8).map(lambda n: f"R{n}") | st.just("R") | st.just("r"),  # remote
    st.tuples(st.integers(0, 3), hex_bytes).map(lambda fd: f"#{fd[0]}{fd[1]}"),  # CAN FD
)
can_id = st.one_of(
    st.integers(0, 0x7FF).map(lambda i: f"{i:03X}"),
    st.builds(  # extended, with candump's flag bits (error, remote, extended) or none
        lambda i, flags: f"{i | flags:08X}",
        st.integers(0, 0x1FFFFFFF),
        st.sampled_from([0, 0x20000000, 0x20000080, 0x40000000, 0x80000000, 0xE0000000]),
    ),
)
lines = st.builds(
    lambda t, channel, ident, data, direction: f"({t:.6f}) {channel} {ident}#{data}{direction}",
    st.floats(0, 4e9, allow_nan=False),
    st.sampled_from(["vcan0", "can1", "0", "12"]),
    can_id,
    data_part,
    st.sampled_from(["", " R", " T", " r", " t"]),
)


def _fields(m: can.Message) -> tuple:
    return tuple((getattr(m, s), type(getattr(m, s))) for s in SLOTS)


@settings(max_examples=300, deadline=None)
@given(st.lists(lines, min_size=1, max_size=20))
def test_each_line_is_the_frame_python_can_reads(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("candump") / "x.log"
    path.write_text("\n".join(text) + "\n")
    theirs = list(can.CanutilsLogReader(str(path)))
    assert len(theirs) == len(text)
    for line, m in zip(text, theirs, strict=True):
        assert _fields(parse_candump_line(line)) == _fields(m), line


def test_the_shipped_sessions_parse_as_python_can_reads_them():
    from pathlib import Path

    for path in sorted((Path(__file__).resolve().parents[1] / "sessions").glob("*.log")):
        theirs = can.CanutilsLogReader(str(path))
        ours = (parse_candump_line(line) for line in path.read_text().splitlines() if line)
        n = 0
        for a, b in zip(ours, theirs, strict=True):
            assert _fields(a) == _fields(b)
            n += 1
        assert n > 1000, path
