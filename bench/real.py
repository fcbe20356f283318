"""Real-photo benchmark: every labelled photograph through the daemon's own path, scored.

Data: real (the photographs in ``../shared/real-socks/dev`` and ``extra``, see
:mod:`daemon.training.real_data`), labelled by looking (``daemon/training/real_labels.json``); inputs: the daemon's
own segmentation. A real ``sockd daemon`` subprocess on loopback runs its DEFAULT configuration
(only the endpoint, id, ``--rerun off`` and a temporary inventory are set); each photograph goes
to it as a ROS 2 ``sensor_msgs/CompressedImage`` holding the photo's JPEG bytes as they are (no
CameraInfo: the daemon has to find the scale itself), one photograph in flight at a time, and
everything scored is read back from Zenoh: the perception and grasp messages, the ``pair``
request's reply and the inventory.

Scores, per photograph and totalled per half of the split (tune / check):

- regions vs labels: a region matches the labelled sock whose point lies inside its contour; a
  region holding two or more points is a merge; a photograph is ``exact`` (one region per sock),
  ``over`` (more regions than socks), ``under`` (fewer) or ``wrong`` (as many, not one each);
- pairs in one view (``pair`` request, scope view): right pairs out of the true pairs in the view,
  and wrong pairs;
- one at a time: the single-sock photographs of the colorful and socksort sets, one after another
  at the same camera (a robot putting each sock at the same spot and taking it away), then the
  ``pair`` request with scope inventory, scored against the mate groups (two photographs of one
  design are one pair: right), with the inventory's merges of one sighting into an earlier one;
- inside out (every sock here is right side out: ``inside_out: true`` is a confident wrong
  answer, null is unsure), bunched vs flat against the label, toe end (the fitted toe nearer the
  labelled toe than the labelled opening; the opening likewise) on flat socks with both ends
  labelled, the scale the
  daemon used, and latency from publish to the perception message.

Writes ``bench/out/real.json`` and an overlay ``bench/out/real_<stem>.png`` per photograph
(reduced; masks, labelled points, landmarks and pair links drawn from the wire messages only).
"""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from daemon.training import real_data

log = logging.getLogger("sockd.bench.real")

#: photographs are sent at most this long-side in quick mode (re-encoded; numbers not comparable)
QUICK_LONG_SIDE_PX = 1024
QUICK_JPEG_QUALITY = 90
#: the overlay PNGs' long side and size limit
OVERLAY_LONG_SIDE_PX = 900
OVERLAY_MAX_BYTES = 300_000
#: one photograph's wait for its perception message (a 12 MP pile on 2 busy cores is slow today)
PHOTO_TIMEOUT_S = 600.0
#: and for the inventory thread to record its sighting (signatures of every region)
SIGHTING_TIMEOUT_S = 300.0
#: the single-sock sets shown one at a time (each its own sequence: one camera, one image size)
#: the daemon's other ``perception.background`` settings run over the photographs too (views)
OTHER_BACKGROUNDS = ("sheet",)
ONE_AT_A_TIME_SETS = {"colorful": "dev/socks-colorful-", "socksort": "extra/socksort/"}
FLAT_MODES = ("sideways", "heel_up", "heel_down")


# --------------------------------------------------------------------------------------------
# Scoring (pure)


def point_in_contour(contour_px: np.ndarray, point: Sequence[float]) -> bool:
    """Whether ``point`` (x, y) lies inside or on the closed polygon ``contour_px`` (N, 2)."""
    import cv2

    c = np.asarray(contour_px, dtype=np.float32).reshape(-1, 1, 2)
    if len(c) < 3:
        return False
    return cv2.pointPolygonTest(c, (float(point[0]), float(point[1])), False) >= 0


