"""The compiled build's extension modules (packaging/crane_build.py has the switch); the
rest of the package's metadata is in pyproject.toml."""

import os

from setuptools import setup

#: Compiled with mypyc in the compiled build: the decision core and the per-frame path.
#: Never here: gateway/crane/stability_batch.py (numpy arrays through the model's helpers), the
#: shell (python-can, threads, clocks), the CLI.
COMPILED = [
    "gateway/shell/analysis.py",
    "gateway/network/codec.py",
    "gateway/core/decide.py",
    "gateway/core/estimation.py",
    "gateway/core/latches.py",
    "gateway/network/decoders.py",
    "gateway/network/e2e.py",
    "gateway/network/faults.py",
    "gateway/core/fusion.py",
    "gateway/core/limits.py",
    "gateway/core/plausibility.py",
    "gateway/core/schedule.py",
    "gateway/crane/stability.py",
    "gateway/network/validation.py",
]

ext_modules = []
compiled = os.environ.get("CRANE_GATEWAY_BUILD") == "compiled"
if compiled and not os.environ.get("CRANE_GATEWAY_REQUIRES_PHASE"):
    from mypyc.build import mypycify

    ext_modules = mypycify(["--ignore-missing-imports", *COMPILED], opt_level="3")

setup(ext_modules=ext_modules)
