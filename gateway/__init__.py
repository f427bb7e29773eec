"""crane-gateway: a CAN-bus stability gateway for truck-mounted loader cranes."""

from importlib.machinery import EXTENSION_SUFFIXES
from importlib.util import find_spec

__version__ = "0.1.0"


def build() -> str:
    """Which build runs: "compiled" when the decision core is compiled (mypyc;
    packaging/crane_build.py), else "pure"."""
    spec = find_spec("gateway.core.decide")
    origin = spec.origin if spec is not None else None
    return "compiled" if origin and origin.endswith(tuple(EXTENSION_SUFFIXES)) else "pure"
