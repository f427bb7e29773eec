"""The house's rules on its imports, folder by folder (README "Layout"):

* the decision core, the crane model and the network contract do no I/O and read no clock
  (no module there imports a bus, a clock, threads or sockets; the codec alone wraps
  cantools);
* each folder leans only on the ones below it (``LEANS_ON``);
* the product never imports the bench (firmware_model joins the CLI by an entry point).
"""

import ast
import subprocess
from pathlib import Path

import pytest

import gateway

PACKAGE = Path(gateway.__file__).parent
#: The folders that are pure, and the one module there allowed to wrap cantools.
PURE = ("crane", "core", "network")
IMPURE_IN_PURE = {"network/codec.py"}
#: Pure modules in a folder that is not: the monitor's state model (same frames, same view).
PURE_ELSEWHERE = {"monitor/state.py"}
FORBIDDEN = {
    "can",
    "cantools",
    "time",
    "threading",
    "socket",
    "asyncio",
    "random",
    "datetime",
    "select",
}
#: The package's base modules, which every folder may use: the errors, and the one safe
#: reader of the files a person hands us (gateway/tomlfile.py, which leans on errors only).
BASE = {"errors", "tomlfile"}
#: What each folder may import of the package (besides itself and BASE).
LEANS_ON = {
    "crane": BASE,
    "network": BASE | {"crane"},
    "core": BASE | {"crane", "network"},
    "study": BASE | {"crane", "network"},
    "shell": BASE | {"crane", "network", "core"},
    "monitor": BASE | {"crane", "network", "shell"},
    "fleet": BASE | {"crane", "network", "shell", "study"},
    "cli": BASE | {"crane", "network", "core", "shell", "study", "monitor", "fleet", "cli"},
}


def test_the_base_modules_lean_on_nothing_else() -> None:
    for name in BASE:
        used = {
            m.split(".")[1] for m in _imports(PACKAGE / f"{name}.py") if m.startswith("gateway.")
        }
        assert used <= BASE - {name}, used


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if len(p.relative_to(PACKAGE).parts) > 1)


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_follow_the_layout(path: Path) -> None:
    relative = path.relative_to(PACKAGE)
    folder = relative.parts[0]
    imported = _imports(path)
    assert not {m for m in imported if m.split(".")[0] == "firmware_model"}, "the bench"
    used = {m.split(".")[1] for m in imported if m.startswith("gateway.")} - {folder}
    assert used <= LEANS_ON[folder], used - LEANS_ON[folder]
    pure = folder in PURE and relative.as_posix() not in IMPURE_IN_PURE
    if pure or relative.as_posix() in PURE_ELSEWHERE:
        assert not {m.split(".")[0] for m in imported} & FORBIDDEN


def test_every_folder_has_its_rule() -> None:
    folders = {p.relative_to(PACKAGE).parts[0] for p in _modules()}
    assert folders <= set(LEANS_ON), folders - set(LEANS_ON)


# A user has only the repository: no file may send the reader outside it.
OUTSIDE = ("../" + "shared", "DESIGN" + ".md", "STYLE" + ".md")


def test_no_file_points_outside_the_repository() -> None:
    root = Path(__file__).resolve().parent.parent
    listed = subprocess.run(
        ["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True
    ).stdout.decode()
    pointing = []
    for name in filter(None, listed.split("\0")):
        path = root / name
        if not path.is_file() or path.suffix in {".png", ".blf", ".log"}:
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        pointing += [f"{name}: {word}" for word in OUTSIDE if word in text]
    assert not pointing
