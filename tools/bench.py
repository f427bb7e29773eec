"""Benchmarks (not timed tests): ``python tools/bench.py {model,gateway,analyze} [--json]``.

Each runs on one core (the process is pinned to CPU 0 and numpy's thread pools are held to
one thread) and prints what it measured; ``--json`` prints one object.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import contextlib  # noqa: E402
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


def _best_interleaved(fns: dict, repeats: int) -> dict:
    """Best time of each of ``fns`` over ``repeats`` rounds that run them in turn: on a
    machine whose speed drifts, ratios between them stay fair."""
    best = dict.fromkeys(fns, math.inf)
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def bench_model() -> dict:
    from gateway.inputs import JOINTS
    from gateway.params import load_params
    from gateway.stability import CraneModel, Joints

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


def _core_runs(log, model) -> tuple:
    """(receive and decide, receive alone): the core over ``log``'s frames decoded
    beforehand; the difference is what the decisions take."""
    import can

    from gateway.codec import Codec
    from gateway.core import GatewayCore

    codec = Codec()
    own = {t.frame_id for t in codec.tables.tx}
    frames = [
        (codec.decode(m.arbitration_id, m.data, m.is_extended_id), m.timestamp)
        for m in can.LogReader(str(log))
        if m.arbitration_id not in own
    ]

    def run(decide: bool) -> None:
        core = GatewayCore(model, codec.tables)
        for frame, t in frames:
            if core.receive(frame, t) and decide:
                core.decide(t)

    return (lambda: run(True)), (lambda: run(False))


def bench_analyze() -> dict:
    """analyze's frames/s against a bare python-can LogReader + cantools decode loop over
    the same log in the same run, and simulate's speed as a multiple of real time."""
    from pathlib import Path

    import can

    from firmware_model import simulate
    from gateway.analysis import analyze_log
    from gateway.codec import Codec
    from gateway.paper import variant_path
    from gateway.params import load_params
    from gateway.scenario import load_scenario
    from gateway.stability import CraneModel

    log = Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_closed_loop.log"
    model = CraneModel(load_params())
    codec = Codec()  # the DBC parsed once, outside the timings, for both loops
    by_id = {m.frame_id: m for m in codec.database.messages}

    def baseline() -> int:
        n = 0
        for msg in can.LogReader(str(log)):
            m = by_id.get(msg.arbitration_id)
            if m is not None:
                m.decode(msg.data)
            n += 1
        return n

    frames = baseline()
    with_decisions, receive_only = _core_runs(log, model)
    best = _best_interleaved(
        {
            "baseline": baseline,
            "analyze": lambda: analyze_log(log, model, codec=codec),
            "core": with_decisions,
            "receive": receive_only,
        },
        5,
    )
    base_s, analyze_s = best["baseline"], best["analyze"]
    decide_s = best["core"] - best["receive"]
    params = load_params()
    scenario = load_scenario(variant_path("III"))
    speed = {}
    for closed in (False, True):
        sim = simulate(scenario, params, closed_loop=closed, seed=0)
        speed["closed_loop" if closed else "open_loop"] = sim.duration_s / sim.cpu_s
    return {
        "log": log.name,
        "frames": frames,
        "analyze_fps": frames / analyze_s,
        "baseline_fps": frames / base_s,
        "ratio": base_s / analyze_s,
        # the core's decisions alone over the log, and the ratio they alone would allow;
        # and the ratio without them (our decode, validation and receive per frame)
        "decisions_s": decide_s,
        "ratio_bound_decisions": base_s / (base_s + decide_s),
        "ratio_without_decisions": base_s / (analyze_s - decide_s),
        "simulate_x_realtime_open_loop": speed["open_loop"],
        "simulate_x_realtime_closed_loop": speed["closed_loop"],
    }


def bench_gateway() -> dict:
    from bench_gateway import bench_gateway as run  # tools/bench_gateway.py

    return run()


