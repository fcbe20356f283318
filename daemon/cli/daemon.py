"""``sockd daemon``: the perception daemon on Zenoh, watched in Rerun.

Runs on the embedded defaults with no config file. SIGINT/SIGTERM stop it within 2 s: threads
joined (bounded), Zenoh closed, the .rrd finished, the inventory closed.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time

HELP = "run the perception daemon (Zenoh in and out, Rerun live view)"

log = logging.getLogger("sockd.daemon")

#: exit status when the daemon cannot come up (a port in use, no Zenoh session); 2 is a bad config
EXIT_UNAVAILABLE = 1


def _key(dotted: str, note: str = "") -> str:
    """Help text of a flag that sets a config key: the key, a note, and the key's default."""
    from daemon.node.config import DEFAULTS

    value = DEFAULTS
    for part in dotted.split("."):
        value = value[part]
    return f"{dotted}{f' ({note})' if note else ''}; default: {value!r}"


def configure_parser(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: embedded defaults; "
                        "config.toml at the repository root documents every key)")
    parser.add_argument("--rerun", choices=("serve", "connect", "save", "off"), help=_key("rerun.mode"))
    parser.add_argument("--rrd", metavar="FILE", help=_key("rerun.rrd_path", "save mode"))
    parser.add_argument("--rerun-url", metavar="URL", help=_key("rerun.connect_url", "connect mode"))
    parser.add_argument("--grpc-port", type=int, help=_key("rerun.grpc_port", "serve mode"))
    parser.add_argument("--web-port", type=int, help=_key("rerun.web_port", "serve mode"))
    parser.add_argument("--mode", choices=("peer", "client"), help=_key("network.mode"))
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=_key("network.listen", "repeatable, replaces the configured list; auto: "
                                  "a peer on tcp/127.0.0.1:7447, a client nowhere"))
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help=_key("network.connect", "repeatable, replaces the configured list"))
    parser.add_argument("--id", dest="daemon_id", help=_key("daemon.id", "liveliness token name"))
    parser.add_argument("--models", metavar="DIR", help=_key("models.dir", '"": the shipped models'))
    parser.add_argument("--inventory", metavar="FILE", help="inventory.path (default: "
                        "runs/<session id>/inventory.sqlite, new for each run)")
    parser.add_argument("--fresh-inventory", action="store_true",
                        help="inventory.fresh = true: forget the socks in the file at start")
    parser.add_argument("--no-inventory", action="store_true", help="inventory.enabled = false")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                        help="override any config key, value in TOML syntax, e.g. "
                             "--set perception.max_socks=5 --set 'cameras.top.pose.xyz_m=[0,0,1.2]'")
    parser.add_argument("--print-config", action="store_true", help="print the effective config and exit")


