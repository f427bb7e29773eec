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
