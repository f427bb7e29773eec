import pytest

from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def model(params):
    return CraneModel(params)


def pytest_configure(config):
    """CRANE_GATEWAY_EXPECT_BUILD=compiled (CI's second run): refuse to test anything else,
    so that a run meant for the compiled build cannot test the pure sources instead."""
    import os

    import gateway

    expected = os.environ.get("CRANE_GATEWAY_EXPECT_BUILD")
    if expected and gateway.build() != expected:
        raise pytest.UsageError(
            f"CRANE_GATEWAY_EXPECT_BUILD={expected}, but gateway is {gateway.build()} "
            f"({gateway.__file__})"
        )


@pytest.fixture(autouse=True)
def _no_can_configuration_from_the_environment(monkeypatch):
    """python-can's environment configuration (CAN_INTERFACE, ...) of the machine running
    the tests would change what a command with no bus option opens."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)


def pytest_collection_modifyitems(config, items):
    """The real-kernel tests share vcan0 and vcan1: with pytest-xdist (``-n``) they all go
    to one worker (``--dist loadgroup``), one after another; the rest spread out."""
    for item in items:
        if item.get_closest_marker("socketcan"):
            item.add_marker(pytest.mark.xdist_group("vcan"))


def pytest_ignore_collect(collection_path, config):
    """``-m socketcan`` alone (the VM's run): a test module that does not mention the
    marker holds no such test, and is not imported. In the VM, where Python runs some 15x
    slower, importing all of them cost more than two minutes of the suite's fifteen."""
    if config.getoption("markexpr", "") != "socketcan" or collection_path.suffix != ".py":
        return None
    if not collection_path.name.startswith("test_"):
        return None
    text = collection_path.read_text(encoding="utf-8", errors="replace")
    return True if "socketcan" not in text else None
