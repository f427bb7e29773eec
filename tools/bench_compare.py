"""analyze's speed (or the gateway's CPU) in two or more versions of the code, side by
side: ``python tools/bench_compare.py REV [REV ...] [--bench gateway] [--rounds N] [--json]``.

Each REV (a commit, a branch, ``.`` for the working tree as it is) is checked out into a
temporary git worktree; then, round after round, a fresh process per version (the
versions in turn, so that a drift of the machine's speed hits them alike) measures what
``tools/bench.py analyze`` does (its ``analyze_runs``, this tree's, over the version's
code and its ``sessions/slew_overload_closed_loop.log``; best of 5 each in the process):
analyze against a bare LogReader + cantools loop, and the core's decisions alone. Prints
per version the ratio and the decisions' cost per baseline pass, min / median / max over
the rounds. ``--bench gateway``: ``tools/bench.py gateway``'s ``cpu_vs_bare_2000fps``
instead, the gateway's CPU share at 2,000 frames/s against a bare receive loop's (8 s
each, one pair per round). Pure Python always (the trees' .py files come first on the
path).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
ROOT = TOOLS.parent

# Run with the version's tree first on the path (its gateway package and sessions/), and
# this tree's tools/ for what is timed; each prints one JSON object.
MEASURE = {
    "analyze": """
import json, sys
from pathlib import Path
sys.path.append(sys.argv[1])
from bench import analyze_runs, interleaved
times = interleaved(analyze_runs(Path("sessions/slew_overload_closed_loop.log").resolve()), 5)
best = {name: min(t) for name, t in times.items()}
b = best["baseline"]
print(json.dumps({
    "ratio": b / best["analyze"],
    "decisions_per_baseline": (best["core"] - best["receive"]) / b,
}))
""",
    # tools/bench.py gateway's cpu_vs_bare_2000fps, one round of 8 s each
    "gateway": """
import json, sys
sys.path.append(sys.argv[1])
from bench_gateway import run_bare_receive, run_offered
gateway = run_offered(2000.0, 8.0)["cpu_share"]
bare = run_bare_receive(2000.0, 8.0)
print(json.dumps({"cpu_vs_bare_2000fps": gateway / bare, "cpu_share_2000fps": gateway}))
""",
}


class CompareError(Exception):
    """One line for the user: a REV that is no commit, a version that cannot be measured."""


def _worktree(rev: str, path: Path) -> Path:
    """``rev`` checked out at ``path`` (``.``: this tree, as it is)."""
    if rev == ".":
        return ROOT
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
    )
    if commit.returncode != 0:
        raise CompareError(f"{rev}: not a commit of {ROOT}")
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev], check=True
    )
    return path


def _measure(rev: str, tree: Path, bench: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}  # its .py files: pure Python, any venv
    out = subprocess.run(
        [sys.executable, "-c", MEASURE[bench], str(TOOLS)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:  # e.g. a version from before the layout: say why, in a line
        last = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise CompareError(f"{rev}: cannot be measured: {last}")
    return json.loads(out.stdout)


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text}: at least 1")
    return n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revs", nargs="+", metavar="REV", help="commits to compare; . = this tree")
    parser.add_argument("--bench", choices=sorted(MEASURE), default="analyze")
    parser.add_argument("--rounds", type=_positive, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):  # one core, as tools/bench.py
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    try:
        result = _compare(args.revs, args.bench, args.rounds)
    except CompareError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
        return 0
    for rev, keys in result.items():
        cells = "  ".join(
            f"{key} {v['min']:.3f} / {v['median']:.3f} / {v['max']:.3f}" for key, v in keys.items()
        )
        print(f"{rev:>12}  {cells}")
    return 0


def _compare(revs: list[str], bench: str, n_rounds: int) -> dict[str, dict[str, dict]]:
    """Per REV and measure: min / median / max over ``n_rounds`` rounds."""
    from bench_gateway import spread  # tools/bench_gateway.py, as tools/bench.py's

    with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
        trees = {}
        try:
            for i, rev in enumerate(revs):
                trees[rev] = _worktree(rev, Path(tmp) / str(i))
            rounds: dict[str, list[dict[str, float]]] = {rev: [] for rev in trees}
            for _ in range(n_rounds):
                for rev, tree in trees.items():
                    rounds[rev].append(_measure(rev, tree, bench))
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(
                        ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                        check=False,
                    )
    return {
        rev: {key: spread([r[key] for r in runs]) for key in runs[0]}
        for rev, runs in rounds.items()
    }


if __name__ == "__main__":
    sys.exit(main())
