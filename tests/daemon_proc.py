"""Run ``sockd daemon`` with the fake stages in a subprocess (for the two-process tests).

Usage: python tests/daemon_proc.py [sockd daemon options...]
The real-stage daemon is ``python -m daemon.cli daemon ...``; this runner differs only in the
perceiver, so the Zenoh wiring, requests and shutdown under test are the product's own.
"""

import argparse
import logging
import sys
from pathlib import Path

# this checkout's packages, not an installed one; and not the script's own folder, whose
# tests/<package> folders would shadow the packages of the same name
sys.path[0] = str(Path(__file__).resolve().parents[1])

from tests.daemon_fakes import fake_perceiver  # noqa: E402

from daemon.cli import daemon as service_cli  # noqa: E402
from daemon.node.config import load_config  # noqa: E402

if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    parser = argparse.ArgumentParser()
    service_cli.configure_parser(parser)
    args = parser.parse_args()
    config = load_config(args.config, service_cli.overrides_from_args(args))
    sys.exit(service_cli.serve(config, perceiver=fake_perceiver()))
