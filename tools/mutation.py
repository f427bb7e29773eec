"""Mutation score of the decision core: ``python tools/mutation.py [MODULE ...]``.

A small AST mutation runner of our own (no dependency beyond pytest). For each module it

1. copies the repository (without .git and .venv) to a temporary directory, so the working
   tree is never touched;
2. runs the module's test selection once with a line tracer, to learn which test executes
   which line of the module (lines run at import, or while a fixture wider than one test
   is set up, are "module level": every test, since every test may use what they made);
3. makes the mutants (operators below), one at a time: the mutated module is written into
   the copy, and the tests that executed the mutated lines are run with ``pytest -x``,
   fastest first, in a child forked from a process that has pytest, numpy, cantools and
   hypothesis already imported. A failing run kills the mutant, a passing one lets it
   survive; a run longer than ``--timeout-factor`` times the tests' own time (plus 10 s) is
   a timeout (counted as detected, as mutmut does). A mutant no test executes survives
   ("no coverage").

Operators: comparison boundary and negation (< <=, > >=, == !=, is / is not, in / not in,
both ways); arithmetic (+ -, * /, // /, ** *, % *), also in ``x op= y``; unary ``not x`` ->
``x`` and ``-x`` -> ``x``; ``and`` <-> ``or``; numeric constants n -> n + 1 and n -> 0 (0 ->
1); True <-> False; ``return e`` -> ``return None``. Strings, docstrings, annotations and
f-strings are not mutated.

The score is detected / (detected + survived), detected = killed + timeout. Mutants judged
equivalent are listed in ``tools/mutation_equivalent.txt`` (``path:line: mutation  # why``)
and leave the denominator: the table prints the raw and the adjusted score. Survivors are
written to ``--out`` (default ``out/mutation-survivors.txt``).

Not run in CI: a full run takes minutes per module on two cores. Examples::

    .venv/bin/python tools/mutation.py                  # every module
    .venv/bin/python tools/mutation.py limits e2e       # two of them
    .venv/bin/python tools/mutation.py --list           # modules and their tests
    .venv/bin/python tools/mutation.py e2e --show       # the mutants, without running
    .venv/bin/python tools/mutation.py decide --only out/mutation-survivors.txt  # rerun
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import os
import random
import re
import shutil
import signal
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.txt"

# module name -> (source file, test selection, tests deselected for speed). The selection
# also takes tests/test_mutants_<name>.py when it exists.
_CORE_TESTS = ["tests/test_core.py", "tests/test_efficacy.py"]
_SLOW = [
    # 8 s of hypothesis over the whole core; the table-driven tests reach the same lines
    "tests/test_core.py::test_fuzzed_frames_never_make_the_output_more_permissive",
    "tests/test_paper.py::test_paper_figures_are_written",  # matplotlib
]
MODULES: dict[str, tuple[str, list[str]]] = {
    "validation": ("gateway/network/validation.py", ["tests/test_validation.py"]),
    "e2e": ("gateway/network/e2e.py", ["tests/test_codec.py", "tests/test_validation.py"]),
    "decide": ("gateway/core/decide.py", [*_CORE_TESTS, "tests/test_schedule.py"]),
    "latches": ("gateway/core/latches.py", _CORE_TESTS),
    "estimation": ("gateway/core/estimation.py", _CORE_TESTS),
    "schedule": ("gateway/core/schedule.py", ["tests/test_schedule.py", *_CORE_TESTS]),
    "fusion": ("gateway/core/fusion.py", _CORE_TESTS),
    "limits": ("gateway/core/limits.py", [*_CORE_TESTS, "tests/test_codec.py"]),
    "plausibility": (
        "gateway/core/plausibility.py",
        ["tests/test_plausibility.py", *_CORE_TESTS],
    ),
    "stability": (
        "gateway/crane/stability.py",
        ["tests/test_stability.py", "tests/test_paper.py"],  # the model's own tests
    ),
}

# --- mutants ---------------------------------------------------------------------------------

_CMP_SWAP = {
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.Is: ast.IsNot,
    ast.IsNot: ast.Is,
    ast.In: ast.NotIn,
    ast.NotIn: ast.In,
}
_BIN_SWAP = {
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.FloorDiv: ast.Div,
    ast.Pow: ast.Mult,
    ast.Mod: ast.Mult,
}
_SYMBOL = {
    ast.Lt: "<",
    ast.LtE: "<=",
    ast.Gt: ">",
    ast.GtE: ">=",
    ast.Eq: "==",
    ast.NotEq: "!=",
    ast.Is: "is",
    ast.IsNot: "is not",
    ast.In: "in",
    ast.NotIn: "not in",
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.FloorDiv: "//",
    ast.Pow: "**",
    ast.Mod: "%",
    ast.And: "and",
    ast.Or: "or",
}


@dataclass
class Mutant:
    path: str
    line: int
    col: int
    end_line: int
    end_col: int
    stmt_line: int
    description: str
    replacement: str  # source of the replaced node
    index: int = 0
    outcome: str = ""
    tests: list[str] = field(default_factory=list)

    @property
    def key(self) -> str:
        return f"{self.path}:{self.line}:{self.col + 1}: {self.description}"


def _copy(node: ast.AST) -> ast.AST:
    return ast.parse(ast.unparse(node), mode="eval").body if isinstance(node, ast.expr) else node


class _Finder(ast.NodeVisitor):
    """Every mutation point of a module, in source order."""

    def __init__(self, path: str):
        self.path = path
        self.found: list[Mutant] = []
        self._stmt: list[ast.stmt] = []

    def _add(self, node: ast.AST, new: ast.AST, description: str, *, stmt: bool = False):
        text = ast.unparse(new)
        if not stmt:
            text = f"({text})"
        self.found.append(
            Mutant(
                self.path,
                node.lineno,
                node.col_offset,
                node.end_lineno,
                node.end_col_offset,
                self._stmt[-1].lineno if self._stmt else node.lineno,
                description,
                text,
            )
        )

    def generic_visit(self, node):
        is_stmt = isinstance(node, ast.stmt)
        if is_stmt:
            self._stmt.append(node)
        super().generic_visit(node)
        if is_stmt:
            self._stmt.pop()

    # not mutated: annotations, docstrings, f-strings, decorators' arguments stay as they are
    def visit_AnnAssign(self, node):
        self._stmt.append(node)
        if node.value is not None:
            self.visit(node.value)
        self._stmt.pop()

    def visit_arg(self, node):
        return

    def visit_JoinedStr(self, node):
        return

    def _visit_def(self, node):
        self._stmt.append(node)
        for d in node.args.defaults + [d for d in node.args.kw_defaults if d is not None]:
            self.visit(d)
        for s in node.body:
            self.visit(s)
        self._stmt.pop()

    visit_FunctionDef = visit_AsyncFunctionDef = _visit_def

    def visit_ClassDef(self, node):  # the body; not the bases nor the decorators
        self._stmt.append(node)
        for s in node.body:
            self.visit(s)
        self._stmt.pop()

    def visit_Compare(self, node):
        for i, op in enumerate(node.ops):
            new_op = _CMP_SWAP.get(type(op))
            if new_op is None:
                continue
            new = _copy(node)
            new.ops[i] = new_op()
            which = f" (comparison {i + 1})" if len(node.ops) > 1 else ""
            self._add(node, new, f"{_SYMBOL[type(op)]} -> {_SYMBOL[new_op]}{which}")
        self.generic_visit(node)

    def visit_BinOp(self, node):
        new_op = _BIN_SWAP.get(type(node.op))
        is_format = isinstance(node.left, ast.Constant) and isinstance(node.left.value, str)
        if new_op is not None and not is_format:
            new = _copy(node)
            new.op = new_op()
            self._add(node, new, f"{_SYMBOL[type(node.op)]} -> {_SYMBOL[new_op]}")
        self.generic_visit(node)

    def visit_AugAssign(self, node):
        new_op = _BIN_SWAP.get(type(node.op))
        if new_op is not None:
            new = ast.AugAssign(target=node.target, op=new_op(), value=node.value)
            self._stmt.append(node)
            self._add(node, new, f"{_SYMBOL[type(node.op)]}= -> {_SYMBOL[new_op]}=", stmt=True)
            self._stmt.pop()
        self.generic_visit(node)

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.Not):
            self._add(node, node.operand, "not x -> x")
        elif isinstance(node.op, ast.USub) and not isinstance(node.operand, ast.Constant):
            self._add(node, node.operand, "-x -> x")
        self.generic_visit(node)

    def visit_BoolOp(self, node):
        new = _copy(node)
        new.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        self._add(node, new, f"{_SYMBOL[type(node.op)]} -> {_SYMBOL[type(new.op)]}")
        self.generic_visit(node)

    def visit_Constant(self, node):
        v = node.value
        if isinstance(v, bool):
            self._add(node, ast.Constant(not v), f"{v} -> {not v}")
        elif isinstance(v, int | float) and not isinstance(v, complex):
            self._add(node, ast.Constant(v + 1), f"{v!r} -> {v + 1!r}")
            if v != 0:
                self._add(node, ast.Constant(type(v)(0)), f"{v!r} -> {type(v)(0)!r}")

    def visit_Expr(self, node):  # docstrings and bare strings
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return
        self.generic_visit(node)

    def visit_Return(self, node):
        self._stmt.append(node)
        if node.value is not None and not (
            isinstance(node.value, ast.Constant) and node.value.value is None
        ):
            self._add(node, ast.Return(ast.Constant(None)), "return e -> return None", stmt=True)
            self.visit(node.value)
        self._stmt.pop()


def mutants_of(path: str) -> list[Mutant]:
    source = (ROOT / path).read_text()
    finder = _Finder(path)
    finder.visit(ast.parse(source))
    found = sorted(finder.found, key=lambda m: (m.line, m.col, m.description))
    seen: dict[str, int] = defaultdict(int)
    for i, m in enumerate(found, 1):
        m.index = i
        seen[m.key] += 1
        if seen[m.key] > 1:  # two nodes at one place, as (a + b) + c and a + b
            m.description += f" [{seen[m.key]}]"
    return found


def apply(source: str, m: Mutant) -> str:
    """The source with the mutant's node replaced (offsets are in UTF-8 bytes)."""
    lines = source.encode().splitlines(keepends=True)
    head = b"".join(lines[: m.line - 1]) + lines[m.line - 1][: m.col]
    tail = lines[m.end_line - 1][m.end_col :] + b"".join(lines[m.end_line :])
    out = (head + m.replacement.encode() + tail).decode()
    ast.parse(out)  # a mutant must compile
    return out