def match_regions(contours: Sequence[np.ndarray], points: np.ndarray) -> dict:
    """Regions vs labelled sock points.

    Parameters
    ----------
    contours : sequence of (N_i, 2) float arrays, the regions' outer contours (x, y) in pixels
    points : (K, 2) float array, one labelled point per sock, same pixel frame

    Returns
    -------
    dict with ``points_of_region`` (list of lists of point indices, per region),
    ``regions_of_point`` (list of lists of region indices, per point), ``sock_of_region``
    (the single point index a region holds, or None for none or several), counts ``exact``
    (socks whose point lies in a region that holds no other point), ``merged`` (socks whose
    region holds other points too), ``missed`` (points in no region), ``extra`` (regions holding
    no point: fragments or false finds), ``merges`` (regions holding 2+ points), and
    ``verdict``: "exact" (as many regions as socks, one each), "over", "under" or "wrong".
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    points_of_region = [[k for k, p in enumerate(points) if point_in_contour(c, p)] for c in contours]
    regions_of_point = [[r for r, ks in enumerate(points_of_region) if k in ks] for k in range(len(points))]
    exact = sum(1 for rs in regions_of_point if rs and all(len(points_of_region[r]) == 1 for r in rs))
    missed = sum(1 for rs in regions_of_point if not rs)
    n_regions, n_socks = len(contours), len(points)
    if n_regions > n_socks:
        verdict = "over"
    elif n_regions < n_socks:
        verdict = "under"
    else:
        verdict = "exact" if exact == n_socks else "wrong"
    return {"points_of_region": points_of_region, "regions_of_point": regions_of_point,
            "sock_of_region": [ks[0] if len(ks) == 1 else None for ks in points_of_region],
            "exact": exact, "merged": n_socks - exact - missed, "missed": missed,
            "extra": sum(1 for ks in points_of_region if not ks),
            "merges": sum(1 for ks in points_of_region if len(ks) >= 2), "verdict": verdict}


def true_pairs(groups: Sequence[str]) -> set[frozenset[int]]:
    """The true pairs among labelled socks: every two socks of one mate group (indices)."""
    return {frozenset((i, j)) for i in range(len(groups)) for j in range(i + 1, len(groups)) if groups[i] == groups[j]}


def score_view_pairs(pairs: Sequence[tuple[str, str]], sock_of: dict[str, int | None],
                     groups: Sequence[str]) -> dict:
    """Pairs proposed in one view vs the labelled mates.

    ``pairs``: (region id, region id) as the daemon proposed them; ``sock_of``: region id -> the
    labelled sock it holds alone (None: no sock or several); ``groups``: mate group per sock.
    A pair is right when both regions hold one labelled sock each, two different socks of one
    mate group. Returns ``true`` (how many true pairs the view holds), ``right`` (true pairs
    proposed), ``wrong`` (every other proposed pair) and ``proposed``.
    """
    truth = true_pairs(groups)
    found = set()
    wrong = 0
    for a, b in pairs:
        i, j = sock_of.get(a), sock_of.get(b)
        key = None if i is None or j is None or i == j else frozenset((i, j))
        if key is not None and key in truth:
            found.add(key)
        else:
            wrong += 1
    return {"true": len(truth), "right": len(found), "wrong": wrong, "proposed": len(pairs)}


def score_inventory_pairs(pairs: Sequence[tuple[int, int]], entry_of: dict[int, tuple[str, str | None]],
                          groups_shown: Sequence[str]) -> dict:
    """Pairs the inventory made from socks shown one at a time vs the mate groups.

    ``entry_of``: inventory id -> (photo, mate group of the labelled sock its sighting matched,
    or None for a region holding no labelled point); ``groups_shown``: the mate group of every
    photograph shown. A group shown in two or more photographs is one true pair; a proposed pair
    is right when its two entries come from different photographs of one group (two photographs
    of the very same sock count: the design is the pair). Returns ``true``, ``right`` (true
    pairs with at least one right pair), ``wrong`` (pairs across groups, with a fragment, or
    within one photograph) and ``proposed``.
    """
    counts: dict[str, int] = {}
    for g in groups_shown:
        counts[g] = counts.get(g, 0) + 1
    truth = {g for g, n in counts.items() if n >= 2}
    right, wrong = set(), 0
    for a, b in pairs:
        (pa, ga), (pb, gb) = entry_of.get(a, (None, None)), entry_of.get(b, (None, None))
        if ga is not None and ga == gb and pa != pb and ga in truth:
            right.add(ga)
        else:
            wrong += 1
    return {"true": len(truth), "right": len(right), "wrong": wrong, "proposed": len(pairs)}


def end_right(fitted: Sequence[float], this_end: Sequence[float], other_end: Sequence[float]) -> bool:
    """Whether a fitted end landmark (toe or opening) lies nearer the labelled point of its own
    end than the other end's (pixels)."""
    f = np.asarray(fitted, dtype=np.float64)
    return bool(np.hypot(*(f - this_end)) < np.hypot(*(f - other_end)))


