"""Benchmark of ``crane-gateway fleet`` (run through ``tools/bench.py fleet``)."""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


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
    import psutil  # a dependency of distributed

    from firmware_model import simulate
    from firmware_model.logfile import write_log
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.fleet.cluster import open_client
    from gateway.fleet.run import run_fleet
    from gateway.shell.analysis import analyze_log
    from gateway.study.scenario import load_scenario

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


if __name__ == "__main__":
    print(json.dumps(bench_fleet(), indent=2))
