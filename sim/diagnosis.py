"""What the daemon's perception got wrong, judged from the simulator's ground truth (pure).

The closed loop turns every perception error into a failed or wrong grasp, but a failed grasp
alone does not say which output was wrong. :func:`look_record` compares one perception message
with the simulator's :class:`sim.cell.rules.Table` at the moment the frame was rendered: which true
sock each perceived region is (by overlap of the perceived contour with the true outlines),
whether the daemon called it bunched / inside-out / which mode, and how far (mm, on the table)
each perceived landmark lies from the true one. :func:`pair_record` judges a pair reply against
the true mates, and :func:`summarize` folds many looks into counts a classifier or pairing fix
can be judged by. No pybullet, no Zenoh, no I/O.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sim.cell.rules import Table

LANDMARKS = ("opening", "heel", "toe")
#: share of a true sock's area inside a perceived region above which the region covers it
COVER_SHARE = 0.25
#: grid cell (m) on which perceived regions and true outlines are compared
CELL_M = 0.004


def pixel_to_table(points_px, *, k: np.ndarray, height_m: float) -> np.ndarray:
    """Table points ``(N, 2)`` (m, z = 0) of image pixels ``(N, 2)`` seen by the straight-down camera.

    The inverse of :meth:`sim.cell.bullet.BulletScene.table_to_pixel`: image +x is table +x and image
    +y is table -y (docs/ARCHITECTURE.md).
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"k must be a 3x3 camera matrix, got shape {k.shape}")
    if not height_m > 0:
        raise ValueError(f"height_m must be > 0, got {height_m}")
    return np.column_stack([(pts[:, 0] - k[0, 2]) * height_m / k[0, 0],
                            -(pts[:, 1] - k[1, 2]) * height_m / k[1, 1]])


def _raster(polygons_m: list[np.ndarray], origin_m: np.ndarray, shape: tuple[int, int]) -> list[np.ndarray]:
    masks = []
    for poly in polygons_m:
        mask = np.zeros(shape, dtype=np.uint8)
        if poly is not None and len(poly) >= 3:
            cells = np.round((np.asarray(poly) - origin_m) / CELL_M).astype(np.int32)
            cv2.fillPoly(mask, [cells.reshape(-1, 1, 2)], 1)
        masks.append(mask.astype(bool))
    return masks


