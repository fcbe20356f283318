"""Options shared by the sockd tools that join the daemon's network (record, replay, ...).

A tool is a Zenoh peer that connects to the daemon's listening endpoint (``tcp/127.0.0.1:7447``
by default); multicast scouting stays off (:func:`schemas.net.zenoh_config`). Given the daemon's
``--config``, a tool connects where that daemon listens (or to its router in client mode), with
its TLS / access-control settings, and uses its camera keys.
"""

from __future__ import annotations

import argparse

from schemas import net


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--config``, ``--connect``, ``--listen`` and ``--zenoh-mode`` to a subcommand's parser."""
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="the daemon's config.toml: its camera keys and network (default: "
                             "the embedded defaults)")
    group = parser.add_argument_group("zenoh")
    group.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to connect to, repeatable (default: where the daemon listens, "
                            f"{', '.join(net.DEFAULT_LISTEN)} unless --config says otherwise)")
    group.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to listen on, repeatable (default: a peer listens on a free "
                            "port of 127.0.0.1, a client nowhere)")
    group.add_argument("--zenoh-mode", choices=("peer", "client"), default=None,
                       help="peer (default) or client of a router given with --connect")


def load_daemon_config(args: argparse.Namespace):
    """The daemon's :class:`daemon.node.config.Config` named by ``--config`` (or the embedded defaults).

    Raises ``daemon.node.config.ConfigError`` (a ValueError) naming the bad key.
    """
    from daemon.node.config import load_config

    return load_config(args.config)


def connect_endpoints(args: argparse.Namespace, *, network=None) -> list[str]:
    """Where a tool connects: ``--connect``, else the daemon's ``network.listen`` endpoints (a
    client, or a peer of a daemon in client mode: ``network.connect``, its router)."""
    mode = args.zenoh_mode or (network.mode if network is not None else "peer")
    if args.connect is not None:
        return list(args.connect)
    if network is None:
        return list(net.DEFAULT_LISTEN)
    if mode == "client" or network.mode == "client":
        return list(network.connect)
    return list(network.listen)


def zenoh_config_from_args(args: argparse.Namespace, *, network=None):
    """The ``zenoh.Config`` for a tool, from its options and the daemon's ``network`` config
    (connecting to :func:`connect_endpoints`)."""
    mode = args.zenoh_mode or (network.mode if network is not None else "peer")
    extra = dict(network.zenoh) if network is not None else {}
    return net.zenoh_config(mode=mode, connect=connect_endpoints(args, network=network),
                            listen=list(args.listen or ()), extra=extra)


def positive_seconds(text: str) -> float:
    """argparse type: a duration in seconds > 0 (a bad value is a usage error, exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {text}")
    return value


class SignalStop:
    """Stop flag for a tool's main loop, set by SIGINT / SIGTERM (a context manager).

    The handler only assigns a flag: a ``threading.Event.set()`` from a signal handler can
    deadlock when the signal lands while the main thread is inside ``Event.wait`` (both take the
    event's lock, which is not re-entrant), so :meth:`wait` polls instead.
    """

    POLL_S = 0.02

    def __init__(self):
        self._set = False
        self._previous: dict = {}

    def set(self, *_signal_args) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``; True as soon as the flag is set."""
        import time

        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._set:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            time.sleep(min(self.POLL_S, remaining))
        return self._set

    def __enter__(self) -> SignalStop:
        import signal

        self._previous = {sig: signal.signal(sig, self.set) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc_info) -> None:
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
