"""crane-gateway: a CAN-bus stability gateway for truck-mounted loader cranes.

The public API, importable from here (as h11 does; each from the module that is its
home, loaded on first use so that ``import gateway`` stays light):

* the crane: ``load_params``, ``CraneParams``, ``CraneModel``, ``Joints``;
* the network: ``Codec``, ``load_database``;
* the decision core: ``GatewayCore``, ``Decision``, ``Event``, ``EventKind``;
* the shell: ``GatewayService``, ``analyze_log``;
* the errors: ``GatewayError`` and its subclasses;
* ``__version__`` and ``build()`` ("compiled" or "pure").
"""

from __future__ import annotations

import importlib
from importlib.machinery import EXTENSION_SUFFIXES
from importlib.util import find_spec
from typing import Any

__version__ = "0.2.0"

#: Public name -> the module that is its home.
_API = {
    "load_params": "gateway.crane.params",
    "CraneParams": "gateway.crane.params",
    "CraneModel": "gateway.crane.stability",
    "Joints": "gateway.crane.joints",
    "Codec": "gateway.network.codec",
    "load_database": "gateway.network.codec",
    "GatewayCore": "gateway.core.decide",
    "Decision": "gateway.core.latches",
    "Event": "gateway.core.latches",
    "EventKind": "gateway.core.latches",
    "GatewayService": "gateway.shell.service",
    "analyze_log": "gateway.shell.analysis",
    "GatewayError": "gateway.errors",
    "ConfigError": "gateway.errors",
    "DbcError": "gateway.errors",
    "LogError": "gateway.errors",
    "BusError": "gateway.errors",
}
__all__ = ["__version__", "build", *_API]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'gateway' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next lookup is a plain one
    return value


def build() -> str:
    """Which build runs: "compiled" when the decision core is compiled (mypyc;
    packaging/crane_build.py), else "pure"."""
    spec = find_spec("gateway.core.decide")
    origin = spec.origin if spec is not None else None
    return "compiled" if origin and origin.endswith(tuple(EXTENSION_SUFFIXES)) else "pure"