def _num(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return round(v, 3) if math.isfinite(v) else None


def _table_xy(sock: dict, key: str):
    point = sock.get(key)
    if point is None:
        return None
    xy = np.asarray(point, dtype=np.float64).reshape(-1)[:2]
    return xy if xy.size == 2 and np.all(np.isfinite(xy)) else None


def _landmark_xy(sock: dict, name: str):
    lm = (sock.get("landmarks") or {}).get(name)
    if not isinstance(lm, dict):
        return None
    return _table_xy(lm, "table_m")


def look_record(msg: dict, table: Table, *, k: np.ndarray, height_m: float) -> dict:
    """Compare one perception message with the ground truth it was made from.

    Parameters
    ----------
    msg : the daemon's perception message (``socks`` with ``id``, ``contour_px``, ``mode``,
        ``inside_out``, ``landmarks`` ... as in docs/daemon.md)
    table : the simulator's ground truth, in the state the frame was rendered in
    k : (3, 3) float64, the camera matrix; height_m : the camera's height over the table

    Returns
    -------
    dict
        ``seq``; ``socks``: one entry per perceived sock (``id``, ``true`` index or None, and per
        output the daemon's answer beside the truth: ``bunched``, ``inside_out``, ``mode``,
        landmark errors ``lm_err_mm`` {name: mm or None}, ``opening_near_toe``); ``missed``:
        true socks on the table no region covers; ``split``: true socks seen as several regions;
        ``merged``: perceived ids whose region covers several true socks; ``phantom``: perceived
        ids on no sock; ``ids``: perceived id -> true index.
    """
    truth = table.on_table()
    outlines = [table.outline_m(s) for s in truth]
    perceived = list(msg.get("socks") or [])
    regions = []
    for sock in perceived:
        contour = np.asarray(sock.get("contour_px") or [], dtype=np.float64).reshape(-1, 2)
        regions.append(pixel_to_table(contour, k=k, height_m=height_m) if len(contour) >= 3 else None)
    everything = np.concatenate([*outlines, *[r for r in regions if r is not None],
                                 np.zeros((1, 2))])
    origin = everything.min(axis=0) - 2 * CELL_M
    shape = tuple(int(v) for v in np.ceil((everything.max(axis=0) - origin) / CELL_M)[::-1] + 3)
    true_masks = _raster(outlines, origin, shape)
    region_masks = _raster(regions, origin, shape)
    true_area = np.array([max(1, int(m.sum())) for m in true_masks])

    ids: dict[str, int | None] = {}
    covers: dict[str, list[int]] = {}
    for sock, mask, region in zip(perceived, region_masks, regions):
        if region is not None and mask.any():
            inter = np.array([int(np.count_nonzero(mask & t)) for t in true_masks])
        else:
            # no contour: the sock whose outline holds its centroid (or opening)
            xy = _table_xy(sock, "centroid_table_m")
            xy = _landmark_xy(sock, "opening") if xy is None else xy
            inter = np.zeros(len(truth), dtype=np.int64)
            if xy is not None:
                for j, outline in enumerate(outlines):
                    inside = cv2.pointPolygonTest(outline.astype(np.float32).reshape(-1, 1, 2),
                                                  (float(xy[0]), float(xy[1])), False)
                    inter[j] = int(inside >= 0)
        share = inter / true_area
        covers[sock["id"]] = [int(truth[j].index) for j in np.flatnonzero(share >= COVER_SHARE)]
        ids[sock["id"]] = int(truth[int(np.argmax(inter))].index) if len(inter) and inter.max() > 0 else None

    by_index = {s.index: s for s in truth}
    records = []
    for sock in perceived:
        j = ids[sock["id"]]
        rec = {"id": sock["id"], "true": j}
        said_mode = sock.get("mode")
        rec["said"] = {"mode": said_mode, "bunched_p": _num(sock.get("bunched_p")),
                       "inside_out": sock.get("inside_out"), "inside_out_p": _num(sock.get("inside_out_p"))}
        if j is None:
            records.append(rec)
            continue
        s = by_index[j]
        rec["truth"] = {"mode": s.mode, "inside_out": bool(s.inside_out)}
        rec["bunched"] = _verdict(said_mode == "bunched", not s.flat)
        if s.flat:
            said_io = sock.get("inside_out")
            rec["inside_out"] = "unsure" if said_io is None else _verdict(bool(said_io), s.inside_out)
            if said_mode not in (None, "bunched"):
                rec["mode"] = "right" if said_mode == s.mode else "wrong"
        errors, near_toe = {}, None
        for name in LANDMARKS:
            xy = _landmark_xy(sock, name)
            if xy is None or (not s.flat and name != "opening"):
                errors[name] = None
                continue
            errors[name] = round(1000.0 * float(np.linalg.norm(xy - table.landmark_m(s, name))), 1)
        opening = _landmark_xy(sock, "opening")
        if opening is not None and s.flat:
            to_toe = float(np.linalg.norm(opening - table.landmark_m(s, "toe")))
            near_toe = to_toe < float(np.linalg.norm(opening - table.landmark_m(s, "opening")))
        rec["lm_err_mm"] = errors
        rec["opening_near_toe"] = near_toe
        records.append(rec)

    seen = [j for j in ids.values() if j is not None]
    covered = {j for c in covers.values() for j in c} | set(seen)
    return {
        "seq": msg.get("seq"),
        "socks": records,
        "ids": ids,
        "missed": sorted(int(s.index) for s in truth if s.index not in covered),
        "split": sorted({j for j in seen if seen.count(j) > 1}),
        "merged": sorted(i for i, c in covers.items() if len(c) > 1),
        "phantom": sorted(i for i, j in ids.items() if j is None),
        "n_true": len(truth),
    }


def _verdict(said: bool, true: bool) -> str:
    """``tp`` / ``fp`` / ``fn`` / ``tn`` of one yes/no output."""
    return ("t" if said == true else "f") + ("p" if said else "n")


def pair_record(reply: dict, look: dict, table: Table) -> dict:
    """Judge a pair reply (``pairs`` with ``sock_ids``, ``strays``) against the true mates.

    ``look`` is the :func:`look_record` of the frame the reply is about (its ``ids`` map
    perceived ids to true socks). Returns ``proposed`` / ``right`` / ``wrong`` / ``unknown``
    counts, ``strays_with_mate``: refused socks whose true mate was also offered for pairing
    (pairable and in view: a pair the matcher left out), ``true_strays_paired``, and
    ``pairable_true_pairs``: true pairs whose both socks the daemon could pair (flat and
    rightside-out in truth, one region each); ``judged``: each proposal's true socks, whether
    they are mates, its cost and confidence; ``refused_mates``: true pairs both of whose socks
    the matcher left as strays, with their true modes.
    """
    ids = look.get("ids", {})
    by_index = {s.index: s for s in table.socks}
    right = wrong = unknown = strays_paired = 0
    judged = []
    for pair in reply.get("pairs") or []:
        sock_ids = pair.get("sock_ids") or [pair.get("a"), pair.get("b")]
        a, b = (ids.get(i) for i in sock_ids[:2])
        if a is None or b is None:
            unknown += 1
            continue
        pa, pb = by_index[a].pair_id, by_index[b].pair_id
        if pa is None or pb is None:
            strays_paired += int(pa is None) + int(pb is None)
        mates = pa is not None and pa == pb
        right += int(mates)
        wrong += int(not mates)
        judged.append({"true": [a, b], "mates": mates, "cost": _num(pair.get("cost")),
                       "confidence": _num(pair.get("confidence"))})
    offered = [i for i in (*(i for p in reply.get("pairs") or [] for i in
                              (p.get("sock_ids") or [p.get("a"), p.get("b")])[:2]),
                           *(reply.get("strays") or []))]
    offered_true = {ids.get(i) for i in offered} - {None}
    strays_with_mate = 0
    refused_mates = []
    stray_ids = {ids.get(i): i for i in reply.get("strays") or []}
    for j, i in stray_ids.items():
        if j is None or by_index[j].pair_id is None:
            continue
        mates = [s.index for s in table.socks if s.pair_id == by_index[j].pair_id and s.index != j]
        strays_with_mate += int(any(m in offered_true for m in mates))
        for m in mates:
            if m in stray_ids and j < m:
                # both refused: a true pair the matcher left out (the true modes: shape cues differ)
                refused_mates.append({"true": [j, m], "modes": [by_index[j].mode, by_index[m].mode]})
    clean = {s.index for s in table.on_table() if s.flat and not s.inside_out}
    seen = list(ids.values())
    single = {j for j in clean if seen.count(j) == 1}
    pairable = sum(1 for pid in {s.pair_id for s in table.on_table() if s.pair_id is not None}
                   if all(s.index in single for s in table.socks if s.pair_id == pid))
    return {"seq": reply.get("frame_seq"), "proposed": right + wrong + unknown, "right": right,
            "wrong": wrong, "unknown": unknown, "true_strays_paired": strays_paired,
            "strays_with_mate": strays_with_mate, "pairable_true_pairs": pairable, "judged": judged,
            "refused_mates": refused_mates}


def summarize(looks: list[dict], pairs: list[dict], refusals: list[dict]) -> dict:
    """Fold look records, pair records and refusals (``{"primitive", "code", ...}``) into counts.

    Counts are over sock-looks (a sock seen in five looks counts five times: each look is a
    decision the executive acted on). Landmark errors: ``n``, median and 90th percentile (mm) and
    the share within 35 mm (the flip / flatten grasp tolerance); ``opening_near_toe``: share of
    flat socks whose perceived opening lies nearer the true toe.
    """
    out: dict = {"looks": len(looks), "sock_looks": 0}
    bunched = {"tp": 0, "fp": 0, "fn": 0, "tn": 0}
    inside = {"tp": 0, "fp": 0, "fn": 0, "tn": 0, "unsure_when_inside_out": 0,
              "unsure_when_rightside_out": 0}
    mode = {"right": 0, "wrong": 0}
    errors: dict[str, list[float]] = {name: [] for name in LANDMARKS}
    missing = {name: 0 for name in LANDMARKS}
    near_toe = [0, 0]
    seg = {"missed": 0, "split": 0, "merged": 0, "phantom": 0}
    for look in looks:
        for key in seg:
            seg[key] += len(look.get(key, []))
        for rec in look.get("socks", []):
            if rec.get("true") is None:
                continue
            out["sock_looks"] += 1
            bunched[rec["bunched"]] += 1
            io = rec.get("inside_out")
            if io == "unsure":
                inside["unsure_when_inside_out" if rec["truth"]["inside_out"] else
                       "unsure_when_rightside_out"] += 1
            elif io is not None:
                inside[io] += 1
            if "mode" in rec:
                mode[rec["mode"]] += 1
            flat = rec["truth"]["mode"] != "bunched"
            for name in LANDMARKS:
                if not flat and name != "opening":
                    continue
                e = rec.get("lm_err_mm", {}).get(name)
                if e is None:
                    missing[name] += 1
                else:
                    errors[name].append(e)
            if rec.get("opening_near_toe") is not None:
                near_toe[0] += int(rec["opening_near_toe"])
                near_toe[1] += 1
    out["bunched"] = bunched
    out["inside_out"] = inside
    out["mode"] = mode
    out["landmarks_mm"] = {
        name: {"n": len(v), "missing": missing[name],
               "median": round(float(np.median(v)), 1) if v else None,
               "p90": round(float(np.percentile(v, 90)), 1) if v else None,
               "within_35mm": round(float(np.mean(np.asarray(v) <= 35.0)), 3) if v else None}
        for name, v in errors.items()}
    out["opening_near_toe"] = round(near_toe[0] / near_toe[1], 3) if near_toe[1] else None
    out["segmentation"] = seg
    out["pairs"] = {key: int(sum(p.get(key, 0) for p in pairs))
                    for key in ("proposed", "right", "wrong", "unknown", "true_strays_paired",
                                "strays_with_mate", "pairable_true_pairs")}
    out["pairs"]["requests"] = len(pairs)
    refused = [m for p in pairs for m in p.get("refused_mates", [])]
    out["pairs"]["refused_mates"] = len(refused)
    out["pairs"]["refused_mates_in_other_modes"] = sum(m["modes"][0] != m["modes"][1] for m in refused)
    codes: dict[str, int] = {}
    for r in refusals:
        key = f"{r.get('primitive')}: {r.get('code')}"
        codes[key] = codes.get(key, 0) + 1
    out["refusals"] = codes
    return out


def wrong_decisions(looks: list[dict]) -> list[dict]:
    """The wrong or unsure outputs over ``looks``, one entry per true sock and kind of error
    (compact, for reports): ``looks`` (the look indices it happened in), ``id`` (perceived, at the
    first of them), ``true``, ``truth``, ``said`` (at the first) and ``wrong``: ``bunched`` fp/fn,
    ``inside_out`` fp/fn/unsure, ``no opening``, ``opening > 35 mm off`` (``at the toe`` when it
    lay nearer the true toe), or ``phantom``; ``opening_err_mm``: the opening errors per look."""
    groups: dict = {}
    for n, look in enumerate(looks):
        for rec in look.get("socks", []):
            if rec.get("true") is None:
                wrong, truth = ["phantom"], None
            else:
                truth = rec["truth"]
                wrong = []
                if rec["bunched"] in ("fp", "fn"):
                    wrong.append(f"bunched {rec['bunched']}")
                if rec.get("inside_out") in ("fp", "fn", "unsure"):
                    wrong.append(f"inside_out {rec['inside_out']}")
                e = (rec.get("lm_err_mm") or {}).get("opening")
                if e is None:
                    wrong.append("no opening")
                elif e > 35.0:
                    wrong.append("opening > 35 mm off" + (" (at the toe)" if rec.get("opening_near_toe") else ""))
            if not wrong:
                continue
            key = (rec.get("true"), rec["id"] if rec.get("true") is None else None, tuple(wrong))
            entry = groups.setdefault(key, {"looks": [], "id": rec["id"], "true": rec.get("true"),
                                            "wrong": wrong, "truth": truth, "said": rec["said"],
                                            "opening_err_mm": []})
            entry["looks"].append(n)
            entry["opening_err_mm"].append((rec.get("lm_err_mm") or {}).get("opening"))
    return list(groups.values())