# --- running ---------------------------------------------------------------------------------


def _warm() -> None:
    """Import what every test imports, once, before the forks (pytest: at the top)."""
    for name in ("numpy", "cantools", "can", "hypothesis", "matplotlib"):
        with contextlib.suppress(ImportError):
            __import__(name)


def _child(work: Path, args: list[str], extra_plugins: list, log: Path) -> None:
    """In a forked child: run pytest in the copy, exit with its code."""
    try:
        os.setpgid(0, 0)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.chdir(work)
        sys.path.insert(0, str(work))
        os.environ["PYTHONPATH"] = os.pathsep.join(
            [str(work), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
        sys.dont_write_bytecode = True
        base = ["-q", "-p", "no:cacheprovider", "-o", "addopts=", "--no-header"]
        for plugin in extra_plugins:
            plugin.start()
        rc = pytest.main(base + args, plugins=extra_plugins)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(rc))
    except BaseException:
        import traceback

        traceback.print_exc()
        os._exit(3)


def _run(work: Path, args: list[str], timeout_s: float, log: Path, plugins=()) -> int | None:
    """Exit code of pytest in a forked child; None if it ran over timeout_s."""
    sys.stdout.flush()
    pid = os.fork()
    if pid == 0:
        _child(work, args, list(plugins), log)
    _CHILD[0] = pid
    end = time.monotonic() + timeout_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > end:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.02)


