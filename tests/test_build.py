"""The opt-in compiled build: one source, the build reported, no stale compiled modules."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import pytest

import gateway

ROOT = Path(__file__).resolve().parents[1]


def _backend():
    spec = importlib.util.spec_from_file_location(
        "crane_build", ROOT / "packaging" / "crane_build.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_version_says_which_build_runs() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "gateway.cli", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0
    assert out.stdout.strip() == f"crane-gateway {gateway.__version__} ({gateway.build()})"


def test_the_build_is_what_the_core_module_is() -> None:
    import gateway.core.decide

    compiled = gateway.core.decide.__file__.endswith(tuple(EXTENSION_SUFFIXES))
    assert gateway.build() == ("compiled" if compiled else "pure")


def test_the_source_tree_holds_no_compiled_module() -> None:
    """An in-place compiled build would shadow the .py files it was made from."""
    stale = [p for suffix in EXTENSION_SUFFIXES for p in (ROOT / "gateway").rglob(f"*{suffix}")]
    assert stale == []


def test_a_compiled_editable_install_is_refused(monkeypatch) -> None:
    backend = _backend()
    monkeypatch.setenv("CRANE_GATEWAY_BUILD", "compiled")
    with pytest.raises(ValueError, match="cannot be editable"):
        backend.get_requires_for_build_editable()


def test_an_unknown_build_is_refused(monkeypatch) -> None:
    backend = _backend()
    monkeypatch.setenv("CRANE_GATEWAY_BUILD", "fast")
    with pytest.raises(ValueError, match="'pure' or 'compiled'"):
        backend.get_requires_for_build_wheel()


def test_the_compiled_modules_exist_and_leave_the_batch_model_out() -> None:
    setup = (ROOT / "setup.py").read_text()
    listed = [line.strip().strip('",') for line in setup.splitlines() if "gateway/" in line]
    compiled = [p for p in listed if p.endswith(".py") and not p.startswith("#")]
    assert compiled and all((ROOT / p).is_file() for p in compiled)
    assert "gateway/crane/stability_batch.py" not in compiled


def test_the_public_api_is_importable_from_the_package() -> None:
    for name in gateway.__all__:
        assert getattr(gateway, name) is not None, name
    assert gateway.GatewayCore.__module__ == "gateway.core.decide"
    with pytest.raises(AttributeError):
        gateway.no_such_thing  # noqa: B018
