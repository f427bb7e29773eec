"""Mangled frames never raise out of the receive path and never open the limits beyond
the safe state (tools/fuzz.py; the README states its million-frame run)."""

from __future__ import annotations

import pytest
from fuzz import fuzz  # tools/fuzz.py


@pytest.mark.parametrize("rate", [0.02, 0.5])
def test_fuzzed_frames_raise_nothing_and_hold_the_safe_state(rate):
    result = fuzz(frames=20_000, seed=1, rate=rate)
    assert result["exceptions"] == 0, result["exception_first"]
    assert result["above_safe_state"] == 0
    assert result["with_faults"] > 0  # the mangling was seen
    assert result["decisions"] > 1000
    assert sum(n for kind, n in result["mangled"].items() if kind != "clean") > 0
