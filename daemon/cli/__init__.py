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
import sys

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


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Shows each option's default in ``--help`` (unless its help already says it, or it has none)."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        if (not action.option_strings or "default" in text or action.default is argparse.SUPPRESS
                or action.default in (None, False, [], ())):
            return text
        return f"{text} (default: %(default)s)"


class _Version(argparse.Action):
    """``--version``: the installed package's version, read only when asked."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from daemon.node.service import daemon_version

        print(f"sockd {daemon_version()} (Python {sys.version.split()[0]})")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sockd",
        description="Perception for the manipulation of socks: daemon, simulator, tools.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    parser.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging verbosity (default: INFO)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           formatter_class=DefaultsHelpFormatter)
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