_CHILD = [0]  # the running child's pid (its process group), for SIGTERM


def _terminate(*_) -> None:
    if _CHILD[0]:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(_CHILD[0], signal.SIGKILL)
    sys.exit(143)  # the temporary copy is removed on the way out


class _LineMap:
    """pytest plugin: the lines of one file each test executes (setup, call, teardown)."""

    def __init__(self, filename: str, out: Path):
        self.filename = filename
        self.out = out
        self.current = "<module>"
        self.lines: dict[str, set[int]] = defaultdict(set)
        self.durations: dict[str, float] = defaultdict(float)
        self.failed: list[str] = []

    def start(self) -> None:
        """In the child, before pytest: conftest.py imports modules before any hook."""
        import threading

        sys.settrace(self._global)
        threading.settrace(self._global)

    def _global(self, frame, event, arg):
        if frame.f_code.co_filename == self.filename:
            self.lines[self.current].add(frame.f_lineno)
            return self._local
        return None

    def _local(self, frame, event, arg):
        if event == "line":
            self.lines[self.current].add(frame.f_lineno)
        return self._local

    def pytest_runtest_logstart(self, nodeid, location):
        self.current = nodeid

    def pytest_runtest_logreport(self, report):
        self.durations[report.nodeid] += report.duration
        if report.failed:
            self.failed.append(report.nodeid)

    @pytest.hookimpl(wrapper=True)
    def pytest_fixture_setup(self, fixturedef, request):
        """A session, module or class fixture is made in the first test that asks for it,
        and used by others: the lines it runs belong to every test, not to that one."""
        if fixturedef.scope == "function":
            return (yield)
        current, self.current = self.current, "<fixture>"
        try:
            return (yield)
        finally:
            self.current = current

    def pytest_runtest_logfinish(self, nodeid, location):
        self.current = "<collect>"

    def pytest_sessionfinish(self, session, exitstatus):
        sys.settrace(None)
        data = {
            "lines": {k: sorted(v) for k, v in self.lines.items()},
            "durations": self.durations,
            "failed": self.failed,
        }
        self.out.write_text(json.dumps(data))


