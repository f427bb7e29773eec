"""Benchmarks (not timed tests): ``python tools/bench.py {model,gateway,analyze} [--json]``
(``analyze_memory``: only analyze's RSS per million frames, part of ``analyze``).

Each runs on one core (the process is pinned to CPU 0 and numpy's thread pools are held to
one thread) and prints what it measured; ``--json`` prints one object.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def _best_of(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def interleaved(fns: dict, rounds: int) -> dict[str, list[float]]:
    """The time of each of ``fns`` in each of ``rounds`` rounds that run them in turn: on
    a machine whose speed drifts, ratios within a round stay fair."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def bench_model() -> dict:
    from gateway.crane.joints import JOINTS, Joints
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel

    params = load_params()
    model = CraneModel(params)
    rng = np.random.default_rng(0)
    lows = [params.joint_ranges[j].low for j in JOINTS]
    highs = [params.joint_ranges[j].high for j in JOINTS]
    poses = [Joints(*q) for q in rng.uniform(lows, highs, size=(1000, 4))]

    def scalar():
        for pose in poses:
            model.evaluate(pose)

    scalar_s = _best_of(scalar, 20) / len(poses)
    n = 65536
    batch = rng.uniform(lows, highs, size=(n, 4))
    batch_s = _best_of(lambda: model.evaluate_batch(batch), 20)
    return {
        "scalar_eval_us": scalar_s * 1e6,
        "batch_configs_per_s": n / batch_s,
        "batch_size": n,
        "poses": "uniform over the whole joint ranges (about 15 % with a support lifted)",
    }


def analyze_runs(log) -> dict:
    """What ``bench_analyze`` times over ``log``, each a callable: ``baseline`` (a bare
    python-can LogReader + cantools decode loop), ``analyze``, and the core over the log's
    frames decoded beforehand, with (``core``) and without (``receive``) deciding; the
    last two differ by what the decisions take. Also used by tools/bench_compare.py on
    other versions of the code (only what every version since the layout has)."""
    import can

    from gateway.core.decide import GatewayCore
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.network.codec import Codec
    from gateway.shell.analysis import analyze_log

    model = CraneModel(load_params())
    codec = Codec()  # the DBC parsed once, outside the timings, for every run
    by_id = {m.frame_id: m for m in codec.database.messages}
    own = {t.frame_id for t in codec.tables.tx}
    frames = [
        (codec.decode(m.arbitration_id, m.data, m.is_extended_id), m.timestamp)
        for m in can.LogReader(str(log))
        if m.arbitration_id not in own
    ]

    def baseline() -> None:
        for msg in can.LogReader(str(log)):
            m = by_id.get(msg.arbitration_id)
            if m is not None:
                m.decode(msg.data)

    def core(decide: bool) -> None:
        c = GatewayCore(model, codec.tables)
        for frame, t in frames:
            if c.receive(frame, t) and decide:
                c.decide(t)

    return {
        "baseline": baseline,
        "analyze": lambda: analyze_log(log, model, codec=codec),
        "core": lambda: core(True),
        "receive": lambda: core(False),
    }