# --------------------------------------------------------------------------------------------
# One photograph's result scored against its labels (pure: wire messages in, dict out)


def score_photo(label: dict, msg: dict, pair_reply: dict | None) -> tuple[dict, dict]:
    """Score one perception message (and the view ``pair`` reply) against a photo's labels.

    The labels' full-resolution pixels are scaled to the image the daemon saw
    (``msg["image_size"]``). Returns (the photo's scores, :func:`match_regions`'s dict).
    """
    scale = msg["image_size"][0] / label["size_wh"][0]
    socks = label["socks"]
    pts = np.array([s["point_px"] for s in socks], dtype=np.float64) * scale
    regions = msg["socks"]
    m = match_regions([np.asarray(r["contour_px"], dtype=np.float64) for r in regions], pts)
    sock_of = {r["id"]: m["sock_of_region"][i] for i, r in enumerate(regions)}
    matched = [(r, socks[k]) for r, k in zip(regions, m["sock_of_region"]) if k is not None]
    inside = {"right": 0, "unsure": 0, "confident_wrong": 0}
    pose = {"bunched_right": 0, "bunched_total": 0, "flat_right": 0, "flat_total": 0, "no_answer": 0}
    ends = {name: {"scored": 0, "right": 0, "not_fitted": 0} for name in ("toe", "opening")}
    for r, s in matched:
        want_inside = s["side"] == "inside"
        if r["inside_out"] is None:
            inside["unsure"] += 1
        elif r["inside_out"] == want_inside:
            inside["right"] += 1
        else:
            inside["confident_wrong"] += 1
        if r["mode"] is None:
            pose["no_answer"] += 1
        key = "bunched" if s["pose"] == "bunched" else "flat"
        pose[f"{key}_total"] += 1
        called_bunched = r["mode"] == "bunched"
        if r["mode"] is not None and called_bunched == (key == "bunched"):
            pose[f"{key}_right"] += 1
        if s["pose"] == "flat" and not s["truncated"] and s["toe_px"] and s["opening_px"]:
            for name, other in (("toe", "opening"), ("opening", "toe")):
                ends[name]["scored"] += 1
                lm = r["landmarks"].get(name)
                if lm is None:
                    ends[name]["not_fitted"] += 1
                elif end_right(lm["px"], np.multiply(s[f"{name}_px"], scale), np.multiply(s[f"{other}_px"], scale)):
                    ends[name]["right"] += 1
    out = {"n_socks": len(socks), "n_regions": len(regions), "verdict": m["verdict"],
           **{k: m[k] for k in ("exact", "merged", "missed", "extra", "merges")},
           "touching_flagged": sum(bool(r["touching_others"]) for r in regions),
           "merges_flagged": sum(1 for r, ks in zip(regions, m["points_of_region"])
                                 if len(ks) >= 2 and r["touching_others"]),
           "inside_out": inside, "regions_called_inside_out": sum(r["inside_out"] is True for r in regions),
           "pose": pose, "toe_end": ends["toe"], "opening_end": ends["opening"],
           # the classifiers' probabilities on the socks found alone (calibration on real socks)
           "inside_out_p_matched": [r["inside_out_p"] for r, _ in matched],
           "bunched_p_matched": [r["bunched_p"] for r, _ in matched],
           # the scale and whatever the message says about it (an estimate's uncertainty, say)
           **{k: v for k, v in msg.items() if k.startswith("px_per_mm")}, "calibrated": msg["calibrated"],
           "size_mm_matched": [r["size_mm"] for r, _ in matched]}
    if pair_reply is not None:
        pairs = [tuple(p["sock_ids"]) for p in pair_reply["pairs"]]
        out["view_pairs"] = score_view_pairs(pairs, sock_of, [s["mate_group"] for s in socks])
        out["view_pairs"]["unpairable"] = len(pair_reply.get("unpairable", []))
    return out, m


