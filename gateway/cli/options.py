"""Options that several commands share, beside the bus's (``gateway.shell.bus``)."""

from __future__ import annotations

import argparse

from gateway.network.codec import Codec


def add_dbc_argument(parser: argparse.ArgumentParser) -> None:
    """``--dbc FILE``: the network's DBC, whose cycle times set every timeout and period."""
    parser.add_argument(
        "--dbc",
        metavar="FILE",
        help="the network's DBC: identifiers, layout, cycle times (default: the shipped crane.dbc)",
    )


def codec_from(args: argparse.Namespace) -> Codec:
    """The codec of ``--dbc`` (a bad file is a one-line DbcError), or of the shipped DBC."""
    dbc = getattr(args, "dbc", None)
    return Codec.from_file(dbc) if dbc else Codec()
