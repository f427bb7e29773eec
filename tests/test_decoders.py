"""gateway.network.decoders: the generated decoders give cantools' frames, bit for bit."""

from __future__ import annotations

import math
import random
from pathlib import Path

import can
import pytest

from gateway.network.codec import Codec, load_database
from gateway.network.decoders import decoder_source, layouts

SESSIONS = Path(__file__).resolve().parents[1] / "sessions"
LOGS = sorted(p for p in SESSIONS.iterdir() if p.suffix in (".log", ".blf"))


@pytest.fixture(scope="module")
def codecs() -> tuple[Codec, Codec]:
    database = load_database()
    return Codec(database), Codec(database, generated=False)


def _same(a, b) -> bool:
    """Equal, NaN-aware, and of the same types (an int where cantools gives an int)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def test_every_received_message_has_a_generated_decoder(codecs) -> None:
    generated, _ = codecs
    for check in generated.tables.rx:
        assert generated._by_id[check.frame_id].decoder is not None, check.message


@pytest.mark.parametrize("log", LOGS, ids=lambda p: p.name)
def test_identical_decoded_frames_on_every_shipped_session(codecs, log: Path) -> None:
    generated, reference = codecs
    n = 0
    for msg in can.LogReader(str(log)):
        args = (msg.arbitration_id, bytes(msg.data), msg.is_extended_id)
        assert _same(generated.decode(*args), reference.decode(*args)), (log.name, n, msg)
        n += 1
    assert n > 1000


def test_identical_on_random_payloads_of_every_id_and_length(codecs) -> None:
    generated, reference = codecs
    rng = random.Random(7)
    for message in generated.database.messages:
        for length in range(9):
            for _ in range(200):
                data = bytes(rng.randrange(256) for _ in range(length))
                a = generated.decode(message.frame_id, data)
                b = reference.decode(message.frame_id, data)
                assert _same(a, b), (message.name, data.hex())


def test_the_source_names_each_signal_it_computes() -> None:
    message = load_database().get_message_by_name("OutriggerLoad1")
    source = decoder_source(
        layouts(message), "Counter", "Status", [("Reaction", 1000.0)], ("Reaction", "Status")
    )
    assert "# Reaction" in source and "# Counter" in source
    assert "Extension" not in source  # not needed: not computed
    assert "-= 65536" in source  # the signed reaction


def test_messages_generated_code_cannot_do_keep_cantools() -> None:
    status = load_database().get_message_by_name("GatewayStatus")  # multiplexed pages
    assert layouts(status) is None