def total(rows: Sequence[dict]) -> dict:
    """Sums of the per-photo scores (counts add; verdicts counted)."""
    t: dict = {"photos": len(rows), "verdicts": {}}
    for r in rows:
        t["verdicts"][r["verdict"]] = t["verdicts"].get(r["verdict"], 0) + 1
        for k in ("n_socks", "n_regions", "exact", "merged", "missed", "extra", "merges",
                  "touching_flagged", "merges_flagged", "regions_called_inside_out"):
            t[k] = t.get(k, 0) + r[k]
        for group in ("inside_out", "pose", "toe_end", "opening_end", "view_pairs"):
            if group in r:
                for k, v in r[group].items():
                    t.setdefault(group, {})[k] = t.get(group, {}).get(k, 0) + v
    several = [r for r in rows if r["n_socks"] > 1]
    singles = [r for r in rows if r["n_socks"] == 1]
    t["several_socks"] = {"photos": len(several), "count_right": sum(r["n_regions"] == r["n_socks"] for r in several),
                          "exact": sum(r["verdict"] == "exact" for r in several)}
    t["single_sock"] = {"photos": len(singles), "one_region": sum(r["n_regions"] == 1 for r in singles),
                        "exact": sum(r["verdict"] == "exact" for r in singles)}
    by_size: dict[str, list[float]] = {}
    for r in rows:
        if r.get("latency_ms") is not None:
            by_size.setdefault("x".join(map(str, r["image_size"])), []).append(r["latency_ms"])
    t["latency_ms_p50_by_image_size"] = {k: {"p50": round(float(np.median(v)), 1), "n": len(v)}
                                         for k, v in sorted(by_size.items())}
    scales = [r["px_per_mm"] for r in rows]
    t["px_per_mm_range"] = None if not scales else [min(scales), max(scales)]
    return t


# --------------------------------------------------------------------------------------------
# Running the daemon


def photo_jpeg(path: Path, *, quick: bool) -> bytes:
    """The bytes sent for a photograph: the file as it is, or (quick) re-encoded at most
    ``QUICK_LONG_SIDE_PX`` on the long side (EXIF orientation applied first)."""
    data = path.read_bytes()
    if not quick:
        return data
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    h, w = bgr.shape[:2]
    s = QUICK_LONG_SIDE_PX / max(h, w)
    if s < 1.0:
        bgr = cv2.resize(bgr, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
    ok, enc = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, QUICK_JPEG_QUALITY])
    if not ok:
        raise ValueError(f"could not re-encode {path}")
    return enc.tobytes()