def bench_fleet() -> dict:
    """fleet's sessions/s and frames/s on a LocalCluster of 1 and of 2 workers, in
    interleaved rounds with analyze in a plain loop over the same sessions in this
    process: the scaling to 2 workers and what Dask and the tables add per session.

    Wall-clock times are what a user waits; on a shared machine they move with the other
    jobs, so the CPU seconds of this process (client and schedulers) and of the workers
    are counted too (``*_cpu_s``): the overhead in CPU does not depend on the neighbours.
    ``loadavg`` is the 1-minute load average seen before each round (2 = both cores busy);
    ``others_cores`` how many cores the rest of the machine kept busy meanwhile (its busy
    CPU time less ours, over the wall time): what the numbers had to share the cores with.
    """
    import statistics
    import tempfile
    from pathlib import Path

    import psutil  # a dependency of distributed

    from firmware_model import simulate
    from firmware_model.logfile import write_log
    from gateway.analysis import analyze_log
    from gateway.fleet.cluster import open_client
    from gateway.fleet.run import run_fleet
    from gateway.params import load_params
    from gateway.scenario import load_scenario
    from gateway.stability import CraneModel

    if hasattr(os, "sched_setaffinity"):  # main() pinned us to one core: the workers need all
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    sessions, rounds = 12, 5
    params = load_params()
    model = CraneModel(params)
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "iii_slew.toml")
    names = ("loop", "workers_1", "workers_2")
    wall: dict[str, list[float]] = {name: [] for name in names}
    cpu: dict[str, list[float]] = {name: [] for name in names}
    others: dict[str, list[float]] = {name: [] for name in names}
    loadavg: list[float] = []
    start_s: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        files = []
        for k in range(sessions):  # equal sessions, seeds apart: the workers share evenly
            path = Path(tmp, "data", f"crane{k % 3}", f"s{k:02d}.log")
            path.parent.mkdir(parents=True, exist_ok=True)
            write_log(simulate(scenario, params, closed_loop=False, seed=k).frames, path)
            files.append(str(path))
        frames = sum(analyze_log(f, model).frames for f in files)
        clients, workers = {}, {}
        for n in (1, 2):
            t0 = time.perf_counter()
            clients[n] = stack.enter_context(open_client(workers=n))
            start_s[f"workers_{n}"] = time.perf_counter() - t0
            workers[n] = [psutil.Process(pid) for pid in clients[n].run(os.getpid).values()]
        runs = 0

        def fleet(n: int) -> None:
            nonlocal runs
            runs += 1
            out = Path(tmp, f"out{runs}")  # a new DIR: every session analysed
            summary = run_fleet(files, out, clients[n], report=False)
            assert summary.analysed == sessions and summary.errors == 0, summary

        def cpu_s(n: int | None) -> float:
            procs = workers[n] if n else []
            return time.process_time() + sum(sum(p.cpu_times()[:2]) for p in procs)

        def busy_s() -> float:  # the whole machine's
            t = psutil.cpu_times()
            return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)

        def loop() -> None:
            for f in files:
                analyze_log(f, model).as_json()

        for n in (1, 2):  # warm-up: imports and the crane model in every worker
            fleet(n)
        for _ in range(rounds):
            loadavg.append(os.getloadavg()[0])
            for name, fn, n in (
                ("loop", loop, None),
                ("workers_1", lambda: fleet(1), 1),
                ("workers_2", lambda: fleet(2), 2),
            ):
                c0, b0, t0 = cpu_s(n), busy_s(), time.perf_counter()
                fn()
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(cpu_s(n) - c0)
                others[name].append((busy_s() - b0 - cpu[name][-1]) / wall[name][-1])

    def spread(values: list[float]) -> dict:
        return {"min": min(values), "median": statistics.median(values), "max": max(values)}

    def per_round(f, a: list[float], b: list[float]) -> dict:
        return spread([f(x, y) for x, y in zip(a, b, strict=True)])

    result: dict = {
        "sessions": sessions,
        "frames": frames,
        "rounds": rounds,
        "cores": os.cpu_count(),
        "loadavg": spread(loadavg),
        "cluster_start_s": start_s,
    }
    for name in names:
        result[f"{name}_s"] = spread(wall[name])
        result[f"{name}_cpu_s"] = spread(cpu[name])
        result[f"{name}_others_cores"] = spread(others[name])
        result[f"{name}_sessions_per_s"] = spread([sessions / t for t in wall[name]])
        result[f"{name}_frames_per_s"] = spread([frames / t for t in wall[name]])
    one, two, plain = wall["workers_1"], wall["workers_2"], wall["loop"]
    scaling = per_round(lambda a, b: a / b, one, two)
    overhead = per_round(lambda a, b: 100.0 * (a - b) / b, one, plain)
    result["scaling_2_workers"] = scaling["median"]  # target >= 1.8
    result["scaling_2_workers_rounds"] = scaling
    result["overhead_pct"] = overhead["median"]  # target <= 5
    result["overhead_pct_rounds"] = overhead
    result["overhead_ms_per_session"] = per_round(lambda a, b: 1e3 * (a - b) / sessions, one, plain)
    result["cpu_overhead_pct_rounds"] = per_round(
        lambda a, b: 100.0 * (a - b) / b, cpu["workers_1"], cpu["loop"]
    )
    result["cpu_overhead_pct_rounds_2_workers"] = per_round(
        lambda a, b: 100.0 * (a - b) / b, cpu["workers_2"], cpu["loop"]
    )
    return result


BENCHES = {
    "model": bench_model,
    "analyze": bench_analyze,
    "gateway": bench_gateway,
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
            print(f"{key:24s} {value:,.2f}" if isinstance(value, float) else f"{key:24s} {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
