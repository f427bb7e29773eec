"""analyze's memory over long sessions: ``python tools/bench_analyze_memory.py FRAMES``
runs ``analyze_messages`` over FRAMES frames (a shipped open-loop session played again and
again, its clock running on) in this process and prints one JSON object with the peak RSS;
``tools/bench.py analyze`` runs it in fresh processes of two lengths, in interleaved
rounds, for ``analyze_rss_mib_per_mframe``.

The frames are made as they are consumed (never held in a list), so what grows is what
analyze keeps.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path

import can

SESSION = Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_open_loop.log"


def frames(n: int):
    base = [
        (m.timestamp, m.arbitration_id, bytes(m.data), m.is_extended_id)
        for m in can.LogReader(str(SESSION))
    ]
    t0 = base[0][0]
    span = base[-1][0] - t0 + 0.01
    k = 0
    lap = 0
    while k < n:
        for ts, ident, data, ext in base:
            if k >= n:
                return
            yield can.Message(
                timestamp=ts + lap * span, arbitration_id=ident, data=data, is_extended_id=ext
            )
            k += 1
        lap += 1


def main() -> int:
    n = int(sys.argv[1])
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.shell.analysis import analyze_messages

    model = CraneModel(load_params())
    start = time.perf_counter()
    result = analyze_messages(frames(n), model)
    seconds = time.perf_counter() - start
    rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    print(json.dumps({"frames": result.frames, "rss_mib": rss_mib, "seconds": seconds}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
