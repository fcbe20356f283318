"""``sockd bench``: the benchmarks of a source checkout (``bench/`` is not installed with the product).

The verb finds the checkout this package was installed from (an editable install, ``make venv``)
and runs its ``bench.cli``; from an installed wheel it says where the benchmarks are instead.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

HELP = "run the benchmarks of a source checkout (JSON and PNG under bench/out/)"

#: the repository root of a source checkout (daemon/cli/bench.py -> ../../..)
CHECKOUT = Path(__file__).resolve().parents[2]


def _bench_cli():
    if not (CHECKOUT / "bench" / "cli.py").is_file():
        return None
    if str(CHECKOUT) not in sys.path:
        sys.path.insert(0, str(CHECKOUT))
    return importlib.import_module("bench.cli")


def configure_parser(parser) -> None:
    cli = _bench_cli()
    if cli is not None:
        cli.configure_parser(parser)


def run(args) -> int:
    cli = _bench_cli()
    if cli is None:
        print(f"sockd bench: no benchmarks here: they live in a source checkout of sockd "
              f"(bench/ beside daemon/), not in an installed package ({CHECKOUT})", file=sys.stderr)
        return 2
    return cli.run(args)
