import pytest

from gateway.params import load_params
from gateway.stability import CraneModel


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def model(params):
    return CraneModel(params)
