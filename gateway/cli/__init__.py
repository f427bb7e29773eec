"""The console script ``crane-gateway``: one explicit table of commands, each in its own module,
and the commands other packages add (python-can's pattern for its interfaces).

Every command module has ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. The product's own are ``COMMANDS``; another package adds one through
the entry-point group ``PLUGINS`` (the bench's ``simulate`` and ``bench``, from
firmware_model/cli/), so the product never imports the bench. A ``GatewayError`` becomes
``error: ...`` on stderr and exit code 2; the traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import re
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from gateway import __version__, build
from gateway.errors import GatewayError

#: The product's commands: name -> module.
COMMANDS: dict[str, str] = {
    "run": "gateway.cli.run",
    "evaluate": "gateway.cli.evaluate",
    "paper": "gateway.cli.paper",
    "optimize": "gateway.cli.optimize",
    "analyze": "gateway.cli.analyze",
    "fleet": "gateway.cli.fleet",
    "monitor": "gateway.cli.monitor",
    "replay": "gateway.cli.replay",
}
#: The entry-point group through which other packages add commands (name = module).
PLUGINS = "crane_gateway.commands"


def plugin_commands() -> dict[str, str]:
    """name -> module of the commands installed packages add, by name (never one of the
    product's own)."""
    found = sorted(entry_points(group=PLUGINS), key=lambda ep: ep.name)
    return {ep.name: ep.value for ep in found if ep.name not in COMMANDS}


#: What argparse takes for a value although it begins with "-": a number, or a
#: comma-separated list of them (``--joints -10,112,139.8,2.4``).
NEGATIVE_NUMBERS = re.compile(r"^-\.?\d[\d.eE+\-]*(,[\d.eE+\-]*)*$")

LOG_LEVELS = ("debug", "info", "warning", "error")


def _common(suppress: bool) -> argparse.ArgumentParser:
    """--debug and --log-level, before the command or after it (``suppress``: the
    command's copy leaves the value given before it alone)."""
    common = argparse.ArgumentParser(add_help=False)
    default = {"default": argparse.SUPPRESS} if suppress else {}
    common.add_argument(
        "--debug", action="store_true", help="show the traceback of an error", **default
    )
    common.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        help="messages on stderr from this level on (default: info for run, else warning)",
        **default,
    )
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crane-gateway",
        description="Keeps a truck-mounted loader crane from tipping over: reads the joint "
        "encoders and outrigger load cells from CAN, estimates the stability indicator Wb "
        "(Kacalak, Budniak & Majewski) from a crane model and from the measured support "
        "reactions, and limits the moment-increasing motions at the valve controller.",
        epilog="Run 'crane-gateway COMMAND --help' for a command's options. "
        "Documentation: README.md and docs/ in the repository.",
        parents=[_common(suppress=False)],
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"crane-gateway {__version__} ({build()})",
        help="the version, and whether this build is compiled or pure Python",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in {**COMMANDS, **plugin_commands()}.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name, help=module.HELP, description=module.HELP, parents=[_common(suppress=True)]
        )
        # "-10,112,139.8,2.4" is a value (a list of numbers), not an option
        command._negative_number_matcher = NEGATIVE_NUMBERS
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command != "run":  # run sets up its own logging (logfmt, for journald)
        logging.basicConfig(level=(args.log_level or "warning").upper(), format="%(message)s")
    try:
        return int(args._run(args))
    except GatewayError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # piped into head, which has what it wanted: quietly, as cat
        _quiet_stdout()
        return 0


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of the broken pipe
    raises nothing at exit (the Python docs' recipe for SIGPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
