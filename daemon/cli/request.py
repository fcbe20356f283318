"""``sockd request``: ask a running daemon over Zenoh and print its JSON reply.

Exit status: 0 for a reply, 1 for an error reply (``{"code", "message"}`` printed on stdout), 3
when no daemon answered within the timeout, 2 for bad arguments.
"""

from __future__ import annotations

import json
import sys

import time

from daemon.cli.zenoh_args import (add_zenoh_arguments, connect_endpoints, load_daemon_config, positive_seconds,
                              zenoh_config_from_args)

HELP = "send a request to a running daemon (pair, flip, flatten, status, inventory) and print the reply"

#: request name -> key
REQUESTS = {
    "pair": "sockd/request/pair",
    "flip": "sockd/request/flip",
    "flatten": "sockd/request/flatten",
    "status": "sockd/request/status",
    "inventory-list": "sockd/inventory/list",
    "inventory-clear": "sockd/inventory/clear",
    "inventory-gone": "sockd/inventory/gone",
}

EXIT_ERROR_REPLY = 1
EXIT_NO_DAEMON = 3


def configure_parser(parser) -> None:
    parser.add_argument("request", choices=sorted(REQUESTS), help="what to ask")
    parser.add_argument("--camera", help="camera name (default: the daemon's first camera)")
    parser.add_argument("--scope", choices=("view", "inventory"), help="pair: the latest view or the inventory")
    parser.add_argument("--method", choices=("optimal", "greedy"), help="pair: matching method")
    parser.add_argument("--sock", dest="sock_ids", action="append", metavar="ID",
                        help="flip/flatten: the sock id (default: first suitable); inventory-gone: "
                             "a sock that left the table, repeatable")
    parser.add_argument("--reason", help="inventory-gone: why they left (default: binned)")
    parser.add_argument("--json", dest="raw_json", metavar="JSON",
                        help="send this JSON payload as is (overrides the options above)")
    parser.add_argument("--timeout", type=positive_seconds, default=5.0,
                        help="seconds to wait for the daemon's reply, > 0 (default: %(default)s)")
    add_zenoh_arguments(parser)


def build_payload(args) -> bytes:
    if args.raw_json is not None:
        return args.raw_json.encode()
    body = {}
    if args.request in ("pair", "flip", "flatten", "inventory-gone") and args.camera:
        body["camera"] = args.camera
    if args.request == "pair":
        if args.scope:
            body["scope"] = args.scope
        if args.method:
            body["method"] = args.method
    if args.request in ("flip", "flatten") and args.sock_ids:
        if len(args.sock_ids) > 1:
            raise ValueError(f"{args.request} takes one --sock, got {len(args.sock_ids)}")
        body["sock_id"] = args.sock_ids[0]
    if args.request == "inventory-gone":
        if not args.sock_ids:
            raise ValueError("inventory-gone needs at least one --sock ID")
        body["sock_ids"] = list(args.sock_ids)
        if args.reason:
            body["reason"] = args.reason
    return json.dumps(body).encode()


#: error payload of Zenoh's own reply when the queryable did not answer in time
_ZENOH_TIMEOUT = b"Timeout"
#: pause between asks while no daemon is reachable yet
_RETRY_S = 0.1


def request(session, key: str, payload: bytes, *, timeout_s: float) -> tuple[bool, bytes] | None:
    """One request; ``(ok, payload)`` of the first reply, or None when no daemon answered within
    ``timeout_s``.

    With no queryable reachable Zenoh answers nothing at once (a fresh session may not have
    connected yet), so the question is asked again until ``timeout_s`` has passed; a daemon that
    does not answer in time (Zenoh's own "Timeout" error) counts as none.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        for reply in session.get(key, payload=payload, timeout=remaining):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            err = reply.err.payload.to_bytes()
            if err == _ZENOH_TIMEOUT:
                return None
            return False, err
        time.sleep(min(_RETRY_S, max(0.0, deadline - time.monotonic())))


def run(args) -> int:
    import zenoh

    from daemon.node.config import ConfigError

    key = REQUESTS[args.request]
    try:
        network = load_daemon_config(args).network
    except ConfigError as exc:
        print(f"sockd request: bad daemon configuration: {exc}", file=sys.stderr)
        return 2
    try:
        payload = build_payload(args)
    except ValueError as exc:
        print(f"sockd request: error: {exc}", file=sys.stderr)
        return 2
    try:
        with zenoh.open(zenoh_config_from_args(args, network=network)) as session:
            answer = request(session, key, payload, timeout_s=args.timeout)
    except zenoh.ZError as exc:  # e.g. client mode with no router up
        print(f"sockd request: cannot reach the daemon's network ({exc})", file=sys.stderr)
        return EXIT_NO_DAEMON
    if answer is None:
        print(f"sockd request: no daemon answered on {key} within {args.timeout:g} s (asked through "
              f"{', '.join(connect_endpoints(args, network=network))}; is `sockd daemon` running there?)",
              file=sys.stderr)
        return EXIT_NO_DAEMON
    ok, payload = answer
    try:
        print(json.dumps(json.loads(payload), indent=2))
    except (UnicodeDecodeError, json.JSONDecodeError):
        print(payload.decode(errors="replace"))
    if not ok:
        return EXIT_ERROR_REPLY
    return 0
