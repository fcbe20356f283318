"""The ``sockd`` command line.

Each subcommand lives in its own module, imported only when it runs, so that ``sockd --help`` is
fast. A subcommand module provides::

    HELP: str                                   # one line for ``sockd --help``
    def configure_parser(parser) -> None        # adds its arguments
    def run(args) -> int                        # returns the exit status
"""

from __future__ import annotations

import argparse
import importlib
import logging

#: subcommand name -> module implementing it
SUBCOMMANDS: dict[str, str] = {
    "run": "daemon.cli.run",
    "dataset": "sim.world.cli",
    "train": "daemon.cli.train",
    "daemon": "daemon.cli.daemon",
    "request": "daemon.cli.request",
    "sim": "sim.cli",
    "record": "daemon.cli.record",
    "replay": "daemon.cli.replay",
    "bench": "daemon.cli.bench",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sockd",
        description="Perception for the manipulation of socks: daemon, simulator, tools.",
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging verbosity (default: INFO)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.configure_parser(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