def bench_analyze(rounds: int = 9) -> dict:
    """analyze's frames/s against a bare python-can LogReader + cantools decode loop over
    the same log, each round's ratio against that round's baseline (min / median / max
    over ``rounds`` interleaved rounds), and simulate's speed as a multiple of real time."""
    import statistics
    from pathlib import Path

    import can
    from bench_gateway import spread  # tools/bench_gateway.py

    from firmware_model import simulate
    from gateway.crane.params import load_params
    from gateway.study.paper import variant_path
    from gateway.study.scenario import load_scenario

    log = Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_closed_loop.log"
    frames = sum(1 for _ in can.LogReader(str(log)))
    times = interleaved(analyze_runs(log), rounds)
    # per round, against that round's baseline: the machine's speed drifts between rounds
    base = times["baseline"]
    decide = [c - r for c, r in zip(times["core"], times["receive"], strict=True)]
    ratio = [b / a for b, a in zip(base, times["analyze"], strict=True)]
    bound = [b / (b + d) for b, d in zip(base, decide, strict=True)]
    without = [b / (a - d) for b, a, d in zip(base, times["analyze"], decide, strict=True)]
    params = load_params()
    scenario = load_scenario(variant_path("III"))
    speed = {}
    for closed in (False, True):
        sim = simulate(scenario, params, closed_loop=closed, seed=0)
        speed["closed_loop" if closed else "open_loop"] = sim.duration_s / sim.cpu_s
    return {
        "log": log.name,
        "frames": frames,
        "rounds": rounds,
        "ratio": spread(ratio),
        "analyze_fps": frames / statistics.median(times["analyze"]),
        "baseline_fps": frames / statistics.median(base),
        # the core's decisions alone over the log (per baseline pass), the ratio they alone
        # would allow, and the ratio without them (our parse, decode, validation, receive)
        "decisions_per_baseline": spread([d / b for d, b in zip(decide, base, strict=True)]),
        "ratio_bound_decisions": spread(bound),
        "ratio_without_decisions": spread(without),
        "simulate_x_realtime_open_loop": speed["open_loop"],
        "simulate_x_realtime_closed_loop": speed["closed_loop"],
        **bench_analyze_memory(),
    }


def bench_analyze_memory(rounds: int = 3, small: int = 1_000_000, large: int = 2_000_000) -> dict:
    """analyze's RSS per million frames beyond the first: the peak RSS of fresh processes
    over ``small`` and ``large`` frames (tools/bench_analyze_memory.py), in interleaved
    rounds; min / median / max of (large - small) / (large - small frames) over them."""
    import statistics
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent / "bench_analyze_memory.py"

    def run(n: int) -> dict:
        out = subprocess.run(
            [sys.executable, str(script), str(n)], capture_output=True, text=True, check=True
        )
        return json.loads(out.stdout)

    per_mframe, rss = [], {small: [], large: []}
    fps = []
    for _ in range(rounds):
        a, b = run(small), run(large)
        rss[small].append(a["rss_mib"])
        rss[large].append(b["rss_mib"])
        fps += [a["frames"] / a["seconds"], b["frames"] / b["seconds"]]
        per_mframe.append((b["rss_mib"] - a["rss_mib"]) / ((large - small) / 1e6))
    return {
        "analyze_rss_mib_per_mframe": statistics.median(per_mframe),
        "analyze_rss_mib_per_mframe_min": min(per_mframe),
        "analyze_rss_mib_per_mframe_max": max(per_mframe),
        "analyze_rss_target_mib_per_mframe": 2.0,
        f"analyze_rss_mib_at_{small // 1000}k_frames": statistics.median(rss[small]),
        f"analyze_rss_mib_at_{large // 1000}k_frames": statistics.median(rss[large]),
        "analyze_memory_fps_median": statistics.median(fps),
        "analyze_memory_rounds": rounds,
    }


def bench_gateway() -> dict:
    from bench_gateway import bench_gateway as run  # tools/bench_gateway.py

    return run()


def bench_monitor() -> dict:
    from bench_monitor import bench_monitor as run  # tools/bench_monitor.py

    return run()


def bench_fleet() -> dict:
    from bench_fleet import bench_fleet as run  # tools/bench_fleet.py

    return run()


BENCHES = {
    "model": bench_model,
    "analyze": bench_analyze,
    "analyze_memory": bench_analyze_memory,
    "gateway": bench_gateway,
    "monitor": bench_monitor,
    "fleet": bench_fleet,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", choices=sorted(BENCHES))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    _pin_one_core()
    result = BENCHES[args.bench]()
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:24s} {_text(value)}")
    return 0


def _text(value) -> str:
    """A figure for the terminal: floats rounded, a spread as ``min / median / max v / v / v``."""
    if isinstance(value, float):
        return f"{value:,.3f}"
    if (
        isinstance(value, dict)
        and value
        and all(isinstance(v, float | int) for v in value.values())
    ):
        return " / ".join(value.keys()) + " " + " / ".join(_text(v) for v in value.values())
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else str(value)


if __name__ == "__main__":
    raise SystemExit(main())
