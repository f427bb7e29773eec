"""The opt-in compiled build: one source, the build reported, no stale compiled modules."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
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


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory) -> Path:
    """The pure wheel built from this tree, installed into a new venv that sees this
    interpreter's packages for the dependencies (their install is pip's job, not ours)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # Built from a copy: setuptools writes build/ and *.egg-info into the tree it builds,
    # and the two tests that use this run in two pytest-xdist workers at once.
    source = tmp / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "build", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis",
    ))  # fmt: skip
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
         "-w", str(tmp), str(source)],
        check=True, env={**os.environ, "CRANE_GATEWAY_BUILD": "pure"},
    )  # fmt: skip
    (wheel,) = tmp.glob("crane_gateway-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(venv)}))
    site.mkdir(parents=True, exist_ok=True)
    deps = [p for p in map(Path, sys.path) if p.name == "site-packages" and p.is_dir()]
    (site / "deps.pth").write_text("".join(f"{p}\n" for p in deps))
    subprocess.run(
        # --ignore-installed: the dependencies' site may hold this very version already
        [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
         "-q", "--no-deps", "--ignore-installed", str(wheel)],
        check=True,
    )  # fmt: skip
    return venv


def _from_wheel(venv: Path, *argv: str) -> subprocess.CompletedProcess:
    # outside the source tree, so that the wheel's package is the one imported
    return subprocess.run(
        [str(venv / "bin" / "crane-gateway"), *argv],
        capture_output=True, text=True, cwd=venv, env={**os.environ, "PYTHONPATH": ""},
    )  # fmt: skip


def test_the_wheel_runs_the_main_job(wheel_venv: Path) -> None:
    version = _from_wheel(wheel_venv, "--version")
    assert version.stdout.strip() == f"crane-gateway {gateway.__version__} (pure)"
    paper = _from_wheel(wheel_venv, "paper", "--json")
    assert paper.returncode == 0, paper.stderr
    assert set(json.loads(paper.stdout)["variants"]) == {"I", "II", "III"}


def test_the_wheel_carries_what_docs_service_md_installs(wheel_venv: Path) -> None:
    share = wheel_venv / "share" / "crane-gateway"
    unit, example = share / "crane-gateway.service", share / "hiab_xs111.toml"
    assert "ExecStart=/opt/crane-gateway/bin/crane-gateway run" in unit.read_text()
    assert example.read_bytes() == (ROOT / "gateway" / "data" / "hiab_xs111.toml").read_bytes()
    assert (wheel_venv / "share" / "doc" / "crane-gateway" / "service.md").is_file()
    # the install steps: the example, copied as the crane's file, loads
    crane = wheel_venv / "crane.toml"
    shutil.copy(example, crane)
    loaded = _from_wheel(wheel_venv, "evaluate", "--joints", "0,112,139.8,2.4",
                         "--config", str(crane), "--json")  # fmt: skip
    assert loaded.returncode == 0, loaded.stderr
    assert set(docs_steps := _service_md_share_files()) <= {p.name for p in share.iterdir()}
    assert docs_steps


def _service_md_share_files() -> set[str]:
    """The files docs/service.md copies out of ``$share``."""
    text = (ROOT / "docs" / "service.md").read_text()
    return set(re.findall(r"\$share/([\w.-]+)", text))


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_the_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    unit = tmp_path / "crane-gateway.service"
    unit.write_text((ROOT / "packaging" / "crane-gateway.service").read_text())
    done = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True
    )
    # the unit names a binary and a device of the crane controller, absent here
    problems = [
        line for line in done.stderr.splitlines()
        if line.strip() and "/opt/crane-gateway/bin/crane-gateway" not in line
        and "sys-subsystem-net-devices-can0" not in line
    ]  # fmt: skip
    assert not problems, problems
