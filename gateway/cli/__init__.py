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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crane-gateway",
        description="A CAN-bus stability gateway for truck-mounted loader cranes: the safety "
        "indicator Wb of Kacalak, Budniak & Majewski (2018), from a crane model and from the "
        "measured support reactions.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument(
        "--version",
        action="version",
        version=f"crane-gateway {__version__} ({build()})",
        help="the version, and whether this build is compiled or pure Python",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in {**COMMANDS, **plugin_commands()}.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except GatewayError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