def selection(name: str, base: Path = ROOT, baseline: bool = False) -> list[str]:
    _path, tests = MODULES[name]
    own = f"tests/test_mutants_{name}.py"
    tests = [*tests, own] if (base / own).exists() and not baseline else list(tests)
    return tests + [a for s in _SLOW for a in ("--deselect", s)]


def _equivalent() -> dict[str, str]:
    out = {}
    if EQUIVALENT.exists():
        for raw in EQUIVALENT.read_text().splitlines():
            text, _, why = raw.partition("#")
            if text.strip():
                out[re.sub(r"\s+", " ", text.strip())] = why.strip()
    return out


@dataclass
class Score:
    name: str
    killed: int = 0
    survived: int = 0
    timeout: int = 0
    equivalent: int = 0
    seconds: float = 0.0
    total: int = 0  # mutants of the module (more than run with --limit or --sample)
    before: int = 0  # detected by the project's other tests alone (not test_mutants_*)

    def before_raw(self) -> float:
        n = self.killed + self.timeout + self.survived + self.equivalent
        return 100.0 * self.before / n if n else 100.0

    def before_adjusted(self) -> float:
        n = self.killed + self.timeout + self.survived
        return 100.0 * self.before / n if n else 100.0

    def raw(self) -> float:
        n = self.killed + self.timeout + self.survived + self.equivalent
        return 100.0 * (self.killed + self.timeout) / n if n else 100.0

    def adjusted(self) -> float:
        n = self.killed + self.timeout + self.survived
        return 100.0 * (self.killed + self.timeout) / n if n else 100.0


