"""The compiled build's extension modules (packaging/crane_build.py has the switch); the
rest of the package's metadata is in pyproject.toml."""

import os

from setuptools import setup

#: Compiled with mypyc in the compiled build: the decision core and the per-frame path.
#: Never here: gateway/stability_batch.py (numpy arrays through the model's helpers), the
#: shell (python-can, threads, clocks), the CLI.
COMPILED = [
    "gateway/analysis.py",
    "gateway/codec.py",
    "gateway/core.py",
    "gateway/decoders.py",
    "gateway/e2e.py",
    "gateway/faults.py",
    "gateway/fusion.py",
    "gateway/limits.py",
    "gateway/plausibility.py",
    "gateway/schedule.py",
    "gateway/stability.py",
    "gateway/validation.py",
]

ext_modules = []
compiled = os.environ.get("CRANE_GATEWAY_BUILD") == "compiled"
if compiled and not os.environ.get("CRANE_GATEWAY_REQUIRES_PHASE"):
    from mypyc.build import mypycify

    ext_modules = mypycify(["--ignore-missing-imports", *COMPILED], opt_level="3")

setup(ext_modules=ext_modules)
