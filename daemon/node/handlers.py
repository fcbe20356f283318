"""The daemon's request handlers and their dispatch table.

Each handler is ``handler(daemon, body) -> reply dict``: it reads the daemon's latest perception,
inventory and perceiver, and raises :class:`~daemon.node.messages.RequestError` for a request it
cannot serve. A new request is one function here and one entry in :data:`HANDLERS` (plus its
key in ``schemas/net.py`` and its JSON Schemas).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from daemon.node.messages import RequestError, num
from schemas import net

log = logging.getLogger("sockd.daemon")


def fields(body: dict, allowed: dict[str, tuple[type, ...]]) -> dict:
    unknown = sorted(set(body) - set(allowed))
    if unknown:
        raise RequestError("E_BAD_REQUEST", f"unknown field {unknown[0]!r}; allowed: {sorted(allowed)}")
    for name, types in allowed.items():
        if name in body and not isinstance(body[name], types) or (
                name in body and isinstance(body[name], bool) and bool not in types):
            raise RequestError("E_BAD_REQUEST", f"field {name!r} must be "
                               f"{' or '.join(t.__name__ for t in types)}, got {type(body[name]).__name__}")
    return body


def request_pair(daemon, body: dict) -> dict:
    body = fields(body, {"camera": (str,), "scope": (str,), "method": (str,)})
    scope = body.get("scope", "view")
    if scope not in ("view", "inventory"):
        raise RequestError("E_BAD_REQUEST", f"scope must be 'view' or 'inventory', got {scope!r}")
    method = body.get("method", "optimal")
    if method not in ("optimal", "greedy"):
        raise RequestError("E_BAD_REQUEST", f"method must be 'optimal' or 'greedy', got {method!r}")
    if "signature" in daemon.perceiver.degraded:
        raise RequestError("E_UNAVAILABLE", f"pairing is unavailable: {daemon.perceiver.degraded['signature']}")
    if scope == "view":
        camera = daemon.camera_name(body)
        message, result = daemon.latest(camera)
        # only flat, rightside-out socks have signatures that pair (paper Sec. V-D)
        socks = {s["id"]: s for s in message["socks"]}
        pairable = [a for a in result.analyses if is_pairable(socks[a.id])]
        daemon.perceiver.ensure_signatures(result, only=lambda a: is_pairable(socks[a.id]))
        ids = [a.id for a in pairable]
        signatures = [a.signature for a in pairable]
        modes = [socks[i]["mode"] for i in ids]
        origin = {"camera": camera, "frame_seq": message["seq"],
                  "unpairable": [a.id for a in result.analyses if not is_pairable(socks[a.id])]}
    else:
        inv = _require_inventory(daemon)
        try:
            new_pairs = inv.match(method=method)
        except FileNotFoundError as exc:
            raise RequestError("E_UNAVAILABLE", f"inventory pairing needs the learned model: {exc}") from None
        waiting = [e["id"] for e in inventory_entries(inv, waiting_only=True)]
        pairs = [{"sock_ids": [p.sock_a, p.sock_b], "a": p.sock_a, "b": p.sock_b, "cost": num(p.cost),
                  "confidence": num(p.confidence)} for p in new_pairs]
        return {"request": "pair", "scope": "inventory", "camera": None, "frame_seq": None,
                "method": method, "pairs": pairs, "strays": waiting,
                "all_pairs": [[p.sock_a, p.sock_b] for p in inv.matches()]}
    pairs, strays = pair_socks(ids, signatures, method=method, modes=modes)
    if daemon.viz is not None:
        daemon.viz.log_pairs(camera=camera, seq=message["seq"], stamp_ns=message["stamp_ns"],
                             socks=message["socks"], pairs=pairs)
    return {"request": "pair", "scope": scope, **origin, "method": method, "pairs": pairs, "strays": strays}


def _plan_request(daemon, body: dict, primitive: str) -> dict:
    import primitives

    body = fields(body, {"camera": (str,), "sock_id": (str,)})
    camera = daemon.camera_name(body)
    message, _ = daemon.latest(camera)
    socks = message["socks"]
    planner = primitives.plan_flip if primitive == "flip" else primitives.plan_flatten
    if "sock_id" in body:
        chosen = [s for s in socks if s["id"] == body["sock_id"]]
        if not chosen:
            raise RequestError("E_NO_SOCK", f"no sock {body['sock_id']!r} in camera {camera!r} frame "
                               f"{message['seq']}; it has {[s['id'] for s in socks]}")
    else:
        chosen = sorted(socks, key=lambda s: suitability(s, primitive))
        if not chosen:
            raise RequestError("E_NO_SOCK", f"camera {camera!r} frame {message['seq']} shows no sock")
    errors = []
    for sock in chosen:
        try:
            plan = planner(sock)
            primitives.validate_plan(plan)
        except primitives.PlanError as exc:
            errors.append((sock["id"], exc))
            continue
        if primitive == "flip":
            daemon.expect_move(camera, sock, plan)
        return {"request": primitive, "camera": camera, "frame_seq": message["seq"],
                "sock_id": sock["id"], "plan": plan.to_json()}
    sock_id, exc = errors[0]
    raise RequestError(getattr(exc, "code", "E_PLAN"),
                       f"no {primitive} plan for {'sock ' + sock_id if 'sock_id' in body else 'any sock'}: "
                       f"{getattr(exc, 'message', str(exc))}")


def request_flip(daemon, body: dict) -> dict:
    return _plan_request(daemon, body, "flip")


def request_flatten(daemon, body: dict) -> dict:
    return _plan_request(daemon, body, "flatten")


def request_status(daemon, body: dict) -> dict:
    fields(body, {})
    return {"request": "status", **daemon.status()}


def _require_inventory(daemon):
    if daemon.inventory is None:
        raise RequestError("E_UNAVAILABLE", "the inventory is switched off (inventory.enabled = false)")
    return daemon.inventory


def request_inventory_list(daemon, body: dict) -> dict:
    fields(body, {})
    inv = _require_inventory(daemon)
    return {"request": "inventory/list", "socks": inventory_entries(inv)}


def request_inventory_clear(daemon, body: dict) -> dict:
    fields(body, {})
    inv = _require_inventory(daemon)
    return {"request": "inventory/clear", "removed": int(inv.clear())}


def request_inventory_gone(daemon, body: dict) -> dict:
    """The robot says these socks left the table: each perception id's inventory entry (the one
    its sighting went to; else the entry at its place in a recent frame) is marked gone."""
    fields(body, {"camera": (str,), "sock_ids": (list,), "reason": (str,)})
    inv = _require_inventory(daemon)
    camera = daemon.camera_name(body)
    ids = body.get("sock_ids")
    if not ids or not all(isinstance(i, str) for i in ids):
        raise RequestError("E_BAD_REQUEST", "sock_ids must be a non-empty list of perception sock ids")
    gone, not_found = [], []
    for sid in ids:
        sock, entry = daemon.recent_sock(camera, sid)
        if entry is None and sock is not None:
            table = None if sock["centroid_table_m"] is None else sock["centroid_table_m"][:2]
            entry = inv.find(camera=camera, table_m=table, px=sock["centroid_px"])
        if entry is not None and entry not in gone and _on_table(inv, entry):
            gone.append(entry)
        else:
            not_found.append(sid)
    if gone:
        inv.mark_gone(gone, reason=body.get("reason") or "binned")
    return {"request": "inventory/gone", "gone": gone, "not_found": not_found}


def _on_table(inv, entry: int) -> bool:
    try:
        inv.get(entry)
    except KeyError:  # already gone
        return False
    return True


#: request key -> handler
HANDLERS: dict[str, Callable[..., dict]] = {
    net.REQUEST_PAIR_KEY: request_pair,
    net.REQUEST_FLIP_KEY: request_flip,
    net.REQUEST_FLATTEN_KEY: request_flatten,
    net.REQUEST_STATUS_KEY: request_status,
    net.INVENTORY_LIST_KEY: request_inventory_list,
    net.INVENTORY_CLEAR_KEY: request_inventory_clear,
    net.INVENTORY_GONE_KEY: request_inventory_gone,
}


# --------------------------------------------------------------------------------------------
# Pure helpers of the handlers (tested directly)


def is_pairable(sock: dict) -> bool:
    """A sock that is not known to be inside out or bunched (its signature can pair)."""
    return sock.get("inside_out") is not True and sock.get("mode") != "bunched"


def suitability(sock: dict, primitive: str) -> tuple:
    """Sort key: lower is a better sock for ``primitive`` (flip: inside-out, flatten: bunched)."""
    opening = (sock.get("landmarks") or {}).get("opening")
    has_target = opening is not None and opening.get("table_m") is not None
    if primitive == "flip":
        wanted = sock.get("inside_out") is True
        p = sock.get("inside_out_p")
    else:
        wanted = sock.get("mode") == "bunched"
        p = sock.get("bunched_p")
    return (not wanted, not has_target, -(p if p is not None else 0.0), sock["id"])


def pair_socks(ids: list[str], signatures: list, *, method: str = "optimal",
               modes: list | None = None) -> tuple[list[dict], list[str]]:
    """Match socks by their signatures; returns wire pairs and stray ids.

    Socks without a signature are strays. Fewer than two signatures: no pairs. ``modes``: each
    sock's perception ``mode`` (socks in different or unknown flat modes are costed with the
    learned cross-mode weights).
    """
    usable = [(i, s, m) for i, s, m in zip(ids, signatures, modes or [None] * len(ids))
              if s is not None]
    strays_no_sig = [i for i, s in zip(ids, signatures) if s is None]
    if len(usable) < 2:
        return [], strays_no_sig + [i for i, _, _ in usable]
    from daemon.perception.pairing.matching import match_socks

    options = learned_pairing(len(usable[0][1]))
    if options.get("cross_mode_weights") is not None:
        options["modes"] = [m for _, _, m in usable]
    matching = match_socks(np.stack([s for _, s, _ in usable]), method=method, **options)
    pairs = []
    for pair in matching.pairs:
        a, b = usable[int(pair.i)][0], usable[int(pair.j)][0]
        # "a"/"b" and "sock_ids" both: the simulator reads either form
        pairs.append({"sock_ids": [a, b], "a": a, "b": b, "cost": num(pair.cost),
                      "confidence": num(pair.confidence)})
    strays = strays_no_sig + [usable[int(i)][0] for i in matching.strays]
    return pairs, strays


def learned_pairing(signature_length: int) -> dict:
    """``match_socks`` options from the shipped pairing model (stray threshold, same- and
    cross-mode weights, calibrated intercept), or ``{}`` (plain chi2, everybody paired) when
    there is no model (logged once)."""
    from daemon.perception.pairing.modelfile import load_pairing_model
    from daemon.perception.pairing.signature import default_layout

    try:
        model = load_pairing_model()
    except (FileNotFoundError, ValueError) as exc:
        if not _warned.get("pairing_model"):
            log.warning("degraded: %s; pairing uses plain chi2 and pairs every sock", exc)
            _warned["pairing_model"] = True
        return {}
    layout = default_layout()
    if layout.length != signature_length:
        return {"stray_cost": float(model["stray_cost"])}
    return {"stray_cost": float(model["stray_cost"]), "cue_weights": model["cue_weights"],
            "layout": layout, "cross_mode_weights": model.get("cross_mode_cue_weights"),
            "confidence_intercept": model.get("confidence_intercept")}


_warned: dict[str, bool] = {}




def inventory_entries(inventory, *, waiting_only: bool = False) -> list[dict]:
    """The inventory's socks as JSON (no signatures)."""
    out = []
    for r in inventory.list_socks(waiting_only=waiting_only):
        out.append({
            "id": int(r.id), "camera": r.camera,
            "table_m": None if r.table_m is None else [float(v) for v in r.table_m],
            "px": None if r.px is None else [float(v) for v in r.px],
            "first_seen_s": float(r.first_seen_s), "last_seen_s": float(r.last_seen_s),
            "n_sightings": int(r.n_sightings), "inside_out": r.inside_out, "bunched": r.bunched,
            "flat": r.flat, "mate_id": None if r.mate_id is None else int(r.mate_id),
            "pair_cost": num(r.pair_cost) if r.pair_cost is not None else None,
            "pair_confidence": num(r.pair_confidence) if r.pair_confidence is not None else None,
        })
    return out