def _try(work: Path, tests: list[str], durations, args, log: Path) -> str:
    """Run ``tests`` against the mutant in place: killed, survived, timeout or error."""
    budget = args.timeout_factor * sum(durations[t] for t in tests) + 10
    rc = _run(work, ["-x", *tests], budget, log)
    if rc == 4:  # a test id made from the mutated module no longer exists: the files
        rc = _run(work, ["-x", *sorted({t.split("::")[0] for t in tests})], budget, log)
    if rc is None:
        return "timeout"
    if rc == 0:
        return "survived"
    if rc in (1, 2):  # tests failed, or the module no longer imports
        return "killed"
    return f"error (pytest exit {rc})"


def run_module(name: str, work: Path, args, equivalent: dict[str, str]) -> tuple[Score, list]:
    path, _ = MODULES[name]
    target = work / path
    original = target.read_text()
    score = Score(name)
    start = time.monotonic()
    logs = work / ".mutation-logs"
    logs.mkdir(exist_ok=True)

    # 1. which test runs which line, and how long each takes
    map_file = logs / f"{name}.map.json"
    plugin = _LineMap(str(target), map_file)
    rc = _run(work, selection(name, work, args.baseline), 3600, logs / f"{name}.map.log", [plugin])
    if rc != 0 or not map_file.exists():
        raise SystemExit(f"{name}: the tests fail unmutated (exit {rc}); see {logs}/{name}.map.log")
    data = json.loads(map_file.read_text())
    durations = data["durations"]
    by_line: dict[int, set[str]] = defaultdict(set)
    module_level: set[int] = set()
    for test, lines in data["lines"].items():
        for line in lines:
            if test in durations:
                by_line[line].add(test)
            else:
                module_level.add(line)
    everything = sorted(durations, key=lambda t: durations[t])

    mutants = mutants_of(path)
    score.total = len(mutants)
    if args.limit:
        mutants = mutants[: args.limit]
    if args.only is not None:  # the mutants of a survivors file, as after a full run
        mutants = [m for m in mutants if m.key in args.only]
    if args.sample and len(mutants) > args.sample:  # a fixed random sample, in order
        chosen = random.Random(args.seed).sample(mutants, args.sample)
        mutants = sorted(chosen, key=lambda m: m.index)
    survivors = []
    for m in mutants:
        if m.key in equivalent:
            m.outcome = "equivalent"
            score.equivalent += 1
            if args.verbose:
                print(f"  {m.index:4d} {m.outcome:22s} {m.key}", flush=True)
            continue
        span = set(range(m.line, m.end_line + 1)) | {m.stmt_line}
        if span & module_level:
            tests = everything
        else:
            tests = sorted(
                {t for line in span for t in by_line.get(line, ())}, key=lambda t: durations[t]
            )
        m.tests = tests
        if not tests:
            m.outcome = "survived (no coverage)"
        else:
            target.write_text(apply(original, m))
            for pyc in (target.parent / "__pycache__").glob(f"{target.stem}.*.pyc"):
                pyc.unlink()
            # the project's other tests first, then tests/test_mutants_<name>.py: one run
            # gives the score with and without the new tests
            own = f"tests/test_mutants_{name}.py"
            groups = [[t for t in tests if not t.startswith(own)]]
            groups.append([t for t in tests if t.startswith(own)])
            for n_group, group in enumerate(groups):
                if not group:
                    continue
                outcome = _try(work, group, durations, args, logs / f"{name}.mutant.log")
                new = n_group == 1 and outcome != "survived"
                m.outcome = f"{outcome} (new tests)" if new else outcome
                if outcome != "survived":
                    break
            target.write_text(original)
        if m.outcome in ("killed", "timeout"):
            score.before += 1
        if m.outcome.startswith("killed"):
            score.killed += 1
        elif m.outcome.startswith("timeout"):
            score.timeout += 1
        elif m.outcome.startswith("survived"):
            score.survived += 1
            survivors.append(m)
        else:  # an error of the runner: shown, counted as survived so it is never hidden
            score.survived += 1
            survivors.append(m)
        if args.verbose:
            print(f"  {m.index:4d} {m.outcome:22s} {m.key}", flush=True)
    target.write_text(original)
    score.seconds = time.monotonic() - start
    return score, survivors