class RealDaemon:
    """A default-config ``sockd daemon`` (bench.daemon_bench.DaemonUnderTest, no CameraInfo, a
    temporary inventory) plus the grasp messages and the requests this bench needs."""

    def __init__(self, inventory_path: Path, *, background: str | None = None):
        from bench.daemon_bench import DaemonUnderTest
        from daemon.node.config import parse_config
        from schemas import net

        extra = () if background is None else ("--set", f'perception.background="{background}"')
        self.dut = DaemonUnderTest(inventory_path=inventory_path, camera_info=False, extra=extra)
        self.grasps: dict[int, dict] = {}
        self._lock = threading.Lock()

        def on_grasp(sample):
            g = json.loads(sample.payload.to_bytes())
            with self._lock:
                self.grasps[g["stamp_ns"]] = g

        self.grasp_sub = self.dut.session.declare_subscriber(net.grasp_key("top"), on_grasp)
        self._add_interval_s = parse_config({}).inventory.add_interval_s
        self._t_last = -np.inf

    def ask(self, key: str, body: dict | None = None, *, timeout_s: float = 60.0) -> tuple[bool, dict]:
        payload = json.dumps(body or {}).encode()
        for reply in self.dut.session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                return True, json.loads(reply.ok.payload.to_bytes())
            return False, json.loads(reply.err.payload.to_bytes())
        raise RuntimeError(f"no reply on {key} within {timeout_s} s")

    def status(self) -> dict:
        return self.dut.status()

    def show(self, jpeg: bytes) -> tuple[dict, float, dict | None]:
        """Publish one photograph and wait until the daemon is idle again (its inventory thread
        done with the frame); returns (perception message, publish -> message ms, grasp).

        Frames are spaced by the daemon's ``inventory.add_interval_s``, so that every
        photograph is one sighting."""
        from schemas import rosmsg

        time.sleep(max(0.0, self._t_last + self._add_interval_s + 0.1 - time.monotonic()))
        recorded = self.status()["inventory"]["sightings_recorded"]
        stamp = time.time_ns()
        frame = bytearray(rosmsg.encode_compressed_bytes(jpeg, stamp_ns=stamp, frame_id="top", fmt="jpeg"))
        t_put = self.dut.publish(frame, stamp, compressed=True)
        got = self.dut.wait_for(stamp, PHOTO_TIMEOUT_S)
        if got is None:
            raise RuntimeError(f"no perception message within {PHOTO_TIMEOUT_S} s "
                               f"(daemon status: {self.status()['frames']})")
        msg, t_recv = got
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self._lock:
                if stamp in self.grasps:
                    break
            time.sleep(0.02)
        with self._lock:
            grasp = self.grasps.get(stamp)
        self._t_last = time.monotonic()
        deadline = time.monotonic() + SIGHTING_TIMEOUT_S
        while self.status()["inventory"]["sightings_recorded"] <= recorded:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the inventory recorded no sighting within {SIGHTING_TIMEOUT_S} s")
            time.sleep(0.1)
        return msg, (t_recv - t_put) / 1e6, grasp

    def close(self) -> dict:
        self.grasp_sub.undeclare()
        return self.dut.close()


def _code_commit() -> str | None:
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=real_data.REPO, capture_output=True, text=True)
    if r.returncode != 0:
        return None
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=real_data.REPO,
                           capture_output=True, text=True).stdout.strip()
    return r.stdout.strip() + ("+dirty" if dirty else "")


def run_views(daemon: RealDaemon, root: Path, labels: dict, names: Sequence[str], *, quick: bool,
              out_dir: Path, overlay_prefix: str = "real_") -> dict[str, dict]:
    """Every photograph once: perception + grasp messages and the view pair reply, scored."""
    from schemas import net, wire

    rows = {}
    for name in names:
        label = labels[name]
        jpeg = photo_jpeg(root / name, quick=quick)
        msg, latency_ms, grasp = daemon.show(jpeg)
        wire.validate("perception", msg)
        if grasp is not None:
            wire.validate("grasp", grasp)
        ok, reply = daemon.ask(net.REQUEST_PAIR_KEY, {"camera": "top", "scope": "view"})
        if ok:
            wire.validate("reply_pair", reply)
        row, m = score_photo(label, msg, reply if ok else None)
        if not ok:
            row["view_pairs_error"] = reply
        row.update(split=label["split"], scene=label["scene"], background=label["background"],
                   image_size=msg["image_size"], jpeg_bytes=len(jpeg), latency_ms=round(latency_ms, 1),
                   timings_ms=msg["timings_ms"], grasp_targets=None if grasp is None else len(grasp["targets"]))
        if label.get("same_image_as"):
            row["same_image_as"] = label["same_image_as"]
        rows[name] = row
        draw_overlay(out_dir / f"{overlay_prefix}{Path(name).stem}.png", jpeg, label, msg, m,
                     reply.get("pairs", []) if ok else [], row)
        log.info("%s: %d socks, %d regions (%s), %.0f ms", name, row["n_socks"], row["n_regions"],
                 row["verdict"], latency_ms)
    return rows


