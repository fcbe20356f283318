"""A ground-truth responder on the daemon's keys: the perception upper bound of the loop.

NOT a daemon and not a product: it reads the simulator's ground truth (:class:`sim.cell.rules.Table`)
and answers exactly as a perfect perception would (perception messages with true modes, sides and
landmarks; flip / flatten plans from ``primitives``; true mates for pair requests). The loop tests
use it to check that the executive, the planner and the outcome rules agree, and ``bench/loop.py``
runs it as the baseline that separates the simulator's own limits from perception errors.
It decodes every frame and camera info with ``schemas.rosmsg`` (and keeps the first few).
"""

from __future__ import annotations

import json
import threading

import primitives
from schemas import net, rosmsg


class OracleResponder:
    """Answers like the daemon, from the simulator's ground truth (``table``)."""

    def __init__(self, session, table, *, wrong_pairs: bool = False):
        self.table = table
        self.wrong_pairs = wrong_pairs
        self.seq = 0
        self.infos: list = []
        self.frames: list = []
        self.latest: dict | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._pub = session.declare_publisher(net.perception_key("top"))
        self._decl = [
            session.declare_subscriber(net.camera_image_key("top"), self._on_image),
            session.declare_subscriber(net.camera_info_key("top"), self._on_info),
            session.declare_queryable(net.REQUEST_FLIP_KEY, lambda q: self._plan(q, primitives.plan_flip)),
            session.declare_queryable(net.REQUEST_FLATTEN_KEY, lambda q: self._plan(q, primitives.plan_flatten)),
            session.declare_queryable(net.REQUEST_PAIR_KEY, self._pair),
        ]

    def _on_info(self, sample):
        info = rosmsg.decode_camera_info(sample.payload.to_bytes())
        with self._lock:
            if len(self.infos) < 5:
                self.infos.append(info)

    def _sock(self, s) -> dict:
        t = self.table
        lms = {}
        for name in ("opening", "heel", "toe"):
            xy = t.landmark_m(s, name)
            lms[name] = {"px": [0.0, 0.0], "theta_rad": float(s.yaw_rad), "confidence": 1.0,
                         "table_m": [float(xy[0]), float(xy[1]), 0.0]}
        return {"id": str(s.index), "mode": s.mode, "inside_out": bool(s.inside_out),
                "inside_out_p": float(s.inside_out), "bunched_p": float(not s.flat),
                "landmarks": lms, "contour_px": [], "bbox_px": [0, 0, 1, 1], "size_mm": None}

    def _on_image(self, sample):
        frame = rosmsg.decode_image(sample.payload.to_bytes())
        with self._lock:
            if self._closed:
                return
            if len(self.frames) < 3:
                self.frames.append(frame.rgb.shape)
            self.seq += 1
            msg = {"schema": "oracle", "camera": "top", "seq": self.seq, "stamp_ns": frame.stamp_ns,
                   "socks": [self._sock(s) for s in self.table.on_table()]}
            self.latest = msg
            # publish under the lock: close() must never undeclare the publisher mid-put
            self._pub.put(json.dumps(msg).encode())

    def _reply(self, query, body: dict, ok: bool = True):
        payload = json.dumps(body).encode()
        if ok:
            query.reply(query.key_expr, payload)
        else:
            query.reply_err(payload)

    def _plan(self, query, planner):
        body = json.loads(query.payload.to_bytes())
        with self._lock:
            socks = {s["id"]: s for s in self.latest["socks"]}
        try:
            plan = planner(socks[body["sock_id"]])
        except primitives.PlanError as exc:
            return self._reply(query, {"code": exc.code, "message": exc.message}, ok=False)
        self._reply(query, {"plan": plan.to_json(), "frame_seq": self.latest["seq"]})

    def _pair(self, query):
        with self._lock:
            msg = self.latest
        by_pair: dict = {}
        for s in self.table.on_table():
            if s.pair_id is not None:
                by_pair.setdefault(s.pair_id, []).append(str(s.index))
        pairs = [ids for ids in by_pair.values() if len(ids) == 2]
        if self.wrong_pairs and len(pairs) >= 2:
            pairs = [[pairs[0][0], pairs[1][0]]]
        self._reply(query, {"pairs": [{"sock_ids": p, "cost": 0.0} for p in pairs], "strays": [],
                            "frame_seq": msg["seq"]})

    def close(self):
        with self._lock:
            self._closed = True
        for d in self._decl:
            d.undeclare()
        with self._lock:
            self._pub.undeclare()