def _write(out: str, survivors: list[Mutant]) -> None:
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w") as f:
        for m in survivors:
            f.write(f"{m.key}  # {m.outcome}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="tools/mutation.py",
        description=__doc__.split("\n\n")[0],
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "modules", nargs="*", metavar="MODULE", help=f"default: all of {', '.join(MODULES)}"
    )
    parser.add_argument("--out", default="out/mutation-survivors.txt", help="survivors go here")
    parser.add_argument("--list", action="store_true", help="modules and their tests, then exit")
    parser.add_argument("--show", action="store_true", help="print the mutants, do not run")
    parser.add_argument("--limit", type=int, default=0, help="only the first N mutants (tries)")
    parser.add_argument(
        "--sample", type=int, default=0, help="a random sample of N mutants per module"
    )
    parser.add_argument("--seed", type=int, default=14, help="of --sample")
    parser.add_argument(
        "--only",
        metavar="FILE",
        help="only the mutants listed in FILE (a survivors file): rerun them after new tests",
    )
    parser.add_argument(
        "--timeout-factor", type=float, default=5.0, help="timeout: this x the tests' time + 10 s"
    )
    parser.add_argument(
        "--baseline",
        action="store_true",
        help="without tests/test_mutants_MODULE.py: the score the other tests give",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="one line per mutant")
    args = parser.parse_args(argv)
    names = args.modules or list(MODULES)
    unknown = [n for n in names if n not in MODULES]
    if unknown:
        parser.error(f"unknown module {', '.join(unknown)}; known: {', '.join(MODULES)}")
    if args.list:
        for n in names:
            print(f"{n:13s} {MODULES[n][0]:34s} {' '.join(selection(n, ROOT, args.baseline))}")
        return 0
    if args.show:
        for n in names:
            for m in mutants_of(MODULES[n][0]):
                print(f"{m.index:4d} {m.key}")
        return 0

    if args.only is not None:
        text = Path(args.only).read_text().splitlines()
        args.only = {re.sub(r"\s+", " ", line.partition("  #")[0].strip()) for line in text}
    equivalent = _equivalent()
    signal.signal(signal.SIGTERM, _terminate)
    _warm()
    scores, survivors = [], []
    with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
        work = Path(tmp) / "repo"
        shutil.copytree(
            ROOT,
            work,
            ignore=shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.so", "*.egg-info"),
        )
        for n in names:
            print(f"{n}: {len(mutants_of(MODULES[n][0]))} mutants ...", flush=True)
            score, left = run_module(n, work, args, equivalent)
            scores.append(score)
            survivors += left
            print(f"{n}: {score.killed} killed, {score.survived} survived", flush=True)
            _write(args.out, survivors)
    head = (
        f"{'module':13s} {'killed':>6s} {'survived':>8s} {'timeout':>7s} {'equiv':>5s} "
        f"{'raw %':>6s} {'adj %':>6s} {'before raw/adj %':>16s} {'time':>6s}"
    )
    print(head)
    print("-" * len(head))
    for s in scores:
        before = f"{s.before_raw():.1f}/{s.before_adjusted():.1f}"
        run = s.killed + s.survived + s.timeout + s.equivalent
        if run < s.total:
            print(f"{s.name}: {run} of {s.total} mutants (--sample / --limit / --only)")
        print(
            f"{s.name:13s} {s.killed:6d} {s.survived:8d} {s.timeout:7d} {s.equivalent:5d} "
            f"{s.raw():6.1f} {s.adjusted():6.1f} {before:>16s} {s.seconds:5.0f}s"
        )
    print(
        "before: detected by the project's other tests alone, without "
        "tests/test_mutants_MODULE.py (run first; those run only on what survives them)"
    )
    _write(args.out, survivors)
    print(f"{len(survivors)} survivors in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
