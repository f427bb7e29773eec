"""Receive decoders generated from the DBC at start-up: one straight-line function per
message (shift, mask and scale of each signal it needs) instead of cantools' generic
decode. Shell side, with the codec.

The DBC stays the one source: ``layouts`` reads each signal's place from the cantools
``Message``; ``decoder_source`` writes the Python source of a function that takes the
payload and returns what ``Codec.decode`` puts into a ``DecodedFrame``: the alive
counter, the sender's Status, the SI values of the range-checked signals and the typed
reading (built by the codec's builder for that message). The arithmetic is cantools'
(``raw * scale + offset``, then the codec's factor to SI), so the frames are bitwise the
ones the cantools path gives; a test holds the two equal on every shipped session.
Messages it cannot do (big-endian or float signals, multiplexed pages) get None, and the
codec decodes them with cantools as before.

Why generate code: a generic loop over a table of signals costs several times the two or
three operations a signal needs, and the gateway decodes up to 9,000 frames a second. The
functions are made with ``exec`` from source built here only from the DBC's numbers; they
stay interpreted in the compiled build (mypyc compiles what is in the package's files).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

#: A generated decoder: payload -> (counter, status, SI values, reading).
Decoder = Callable[[bytes], tuple[Any, Any, tuple[float, ...], Any]]


class SignalLayout(NamedTuple):
    """Where one little-endian integer signal sits in the payload read as one integer."""

    name: str
    start: int  # bit
    length: int  # bits
    signed: bool
    scale: float
    offset: float

    @property
    def identity(self) -> bool:
        """cantools returns the raw integer itself (its IdentityConversion)."""
        return isinstance(self.scale, int) and self.scale == 1 and self.offset == 0


def layouts(message: Any) -> dict[str, SignalLayout] | None:
    """Signal name -> layout for ``message`` (a cantools Message), or None where generated
    code could not give cantools' values (then the codec keeps cantools' decode)."""
    if message.is_multiplexed() or message.is_container:
        return None
    out = {}
    for signal in message.signals:
        if signal.byte_order != "little_endian" or signal.is_float:
            return None
        if signal.start + signal.length > 8 * message.length:
            return None
        conversion = signal.conversion
        out[signal.name] = SignalLayout(
            signal.name,
            signal.start,
            signal.length,
            signal.is_signed,
            conversion.scale,
            conversion.offset,
        )
    return out


def _value(local: str, s: SignalLayout) -> list[str]:
    """Lines that leave signal ``s``'s physical value in the variable ``local`` (numbered
    locals: a DBC name may be a Python keyword, or ``v``)."""
    mask = (1 << s.length) - 1
    raw = f"(v >> {s.start}) & {mask}" if s.start else f"v & {mask}"
    lines = [f"    {local} = {raw}  # {s.name}"]
    if s.signed:
        lines += [
            f"    if {local} >= {1 << (s.length - 1)}:",
            f"        {local} -= {1 << s.length}",
        ]
    if not s.identity:
        lines.append(f"    {local} = {local} * {s.scale!r} + {s.offset!r}")
    return lines


def decoder_source(
    signals: dict[str, SignalLayout],
    counter: str | None,
    status: str | None,
    ranged: Sequence[tuple[str, float]],
    build_args: Sequence[str],
) -> str:
    """Source of ``decode(data)``: ``(counter, status, values, build(*build_args))`` with
    ``values`` the ``ranged`` signals times their factor to SI; a missing counter or
    status is None. Only the signals named are computed."""
    needed = {name for name, _ in ranged} | set(build_args)
    needed |= {n for n in (counter, status) if n is not None}
    local = {name: f"s{i}" for i, name in enumerate(signals) if name in needed}
    lines = ["def decode(data):", "    v = from_bytes(data, 'little')"]
    for name, variable in local.items():  # in the DBC's order
        lines += _value(variable, signals[name])
    values = ", ".join(f"{local[name]} * {factor!r}" for name, factor in ranged)
    if len(ranged) == 1:
        values += ","
    head = ", ".join(local[n] if n is not None else "None" for n in (counter, status))
    args = ", ".join(local[name] for name in build_args)
    lines.append(f"    return ({head}, ({values}), build({args}))")
    return "\n".join(lines) + "\n"


def compile_decoder(source: str, build: Callable[..., Any], message: str) -> Decoder:
    """The function ``decoder_source`` wrote, calling ``build`` for the reading."""
    namespace: dict[str, Any] = {"from_bytes": int.from_bytes, "build": build}
    exec(compile(source, f"<decoder of {message}>", "exec"), namespace)
    decoder: Decoder = namespace["decode"]
    return decoder