def overrides_from_args(args) -> dict:
    """Dotted-key overrides from the command line (``--set`` values parsed as TOML)."""
    import tomllib

    from daemon.node.config import ConfigError

    out: dict = {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value  # a bare string
    flags = {"rerun.mode": args.rerun, "rerun.rrd_path": args.rrd, "rerun.connect_url": args.rerun_url,
             "rerun.grpc_port": args.grpc_port, "rerun.web_port": args.web_port,
             "network.mode": args.mode, "network.listen": args.listen, "network.connect": args.connect,
             "daemon.id": args.daemon_id, "models.dir": args.models, "inventory.path": args.inventory}
    out.update({k: v for k, v in flags.items() if v is not None})
    if args.no_inventory:
        out["inventory.enabled"] = False
    if args.fresh_inventory:
        out["inventory.fresh"] = True
    return out


def new_session_id() -> str:
    """This daemon run's id: start time and pid, e.g. ``20260101-091500-4242`` (sorts by time)."""
    import os

    return f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


def inventory_path(config, session_id: str):
    """``inventory.path``, or ``runs/<session id>/inventory.sqlite`` when it is ""."""
    from pathlib import Path

    return Path(config.inventory.path or Path("runs") / session_id / "inventory.sqlite")


def open_inventory(config, *, session_id: str | None = None):
    """The SQLite inventory, or None (with a log line) when switched off or not in this build.
    ``inventory.fresh`` forgets the socks in the file."""
    session_id = session_id or new_session_id()
    if not config.inventory.enabled:
        return None
    try:
        from daemon.node.inventory import Inventory, InventoryError
    except ImportError as exc:
        log.warning("degraded: inventory unavailable (%s); inventory requests will fail", exc)
        return None
    path = inventory_path(config, session_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        inventory = Inventory(path, session_id=session_id)
    except InventoryError as exc:
        log.error("degraded: cannot use the inventory %s (%s); running without it", path, exc)
        return None
    if config.inventory.fresh:
        log.info("inventory %s: forgot %d socks of earlier runs (fresh)", path, inventory.clear())
    log.info("inventory %s, session %s", path, session_id)
    return inventory


def open_session(zconf, *, client: bool, stopping, retry_s: float = 1.0):
    """Open the Zenoh session. A client whose router is not up yet keeps trying (until
    ``stopping()``); a peer opens at once (Zenoh retries its connect endpoints in the background).
    Returns None when it gave up (peer: the error, e.g. the listen port is taken; client: stopped)."""
    import zenoh

    waiting_logged = False
    while True:
        try:
            return zenoh.open(zconf)
        except zenoh.ZError as exc:
            # only a router that is not up yet is worth waiting for (not, e.g., a busy listen port)
            if not client or "Unable to connect" not in str(exc):
                print(f"sockd daemon: cannot open the Zenoh session ({exc})", file=sys.stderr)
                return None
            if not waiting_logged:
                log.warning("no router reachable yet (%s); retrying every %.0f s", exc, retry_s)
                waiting_logged = True
        deadline = time.monotonic() + retry_s
        while time.monotonic() < deadline:
            if stopping():
                return None
            time.sleep(0.05)


def run(args) -> int:
    import dataclasses
    import json

    from daemon.node.config import ConfigError, load_config

    try:
        config = load_config(args.config, overrides_from_args(args))
    except ConfigError as exc:
        print(f"sockd daemon: bad configuration: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        print(json.dumps(dataclasses.asdict(config), indent=2))
        return 0
    return serve(config)


def serve(config, *, perceiver=None, ready: threading.Event | None = None,
          stop: threading.Event | None = None) -> int:
    """Run the daemon until SIGINT/SIGTERM (or ``stop`` is set). Returns the exit status."""
    from daemon.cli.zenoh_args import SignalStop

    stop = stop or threading.Event()
    # the signal handler only sets a flag (SignalStop): an Event.set() from a handler can deadlock
    # against the main thread's own Event.wait (docs/ARCHITECTURE.md); the main thread polls
    signals = SignalStop() if threading.current_thread() is threading.main_thread() else None
    with signals if signals is not None else contextlib.nullcontext():
        return _serve(config, perceiver=perceiver, ready=ready,
                      stopping=lambda: stop.is_set() or (signals is not None and signals.is_set()))


def _serve(config, *, perceiver, ready, stopping) -> int:
    import zenoh  # noqa: F401  (fail early, before models load, if Zenoh is missing)

    from daemon.node.pipeline import Perceiver
    from daemon.node.service import Daemon
    from daemon.node.viz import Viz, VizError
    from daemon.node.zenoh_io import ZenohRunner, ZenohTransport
    from schemas import net

    # the live view first: a port in use is told at once, before the models load
    try:
        viz = Viz(config.rerun, cameras=[c.name for c in config.cameras]).start()
    except VizError as exc:
        print(f"sockd daemon: cannot start the live view: {exc}", file=sys.stderr, flush=True)
        return EXIT_UNAVAILABLE
    if perceiver is None:
        try:
            perceiver = Perceiver.from_config(config.perception, models_dir=config.models.dir or None)
        except ImportError as exc:
            print(f"sockd daemon: the segmentation stage is not in this build ({exc})", file=sys.stderr)
            viz.close(timeout_s=0.5)
            return EXIT_UNAVAILABLE
    for stage, reason in perceiver.degraded.items():
        log.warning("stage %s left out: %s", stage, reason)
    session_id = new_session_id()
    inventory = open_inventory(config, session_id=session_id)
    zconf = net.zenoh_config(mode=config.network.mode, listen=config.network.listen,
                             connect=config.network.connect, extra=dict(config.network.zenoh))
    session = open_session(zconf, client=config.network.mode == "client", stopping=stopping)
    if session is None:
        viz.close(timeout_s=0.5)
        if inventory is not None:
            inventory.close()
        return 0 if stopping() else EXIT_UNAVAILABLE
    runner = transport = None
    try:
        transport = ZenohTransport(session)
        daemon = Daemon(config, perceiver, transport, inventory=inventory, viz=viz)
        runner = ZenohRunner(daemon, session).start()
        print(f"sockd: daemon {config.daemon_id} ready ({config.network.mode}, listening on "
              f"{', '.join(config.network.listen) or 'nothing'}; session {session_id}"
              + ("" if inventory is None else f", inventory {inventory.path}") + ")", flush=True)
        if ready is not None:
            ready.set()
        while not stopping():
            time.sleep(0.05)
        log.info("stop requested: shutting down")
    finally:
        t0 = time.monotonic()
        if runner is not None:
            runner.stop(timeout_s=0.8)
        perceiver.close()
        if transport is not None:
            transport.close()
        session.close()
        viz.close(timeout_s=0.5)
        if inventory is not None:
            inventory.close()
        log.info("stopped in %.2f s", time.monotonic() - t0)
    return 0
