"""The console script ``crane-gateway``: one explicit table of commands, each in its own module.

Every command module has ``add_arguments(parser)`` and ``run(args) -> int``. A
``GatewayError`` becomes ``error: ...`` on stderr and exit code 2; the traceback is shown
only with ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gateway.errors import GatewayError

# name -> (module under gateway.cli, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("run", "the gateway service on a CAN bus"),
    "evaluate": ("evaluate", "one crane configuration: CoG, reactions, tip-over moments, Wb"),
    "paper": ("paper", "the paper's three handling variants: table of findings and figures"),
    "optimize": ("optimize", "Wb-optimal and time-optimal move plans for a scenario"),
    "analyze": ("analyze", "the gateway core over a recorded session, no bus"),
    "fleet": ("fleet", "analyze over many sessions as Dask tasks: Parquet tables and a report"),
    "replay": ("replay", "play a recorded session onto a CAN bus with faithful timing"),
    "simulate": ("simulate", "a recorded session from a scenario, by the bench models"),
    "bench": ("bench", "the bench nodes in real time on a live bus against a gateway"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="crane-gateway", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(f"gateway.cli.{module_name}")
        command = sub.add_parser(name, help=help_text, description=help_text)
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


if __name__ == "__main__":
    sys.exit(main())
