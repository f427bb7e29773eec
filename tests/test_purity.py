"""The decision core does no I/O and reads no clock (STYLE.md 1): checked on its imports."""

import ast
from pathlib import Path

import pytest

import gateway

CORE = [
    "core/decide",
    "core/fusion",
    "core/limits",
    "core/plausibility",
    "network/validation",
    "network/values",
    "network/faults",
    "network/e2e",
    "crane/stability",
    "crane/stability_batch",
    "core/schedule",
    "study/trajectory",
    "study/scenario",
    "crane/params",
]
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


@pytest.mark.parametrize("name", CORE)
def test_core_module_imports_nothing_that_does_io(name):
    path = Path(gateway.__file__).parent / f"{name}.py"
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            imported.add(node.module.split(".")[0])
            allowed = [*(c.replace("/", ".") for c in CORE), "errors"]
            if node.module.startswith("gateway.") and node.module[8:] not in allowed:
                imported.add(node.module)  # a core module may only lean on core modules
    assert not imported & FORBIDDEN, imported & FORBIDDEN
    assert not {m for m in imported if m.startswith("gateway.")}, imported