def run_one_at_a_time(daemon: RealDaemon, root: Path, labels: dict, names: Sequence[str], *,
                      quick: bool) -> dict:
    """Show single-sock photographs one after another, then pair the inventory; scored."""
    from schemas import net, wire

    ok, cleared = daemon.ask(net.INVENTORY_CLEAR_KEY)
    if not ok:
        raise RuntimeError(f"inventory/clear refused: {cleared}")
    entry_of: dict[int, tuple[str, str | None]] = {}
    merges = []  # sightings the inventory took for an entry made from another photograph
    shown = []
    for name in names:
        label = labels[name]
        msg, _, _ = daemon.show(photo_jpeg(root / name, quick=quick))
        shown.append(label["socks"][0]["mate_group"])
        scale = msg["image_size"][0] / label["size_wh"][0]
        pts = np.array([s["point_px"] for s in label["socks"]], dtype=np.float64) * scale
        m = match_regions([np.asarray(r["contour_px"], dtype=np.float64) for r in msg["socks"]], pts)
        group_at = {tuple(r["centroid_px"]): (None if k is None else label["socks"][k]["mate_group"])
                    for r, k in zip(msg["socks"], m["sock_of_region"])}
        ok, inv = daemon.ask(net.INVENTORY_LIST_KEY)
        if not ok:
            raise RuntimeError(f"inventory/list refused: {inv}")
        wire.validate("reply_inventory_list", inv)
        seen_s = msg["received_ns"] / 1e9
        for e in inv["socks"]:
            if abs(e["last_seen_s"] - seen_s) > 1e-3:
                continue  # not sighted in this photograph
            group = group_at.get(tuple(e["px"])) if e["px"] is not None else None
            if e["id"] in entry_of:
                first_photo, first_group = entry_of[e["id"]]
                merges.append({"entry": e["id"], "first_photo": first_photo, "photo": name,
                               "right": first_group is not None and first_group == group})
            else:
                entry_of[e["id"]] = (name, group)
    ok, reply = daemon.ask(net.REQUEST_PAIR_KEY, {"scope": "inventory"})
    if not ok:
        return {"photos": list(names), "error": reply}
    wire.validate("reply_pair", reply)
    pairs = [tuple(p) for p in reply["all_pairs"]]
    score = score_inventory_pairs(pairs, entry_of, shown)
    return {"photos": list(names), "entries": len(entry_of),
            "entries_holding_a_labelled_sock": sum(g is not None for _, g in entry_of.values()),
            **score, "resighting_merges": len(merges),
            "resighting_merges_wrong": sum(not x["right"] for x in merges),
            "pairs": [{"a": a, "b": b, "photo_a": entry_of.get(a, (None,))[0], "photo_b": entry_of.get(b, (None,))[0],
                       "group_a": entry_of.get(a, (None, None))[1], "group_b": entry_of.get(b, (None, None))[1]}
                      for a, b in pairs],
            "merges": merges, "strays": len(reply["strays"])}


def one_at_a_time_order(names: Sequence[str], labels: dict) -> list[str]:
    """Photographs of one set in round-robin order over mate groups (no two of one design in a
    row, so the inventory sees a different sock at the same spot each time where it can)."""
    by_group: dict[str, list[str]] = {}
    for n in sorted(names):
        by_group.setdefault(labels[n]["socks"][0]["mate_group"], []).append(n)
    order, queues = [], [list(v) for _, v in sorted(by_group.items())]
    while any(queues):
        for q in queues:
            if q:
                order.append(q.pop(0))
    return order


# --------------------------------------------------------------------------------------------
# Overlays


