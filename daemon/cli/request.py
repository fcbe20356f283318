"""``sockd request``: ask a running daemon over Zenoh and print its JSON reply.

Exit status: 0 for a reply, 1 for an error reply (``{"code", "message"}`` printed on stdout), 3
when no daemon answered within the timeout, 2 for bad arguments.
"""

from __future__ import annotations

import json
import sys

from daemon.cli.zenoh_args import add_zenoh_arguments, load_daemon_config, zenoh_config_from_args

HELP = "send a request to a running daemon (pair, flip, flatten, status, inventory) and print the reply"

#: request name -> key
REQUESTS = {
    "pair": "sockd/request/pair",
    "flip": "sockd/request/flip",
    "flatten": "sockd/request/flatten",
    "status": "sockd/request/status",
    "inventory-list": "sockd/inventory/list",
    "inventory-clear": "sockd/inventory/clear",
}

EXIT_ERROR_REPLY = 1
EXIT_NO_DAEMON = 3


def configure_parser(parser) -> None:
    parser.add_argument("request", choices=sorted(REQUESTS), help="what to ask")
    parser.add_argument("--camera", help="camera name (default: the daemon's first camera)")
    parser.add_argument("--scope", choices=("view", "inventory"), help="pair: the latest view or the inventory")
    parser.add_argument("--method", choices=("optimal", "greedy"), help="pair: matching method")
    parser.add_argument("--sock", dest="sock_id", help="flip/flatten: the sock id (default: first suitable)")
    parser.add_argument("--json", dest="raw_json", metavar="JSON",
                        help="send this JSON payload as is (overrides the options above)")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the reply")
    add_zenoh_arguments(parser)


def build_payload(args) -> bytes:
    if args.raw_json is not None:
        return args.raw_json.encode()
    body = {}
    if args.request in ("pair", "flip", "flatten") and args.camera:
        body["camera"] = args.camera
    if args.request == "pair":
        if args.scope:
            body["scope"] = args.scope
        if args.method:
            body["method"] = args.method
    if args.request in ("flip", "flatten") and args.sock_id:
        body["sock_id"] = args.sock_id
    return json.dumps(body).encode()


def request(session, key: str, payload: bytes, *, timeout_s: float) -> tuple[bool, bytes] | None:
    """One request; ``(ok, payload)`` of the first reply, or None when nobody answered."""
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        if reply.ok is not None:
            return True, reply.ok.payload.to_bytes()
        return False, reply.err.payload.to_bytes()
    return None


def run(args) -> int:
    import zenoh

    from daemon.node.config import ConfigError

    key = REQUESTS[args.request]
    try:
        network = load_daemon_config(args).network
    except ConfigError as exc:
        print(f"sockd request: bad daemon configuration: {exc}", file=sys.stderr)
        return 2
    with zenoh.open(zenoh_config_from_args(args, network=network)) as session:
        answer = request(session, key, build_payload(args), timeout_s=args.timeout)
    if answer is None:
        print(f"sockd request: no daemon answered on {key} within {args.timeout:g} s", file=sys.stderr)
        return EXIT_NO_DAEMON
    ok, payload = answer
    try:
        print(json.dumps(json.loads(payload), indent=2))
    except (UnicodeDecodeError, json.JSONDecodeError):
        print(payload.decode(errors="replace"))
    if not ok:
        return EXIT_ERROR_REPLY
    return 0
