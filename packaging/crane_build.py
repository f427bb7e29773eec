"""The build backend: setuptools', with an opt-in compiled build (mypyc).

    pip install .                                    the default: pure Python, no compiler
    CRANE_GATEWAY_BUILD=compiled pip install .       the hot modules compiled with mypyc
    CRANE_GATEWAY_BUILD=compiled pip wheel . -w dist the same as a wheel to ship

The compiled build needs a C compiler and the Python headers; it builds the same .py
files (setup.py lists them), so there is one source. ``crane-gateway --version`` says
which build runs. An editable install is always pure: a compiled one would put .so files
beside the sources, and the interpreter would import those instead of a .py edited after.
"""

from __future__ import annotations

import os

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403  (the rest of the backend as setuptools has it)

#: The mypy (with mypyc) the compiled build is made with, and numpy for its types (the
#: model's helpers take a float or an array: without numpy mypy cannot check them).
COMPILE_REQUIRES = ["mypy==2.4.1", "numpy>=1.24"]


def _compiled() -> bool:
    build = os.environ.get("CRANE_GATEWAY_BUILD", "pure")
    if build not in ("pure", "compiled"):
        raise ValueError(f"CRANE_GATEWAY_BUILD must be 'pure' or 'compiled', got {build!r}")
    return build == "compiled"


#: Set while setuptools runs setup.py only to ask for its requirements (mypy is not there
#: yet then; in the build itself a missing mypyc is an error, never a silent pure build).
REQUIRES_PHASE = "CRANE_GATEWAY_REQUIRES_PHASE"


def get_requires_for_build_wheel(config_settings=None):
    compiled = _compiled()  # an unknown build fails here, before any work
    os.environ[REQUIRES_PHASE] = "1"
    try:
        requires = _setuptools.get_requires_for_build_wheel(config_settings)
    finally:
        del os.environ[REQUIRES_PHASE]
    return [*requires, *COMPILE_REQUIRES] if compiled else requires


def get_requires_for_build_editable(config_settings=None):
    if _compiled():
        raise ValueError(
            "CRANE_GATEWAY_BUILD=compiled cannot be editable (its .so files would shadow "
            "edited .py files): install it with 'pip install .' instead of 'pip install -e .'"
        )
    return _setuptools.get_requires_for_build_editable(config_settings)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    get_requires_for_build_editable(config_settings)  # refuses a compiled one
    return _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