def draw_overlay(path: Path, jpeg: bytes, label: dict, msg: dict, m: dict, pairs: list[dict], row: dict) -> None:
    """A reduced PNG (< OVERLAY_MAX_BYTES): regions filled in colours (red: a merge, grey: no
    labelled point), labelled points (green: matched alone, red: not), fitted landmarks
    (T toe, O opening, H heel), pair links (green right, red wrong) and the counts."""
    import cv2
    from PIL import Image

    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    h, w = bgr.shape[:2]
    s = min(1.0, OVERLAY_LONG_SIDE_PX / max(h, w))
    # small images are drawn larger, so the marks stay readable
    s = max(s, 512 / max(h, w))
    img = cv2.resize(bgr, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_CUBIC)
    fill = img.copy()
    rng = np.random.default_rng(0)
    centre = {}
    for i, r in enumerate(msg["socks"]):
        c = (np.asarray(r["contour_px"], dtype=np.float64) * s).round().astype(np.int32)
        ks = m["points_of_region"][i]
        if len(ks) >= 2:
            colour = (0, 0, 255)
        elif not ks:
            colour = (128, 128, 128)
        else:
            colour = tuple(int(v) for v in rng.integers(60, 255, 3))
        cv2.fillPoly(fill, [c], colour)
        cv2.polylines(img, [c], True, colour, 3)
        centre[r["id"]] = (np.asarray(r["centroid_px"]) * s).round().astype(int)
    img = cv2.addWeighted(fill, 0.45, img, 0.55, 0)
    marks = (("toe", "T", (0, 0, 255)), ("opening", "O", (255, 0, 0)), ("heel", "H", (0, 200, 255)))
    for r in msg["socks"]:
        for name, letter, col in marks:
            lm = r["landmarks"].get(name)
            if lm is not None:
                p = tuple((np.asarray(lm["px"]) * s).round().astype(int))
                cv2.circle(img, p, 6, col, -1)
                cv2.putText(img, letter, (p[0] + 7, p[1] + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.5, col, 2)
    scale = msg["image_size"][0] / label["size_wh"][0]
    for k, sock in enumerate(label["socks"]):
        p = tuple((np.asarray(sock["point_px"]) * scale * s).round().astype(int))
        alone = m["regions_of_point"][k] and all(len(m["points_of_region"][r]) == 1 for r in m["regions_of_point"][k])
        cv2.drawMarker(img, p, (0, 255, 0) if alone else (0, 0, 255), cv2.MARKER_TILTED_CROSS, 14, 3)
    sock_of = {r["id"]: m["sock_of_region"][i] for i, r in enumerate(msg["socks"])}
    groups = [x["mate_group"] for x in label["socks"]]
    for p in pairs:
        a, b = p["sock_ids"]
        i, j = sock_of.get(a), sock_of.get(b)
        right = i is not None and j is not None and i != j and groups[i] == groups[j]
        cv2.line(img, tuple(centre[a]), tuple(centre[b]), (0, 200, 0) if right else (0, 0, 255), 3)
    lines = (f"{row['n_regions']} regions / {row['n_socks']} socks ({row['verdict']})",
             f"{msg['px_per_mm']:.2f} px/mm {'calibrated' if msg['calibrated'] else 'not calibrated'}")
    for k, text in enumerate(lines):
        cv2.putText(img, text, (8, 20 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 4)
        cv2.putText(img, text, (8, 20 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    pil = Image.fromarray(img[..., ::-1])
    for colours in (128, 64, 32):
        buf = io.BytesIO()
        pil.quantize(colors=colours, method=Image.Quantize.FASTOCTREE).save(buf, format="PNG", optimize=True)
        if buf.tell() <= OVERLAY_MAX_BYTES:
            break
        pil = pil.resize((pil.width * 3 // 4, pil.height * 3 // 4))
    path.write_bytes(buf.getvalue())


# --------------------------------------------------------------------------------------------


def main(out_dir: Path, *, quick: bool, only: Sequence[str] | None = None) -> dict:
    """Run the benchmark; writes ``out_dir/real.json`` and the overlays, returns the dict.

    ``only``: these photographs (relative paths) instead of all, for tests; the one-at-a-time
    part then uses only the single-sock photographs among them. Without the photo folder the
    benchmark is skipped (logged; nothing written).
    """
    root = real_data.real_socks_dir()
    if root is None:
        reason = f"no real photographs (looked in {real_data.where_looked()})"
        log.warning("real benchmark skipped: %s", reason)
        return {"skipped": reason}
    labels = real_data.load_labels()
    names = sorted(labels) if only is None else list(only)
    unknown = [n for n in names if n not in labels]
    if unknown:
        raise ValueError(f"not labelled: {unknown}")
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    load_start = [round(v, 2) for v in os.getloadavg()]
    with tempfile.TemporaryDirectory(prefix="sockd-real-") as tmp:
        daemon = RealDaemon(Path(tmp) / "inventory.sqlite")
        try:
            degraded = daemon.status()["degraded"]
            rows = run_views(daemon, root, labels, names, quick=quick, out_dir=out_dir)
            one_at_a_time = {}
            for split in real_data.SPLITS:
                for set_name, prefix in ONE_AT_A_TIME_SETS.items():
                    singles = [n for n in names if n.startswith(prefix) and labels[n]["split"] == split
                               and labels[n]["n_socks"] == 1]
                    if len(singles) >= 2:
                        one_at_a_time[f"{split}/{set_name}"] = run_one_at_a_time(
                            daemon, root, labels, one_at_a_time_order(singles, labels), quick=quick)
            shutdown = daemon.close()
        except BaseException:
            daemon.close()
            raise
    # the config a robot integrator would choose for a plain sheet or floor with socks lying
    # close: every photograph once more, views only (overlays of the piles)
    presets = {}
    for background in OTHER_BACKGROUNDS:
        with tempfile.TemporaryDirectory(prefix="sockd-real-") as tmp:
            daemon = RealDaemon(Path(tmp) / "inventory.sqlite", background=background)
            try:
                piles = [n for n in names if labels[n]["n_socks"] > 1]
                other = run_views(daemon, root, labels, names, quick=quick, out_dir=Path(tmp),
                                  overlay_prefix=f"real_{background}_")
                for n in piles:
                    shutil.copy(Path(tmp) / f"real_{background}_{Path(n).stem}.png", out_dir)
            finally:
                daemon.close()
        presets[background] = {
            "config": f'perception.background = "{background}" (otherwise as above; no CameraInfo)',
            "totals": {split: total([r for r in other.values() if r["split"] == split])
                       for split in real_data.SPLITS},
            "per_photo": {n: {k: r[k] for k in ("split", "n_socks", "n_regions", "verdict", "exact",
                                                "merges", "extra", "latency_ms")}
                          for n, r in other.items()}}
    totals = {split: total([r for r in rows.values() if r["split"] == split]) for split in real_data.SPLITS}
    for split in real_data.SPLITS:
        parts = [v for k, v in one_at_a_time.items() if k.startswith(split + "/") and "error" not in v]
        totals[split]["one_at_a_time"] = {k: sum(p[k] for p in parts) for k in
                                          ("true", "right", "wrong", "resighting_merges", "resighting_merges_wrong")}
    result = {
        "benchmark": "real",
        "data": "real",
        "inputs": "daemon segmentation",
        "photos": f"{len(names)} labelled photographs under ../shared/real-socks (dev, extra)",
        "labels": "daemon/training/real_labels.json (written by looking at the photographs)",
        "split": {"name": real_data.SPLIT_NAME, "tune": real_data.photos_of({n: labels[n] for n in names}, "tune"),
                  "check": real_data.photos_of({n: labels[n] for n in names}, "check"),
                  "note": "constants may be chosen on tune only; check is reported beside it"},
        "daemon": {"config": "default (config.toml); set: endpoint, id, --rerun off, a temporary inventory",
                   "input": ("sensor_msgs/CompressedImage with the photo's JPEG bytes as they are" if not quick else
                             f"quick: JPEG re-encoded at most {QUICK_LONG_SIDE_PX} px long side (not comparable)"),
                   "camera_info": "none (the daemon estimates the scale)", "degraded": degraded,
                   "shutdown": shutdown},
        "quick": quick,
        "code_commit": _code_commit(),
        "totals": totals,
        "one_at_a_time": one_at_a_time,
        "per_photo": rows,
        "other_backgrounds": presets,
        "machine": {"cpus": os.cpu_count(), "loadavg_at_start": load_start,
                    "loadavg_at_end": [round(v, 2) for v in os.getloadavg()]},
        "wall_s": round(time.monotonic() - t0, 1),
    }
    (out_dir / "real.json").write_text(json.dumps(result, indent=2))
    return result
