"""The robot's task executive: look, ask the daemon for plans, execute them, look again.

Decisions come from the daemon's perception only (what a real robot would know); outcomes come
from the simulator's ground truth (:mod:`sim.cell.rules`). Order, as in the Berkeley PR2 demo: flatten
bunched socks, flip inside-out ones, then pair (the daemon matches the socks in view; the
executive plans each pair with :func:`primitives.plan_pair` from that frame's perception). Each
look yields a batch of one primitive for every sock it applies to; then the executive looks again. Retries
are bounded: at most ``max_attempts_per_sock`` tries of one primitive at one place on the table
(tries follow a sock the executive moved), and ``max_actions`` in all; a retry grasps the sock's
other end (the perception's most common confusion is the opening for the toe). Unsure decisions
get a second look from another pose first (relay). Every look is judged against the ground truth
(:mod:`sim.diagnosis`) for the report.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

import primitives
from schemas import net
from sim import diagnosis
from sim.cell.mesh import deepest_point
from sim.cell.rules import Outcome, Table
from sim.executive.policy import (BUNCH_REGRASP_SHARES, MIN_PAIR_CONFIDENCE,
                                  PRIMITIVE_NAMES, REGRASP_CLEARANCE_M, RELAY_GRASP_DEPTH_M,
                                  RELAY_TURN_RAD, SAME_SOCK_RADIUS_M, STALE_REPLY_WAIT_S,
                                  STUCK_RADIUS_M, SURE_BUNCHED_P, TRACK_RADIUS_M,
                                  bunch_regrasp_points, is_flat, sock_xy, swapped_ends, with_opening)

log = logging.getLogger("sockd.sim")


class ExecutiveError(RuntimeError):
    """The loop cannot go on (no daemon, no perception)."""


@dataclass
class LoopReport:
    """What one scenario run did, from the ground truth."""

    complete: bool = False
    stop_reason: str = ""
    problems: list = field(default_factory=list)
    actions: int = 0
    attempts: dict = field(default_factory=lambda: dict.fromkeys(PRIMITIVE_NAMES, 0))
    successes: dict = field(default_factory=lambda: dict.fromkeys(PRIMITIVE_NAMES, 0))
    wrong: dict = field(default_factory=lambda: dict.fromkeys(PRIMITIVE_NAMES, 0))
    refused: int = 0
    #: worst distance (m) between a gripper and the waypoint it was sent to
    max_tracking_error_m: float = 0.0
    frames_published: int = 0
    looks: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    n_socks: int = 0
    outcomes: list = field(default_factory=list)
    #: wall seconds spent per phase: render, perception (waiting for the daemon), requests, motion
    phase_s: dict = field(default_factory=lambda: {"render": 0.0, "perception": 0.0, "requests": 0.0,
                                                   "motion": 0.0})
    #: the daemon's own per-stage timings (ms), summed over the frames the executive acted on
    daemon_ms: dict = field(default_factory=dict)
    #: per look, the perception judged against the ground truth (:func:`sim.diagnosis.look_record`)
    perception_looks: list = field(default_factory=list)
    #: per pair reply, its proposals judged against the true mates (:func:`sim.diagnosis.pair_record`)
    pair_records: list = field(default_factory=list)
    #: plans refused or unusable: primitive, code, message, the true sock
    refusals: list = field(default_factory=list)

    def perception_errors(self) -> dict:
        """The perception's errors over this run's looks (:func:`sim.diagnosis.summarize`)."""
        return diagnosis.summarize(self.perception_looks, self.pair_records, self.refusals)

    def to_json(self) -> dict:
        return {"complete": self.complete, "stop_reason": self.stop_reason,
                "problems": list(self.problems), "actions": self.actions,
                "attempts": dict(self.attempts), "successes": dict(self.successes),
                "wrong_flips": self.wrong["flip"], "wrong_flattens": self.wrong["flatten"],
                "wrong_pairs": self.wrong["pair"], "refused_plans": self.refused,
                "attempts_per_sock": (sum(self.attempts.values()) / self.n_socks) if self.n_socks else None,
                "max_tracking_error_m": round(self.max_tracking_error_m, 4),
                "frames_published": self.frames_published, "looks": self.looks,
                "sim_s": round(self.sim_s, 2), "wall_s": round(self.wall_s, 2),
                "n_socks": self.n_socks, "outcomes": list(self.outcomes),
                "phase_s": {k: round(v, 2) for k, v in self.phase_s.items()},
                "daemon_ms": {k: round(v, 1) for k, v in self.daemon_ms.items()},
                "perception_errors": self.perception_errors(),
                "perception_looks": list(self.perception_looks),
                "pair_records": list(self.pair_records), "refusals": list(self.refusals)}



class Executive:
    """Runs one scenario: ``scene`` (pybullet) shows ``table`` (ground truth); ``link`` reaches
    the daemon.

    Parameters
    ----------
    link : :class:`sim.executive.link.DaemonLink` (or any object with its three methods)
    scene : :class:`sim.cell.bullet.BulletScene`
    table : :class:`sim.cell.rules.Table`
    camera : camera name in the daemon's keys
    rate_hz, max_actions, max_attempts_per_sock, perception_timeout_s, request_timeout_s : limits
    """

    def __init__(self, link, *, scene, table: Table, camera: str = "top", rate_hz: float = 0.2,
                 max_actions: int = 60, max_attempts_per_sock: int = 4,
                 perception_timeout_s: float = 180.0, request_timeout_s: float = 30.0):
        self.link = link
        self.scene = scene
        self.table = table
        self.camera = camera
        self.rate_hz = rate_hz
        self.max_actions = max_actions
        self.max_attempts_per_sock = max_attempts_per_sock
        self.perception_timeout_s = perception_timeout_s
        self.request_timeout_s = request_timeout_s
        #: (primitive, where the sock was) of every try; tries carried to where a moved sock went
        self._attempts: list[tuple[str, np.ndarray]] = []
        #: (index into ``_attempts``, where that sock lies now) of the tries that moved with a sock
        self._carried: list[tuple[int, np.ndarray]] = []
        #: (where the sock was, grasp point minus that) of every flatten try; moved and turned
        #: with the sock (a failed flatten drags a bunch aside, a relay turns it)
        self._flatten_grasps: list[tuple[np.ndarray, np.ndarray]] = []
        #: (grasp on A, placement on B) table points of every pair try
        self._pair_tries: list[tuple[np.ndarray, np.ndarray]] = []
        self.report = LoopReport(n_socks=len(table.socks))
        self._stamp_ns = 0
        self._look_ids: dict = {}
        #: (place, inside-out probability) of flat socks, per look; cleared where a sock changes
        self._io_seen: list[tuple[np.ndarray, float]] = []
        #: where the socks of the last look were (for :meth:`_track`)
        self._places: list[np.ndarray] | None = None
        self._relays = 0
        self.stop_event = threading.Event()

    # ---- looking --------------------------------------------------------------------------
    def _stamp(self) -> int:
        # wall-clock stamps, strictly increasing: a late perception of an earlier run's frame
        # (the daemon outlives scenarios in the benchmark) can never pass for this frame's
        self._stamp_ns = max(self._stamp_ns + 1, time.time_ns())
        return self._stamp_ns

    def look(self, stream, inbox) -> dict:
        t0 = time.perf_counter()
        self.scene.sync(self.table)
        rgb = self.scene.render()
        stamp = self._stamp()
        stream.show(rgb, stamp_ns=stamp)
        t1 = time.perf_counter()
        msg = inbox.wait_newer(stamp, timeout_s=self.perception_timeout_s)
        stream.pause()
        self.report.phase_s["render"] += t1 - t0
        self.report.phase_s["perception"] += time.perf_counter() - t1
        if msg is None:
            raise ExecutiveError(f"no perception message for the frame stamped {stamp} within "
                                 f"{self.perception_timeout_s:g} s (is the daemon running and "
                                 "connected?)")
        self.report.looks += 1
        cam = self.scene.camera
        record = diagnosis.look_record(msg, self.table, k=cam.k, height_m=cam.height_m)
        self.report.perception_looks.append(record)
        self._look_ids = record["ids"]
        self._track(msg)
        for sock in msg.get("socks", []):
            xy, p = sock_xy(sock), sock.get("inside_out_p")
            if is_flat(sock) and xy is not None and isinstance(p, (int, float)):
                self._io_seen.append((xy, float(p)))
        for stage, ms in (msg.get("timings_ms") or {}).items():
            if isinstance(ms, (int, float)):
                self.report.daemon_ms[stage] = self.report.daemon_ms.get(stage, 0.0) + float(ms)
        return msg

    def _track(self, msg: dict) -> None:
        """Carry the tries made at socks that moved to where they now lie.

        A sock the executive moved (dragged by a failed flatten, drawn out, turned, laid aside)
        is gone from its old place and appears at a new one; each such new sock is matched to the
        nearest such old place (within ``TRACK_RADIUS_M``), and the tries made there count at its
        new place too. So a sock that keeps being dragged aside is still tried at most
        ``max_attempts_per_sock`` times.
        """
        now = [xy for xy in (sock_xy(s) for s in msg.get("socks", [])) if xy is not None]
        before, self._places = self._places, now
        if before is None:
            return
        gone = [b for b in before if not any(np.linalg.norm(b - n) < STUCK_RADIUS_M for n in now)]
        new = [n for n in now if not any(np.linalg.norm(b - n) < STUCK_RADIUS_M for b in before)]
        pairs = sorted(((float(np.linalg.norm(g - n)), i, j) for i, g in enumerate(gone)
                        for j, n in enumerate(new)), key=lambda t: t[0])
        used_g, used_n = set(), set()
        for d, i, j in pairs:
            if d > TRACK_RADIUS_M or i in used_g or j in used_n:
                continue
            used_g.add(i)
            used_n.add(j)
            # carried tries keep their identity (each counts once, however often the sock moves
            # or wanders back near where it was tried: on seed 0 a pair's tries were counted
            # twice, so its retries skipped the end choice that would have held)
            self._carried = [(k, new[j] if np.linalg.norm(at - gone[i]) < SAME_SOCK_RADIUS_M else at)
                             for k, at in self._carried]
            self._carried += [(k, new[j]) for k, (p, at) in enumerate(self._attempts)
                              if np.linalg.norm(at - gone[i]) < SAME_SOCK_RADIUS_M and p != "relay"]
            self._flatten_grasps = [(new[j] if np.linalg.norm(at - gone[i]) < SAME_SOCK_RADIUS_M else at, off)
                                    for at, off in self._flatten_grasps]

    # ---- choosing -------------------------------------------------------------------------
    def _tries_near(self, primitive: str, xy) -> int:
        if xy is None:
            return 0
        near = {k for k, (p, at) in enumerate(self._attempts)
                if p == primitive and np.linalg.norm(at - xy) < SAME_SOCK_RADIUS_M}
        near |= {k for k, at in self._carried
                 if self._attempts[k][0] == primitive and np.linalg.norm(at - xy) < SAME_SOCK_RADIUS_M}
        return len(near)

    def _allowed(self, primitive: str, sock: dict) -> bool:
        xy = sock_xy(sock)
        return xy is not None and self._tries_near(primitive, xy) < self.max_attempts_per_sock

    def next_actions(self, msg: dict) -> list[tuple[str, primitives.Plan, list]]:
        """What to do from one perception message: a batch of ``(primitive, plan, places)``
        (places: where the target socks are, for counting tries); empty when nothing is left.

        One primitive per batch, in the Berkeley order: every bunched sock is flattened, else every
        inside-out one flipped, else every usable pair binned. The socks a batch does not touch
        stay where the frame saw them (a laid-down sock goes to free space), so their perception
        holds until the next look. The first try of a sock asks the daemon for the plan; a retry
        at the same place (or where the sock was tracked to: the try failed) grasps the other end
        of a flat sock, or 5 cm to one side and then the other along a bunch, planned here from the same perception. A
        flat sock the daemon is unsure about, or a bunched one a flatten did not move, is first
        turned in place for a second look (relay); still unsure, the mean inside-out probability
        of its looks decides.
        """
        socks = msg.get("socks", [])
        for primitive in ("flatten", "flip"):
            key = net.REQUEST_FLATTEN_KEY if primitive == "flatten" else net.REQUEST_FLIP_KEY
            score = "bunched_p" if primitive == "flatten" else "inside_out_p"
            candidates = sorted((s for s in socks if self._wants(primitive, s)
                                 and self._allowed(primitive, s)),
                                key=lambda s: -(s.get(score) or 0.0))
            batch = []
            for sock in candidates:
                xy = sock_xy(sock)
                tries = self._tries_near(primitive, xy)
                if self._needs_second_look(primitive, sock):
                    relay = self._plan_relay(sock)
                    if relay is not None:
                        batch.append(("relay", *relay))
                    continue
                if primitive == "flip" and not self._believed_inside_out(sock):
                    continue
                other_end = None
                if primitive == "flip" and tries % 2 == 1:
                    other_end = swapped_ends(sock)
                elif primitive == "flatten" and tries > 0:
                    # regrasp search: a point of the bunch no try has held yet
                    other_end = self._flatten_regrasp(sock, xy)
                if primitive == "flip" and sock.get("inside_out") is not True:
                    # unsure twice, from two poses: decided on the mean probability of the looks
                    plan = self._plan_here(primitive, {**(other_end or sock), "inside_out": True})
                elif other_end is not None:
                    plan = self._plan_here(primitive, other_end)
                else:
                    plan = self._ask_plan(key, primitive, sock)
                if plan is not None:
                    batch.append((primitive, plan, [xy]))
            if batch:
                return batch
        return self._pairs(msg)

    # ---- second looks ---------------------------------------------------------------------
    def _mean_inside_out_p(self, xy) -> float | None:
        """Mean inside-out probability of the looks at a place since the sock there last changed."""
        ps = [p for at, p in self._io_seen if np.linalg.norm(at - xy) < SAME_SOCK_RADIUS_M]
        return float(np.mean(ps)) if ps else None

    def _believed_inside_out(self, sock: dict) -> bool:
        """Inside-out as the daemon said, or unsure from two poses with a mean probability > 0.5."""
        if sock.get("inside_out") is True:
            return True
        xy = sock_xy(sock)
        if sock.get("inside_out") is not None or xy is None or not self._tries_near("relay", xy):
            return False
        p = self._mean_inside_out_p(xy)
        return p is not None and p > 0.5

    def _wants(self, primitive: str, sock: dict) -> bool:
        if primitive == "flatten":
            return sock.get("mode") == "bunched"
        if not is_flat(sock):
            return False
        xy = sock_xy(sock)
        unsure_once = (sock.get("inside_out") is None and sock.get("inside_out_p") is not None
                       and xy is not None and not self._tries_near("relay", xy))
        return unsure_once or self._believed_inside_out(sock)

    def _needs_second_look(self, primitive: str, sock: dict) -> bool:
        """Whether to turn the sock for a look from another pose before acting: an unsure
        inside-out decision, a bunched sock still lying where a flatten failed (it did not
        move: perhaps it is flat), or one called bunched with a probability below
        ``SURE_BUNCHED_P`` before its first flatten. Once per place, and at most once per sock
        in all."""
        xy = sock_xy(sock)
        if not self._may_relay(xy):
            return False
        if primitive == "flip":
            return sock.get("inside_out") is None
        p = sock.get("bunched_p")
        unsure = isinstance(p, (int, float)) and p < SURE_BUNCHED_P and not self._tries_near("flatten", xy)
        return self._stuck(xy) >= 1 or unsure

    def _may_relay(self, xy) -> bool:
        """A relay is allowed at ``xy``: none tried at that place yet, and fewer relays so far
        than there are socks."""
        return xy is not None and not self._tries_near("relay", xy) and self._relays < self.report.n_socks

    def _stuck(self, xy, primitive: str = "flatten") -> int:
        """Tries of ``primitive`` at the very spot a sock still lies on (a failed flatten of a
        bunched sock drags it aside; one that slips off a flat sock leaves it where it was, as
        does a smooth that slips)."""
        return sum(1 for p, at in self._attempts
                   if p == primitive and np.linalg.norm(at - xy) < STUCK_RADIUS_M)

    def _region_m(self, sock: dict) -> np.ndarray | None:
        """The perceived region's outline on the table ``(N, 2)`` (m), or None without a contour."""
        contour = np.asarray(sock.get("contour_px") or [], dtype=np.float64).reshape(-1, 2)
        if len(contour) < 3 or self.scene is None:
            return None
        cam = self.scene.camera
        return diagnosis.pixel_to_table(contour, k=cam.k, height_m=cam.height_m)

    def _flatten_regrasp(self, sock: dict, xy) -> dict:
        """The sock with its opening moved to where a flatten has not tried yet: across the
        bunch at 0.3, 0.5 and 0.7 of its length from the end nearer the perceived opening
        (:func:`bunch_regrasp_points`), the first at least ``REGRASP_CLEARANCE_M`` from every
        point tried on this sock (failing that, the one farthest from them). The perceived
        opening itself is not tried again: the first try held it, and a new look's opening of
        a bunch is as often off as the first. A sock a flatten left where it was (a bunch
        grasped off its rim is dragged; a flat sock the daemon takes for a bunch slips and stays)
        is tried at its two ends first, the far one from the perceived opening first: most
        likely a flat sock whose opening was seen at its toe (flat socks called bunched are
        mostly heel up or heel down)."""
        opening = (sock.get("landmarks") or {}).get("opening") or {}
        region = self._region_m(sock)
        if opening.get("table_m") is None or region is None:
            return sock
        perceived = np.asarray(opening["table_m"], dtype=np.float64).reshape(-1)[:2]
        tried = [np.asarray(xy) + off for at, off in self._flatten_grasps
                 if np.linalg.norm(at - xy) < SAME_SOCK_RADIUS_M]
        shares = BUNCH_REGRASP_SHARES
        if self._stuck(xy):
            shares = (1.0, 0.0, *shares)
        candidates = bunch_regrasp_points(region, perceived, shares=shares)
        if not tried or not candidates:
            return sock

        def clearance(point):
            return min(float(np.linalg.norm(point - t)) for t in tried)

        for point, approach in candidates:
            if clearance(point) >= REGRASP_CLEARANCE_M:
                break
        else:
            point, approach = max(candidates, key=lambda c: clearance(c[0]))
        return with_opening(sock, point, approach)

    def _plan_relay(self, sock: dict) -> tuple[primitives.Plan, list] | None:
        """Turn the sock half round in place: ``(plan, places)``, places being where the sock is
        and where it will be (its centroid turned about the grasp point), for tracking it.

        The grasp is at the sock's centroid when that lies well inside its perceived region (the
        sock then turns on the spot), else at the region's deepest point.
        """
        xy = sock_xy(sock)
        grasp = xy
        region = self._region_m(sock)
        if region is not None:
            inside = cv2.pointPolygonTest(region.astype(np.float32).reshape(-1, 1, 2),
                                          (float(xy[0]), float(xy[1])), True)
            if inside < RELAY_GRASP_DEPTH_M:
                grasp = deepest_point(region, cell=0.002)
        try:
            plan = primitives.plan_relay(sock, grasp_xy_m=grasp, turn_rad=RELAY_TURN_RAD)
        except primitives.PlanError as exc:
            self._refuse("relay", sock, exc.code, exc.message, "planned here")
            return None
        self._relays += 1
        c, s_ = math.cos(RELAY_TURN_RAD), math.sin(RELAY_TURN_RAD)
        turned = np.asarray(grasp) + np.array([[c, -s_], [s_, c]]) @ (xy - np.asarray(grasp))
        return plan, [xy, turned]

    def _plan_here(self, primitive: str, sock: dict) -> primitives.Plan | None:
        planner = {"flip": primitives.plan_flip, "flatten": primitives.plan_flatten}[primitive]
        try:
            return planner(sock)
        except primitives.PlanError as exc:
            log.info("%s of sock %s (other end) not planned: %s", primitive, sock["id"], exc)
            self._refuse(primitive, sock, exc.code, exc.message, "planned here")
            return None

    def _ask_plan(self, key: str, primitive: str, sock: dict) -> primitives.Plan | None:
        answer = self.link.request(key, {"camera": self.camera, "sock_id": sock["id"]},
                                   timeout_s=self.request_timeout_s)
        if answer is None:
            raise ExecutiveError(f"no daemon answered {key} within {self.request_timeout_s:g} s")
        ok, body = answer
        if not ok and body.get("code") == "E_NO_SOCK":
            # the daemon has perceived a newer frame since (new ids): plan from this frame here
            return self._plan_here(primitive, sock)
        if not ok:
            log.info("%s of sock %s refused by the daemon: %s %s", primitive, sock["id"],
                     body.get("code"), body.get("message"))
            self._refuse(primitive, sock, body.get("code"), body.get("message"), "daemon")
            return None
        try:
            return primitives.validate_plan(primitives.Plan.from_json(body["plan"]))
        except (KeyError, primitives.PlanError) as exc:
            log.warning("the daemon's %s plan for sock %s is unusable: %s", primitive, sock["id"], exc)
            self._refuse(primitive, sock, getattr(exc, "code", "E_BAD_PLAN"), str(exc), "daemon plan")
            return None

    def _refuse(self, primitive: str, sock: dict, code, message, source: str) -> None:
        """Count a plan that could not be made as a try at the sock's place, and record why."""
        self._attempts.append((primitive, sock_xy(sock)))
        self.report.refused += 1
        self.report.refusals.append({"primitive": primitive, "code": code, "source": source,
                                     "id": sock.get("id"), "true": self._look_ids.get(sock.get("id")),
                                     "message": str(message)[:200]})

    def _pairs(self, msg: dict) -> list[tuple[str, primitives.Plan, list]]:
        # the daemon publishes a perception message a moment before its requests see that frame:
        # a reply about an older frame is asked again (it would pair socks already binned)
        deadline = time.monotonic() + STALE_REPLY_WAIT_S
        while True:
            answer = self.link.request(net.REQUEST_PAIR_KEY, {"camera": self.camera, "scope": "view"},
                                       timeout_s=self.request_timeout_s)
            if answer is None:
                raise ExecutiveError(f"no daemon answered {net.REQUEST_PAIR_KEY} within "
                                     f"{self.request_timeout_s:g} s")
            ok, body = answer
            seq = body.get("frame_seq") if ok else None
            if not (ok and isinstance(seq, int) and isinstance(msg.get("seq"), int) and seq < msg["seq"]):
                break
            if time.monotonic() > deadline:
                log.warning("the daemon keeps pairing frame %s, older than the frame %s looked at",
                            seq, msg["seq"])
                return []
            time.sleep(0.1)
        if not ok:
            log.warning("pair request refused: %s %s", body.get("code"), body.get("message"))
            self.report.refusals.append({"primitive": "pair", "code": body.get("code"),
                                         "source": "daemon", "id": None, "true": None,
                                         "message": str(body.get("message"))[:200]})
            return []
        frame = self._frame_of(body, msg)
        self._judge_pairs(body, frame, msg)
        by_id = {s["id"]: s for s in frame.get("socks", [])}
        pairs = sorted(body.get("pairs", []), key=lambda p: (p.get("cost") is None, p.get("cost") or 0.0))
        skipped, batch, used = [], [], set()
        for pair in pairs:
            ids = pair.get("sock_ids") or [pair.get("a"), pair.get("b")]
            a, b = (by_id.get(i) for i in ids[:2])
            if used & set(ids[:2]):
                continue
            if a is None or b is None:
                skipped.append(f"{ids}: not in frame {body.get('frame_seq')}")
                continue
            if not (is_flat(a) and is_flat(b)) or self._believed_inside_out(a) or self._believed_inside_out(b):
                skipped.append(f"{ids}: modes {a.get('mode')}/{b.get('mode')}, inside_out "
                               f"{a.get('inside_out')}/{b.get('inside_out')}")
                continue
            confidence = pair.get("confidence")
            if isinstance(confidence, (int, float)) and confidence < MIN_PAIR_CONFIDENCE:
                skipped.append(f"{ids}: confidence {confidence:.2f} < {MIN_PAIR_CONFIDENCE}")
                continue
            if sock_xy(a) is None or sock_xy(b) is None:
                skipped.append(f"{ids}: no table point (landmarks {a.get('landmarks')})")
                continue
            if not (self._allowed("pair", a) and self._allowed("pair", b)):
                skipped.append(f"{ids}: tried {self.max_attempts_per_sock} times")
                continue
            # A (grasped first) is the sock further left (then nearer), whatever order the daemon
            # names them in, so the retries below go through the four end choices of one pair
            if tuple(sock_xy(b)) < tuple(sock_xy(a)):
                a, b = b, a
            try:
                batch.append(("pair", self._plan_pair_untried(a, b), [sock_xy(a), sock_xy(b)]))
                used |= set(ids[:2])
            except primitives.PlanError as exc:
                log.info("pair %s-%s not planned: %s", a["id"], b["id"], exc)
                self._refuse("pair", a, exc.code, exc.message, "planned here")
        if not batch:
            batch = self._smooth_strays(body, by_id)
        if not batch:
            batch = self._untangle(by_id)
        if not batch:
            log.info("nothing to do in frame %s: %d socks (modes %s), %d pairs offered%s",
                     frame.get("seq"), len(by_id), sorted(str(s.get("mode")) for s in by_id.values()),
                     len(pairs), ("; unusable: " + "; ".join(skipped)) if skipped else "")
        return batch

    def _plan_pair_untried(self, a: dict, b: dict) -> primitives.Plan:
        """The pair plan for the first end choice (as perceived, A's ends swapped, B's, both)
        whose grasp on A and placement on B have not been tried together (each within
        ``REGRASP_CLEARANCE_M``). Kept as table points, not as choices relative to the
        perception: the daemon's opening of a flat sock can flip to its toe between looks, and a
        retry counted from the perception then went back to a combination that had failed."""
        choices = [(a, b), (swapped_ends(a), b), (a, swapped_ends(b)),
                   (swapped_ends(a), swapped_ends(b))]
        plans = []
        for a_use, b_use in choices:
            if a_use is None or b_use is None:
                continue
            plan = primitives.plan_pair(a_use, b_use)
            grasp = np.asarray(plan.find("grasp").xyz_m[:2])
            place = np.asarray(plan.find("place_on_mate").xyz_m[:2])
            if not any(np.linalg.norm(grasp - g) < REGRASP_CLEARANCE_M
                       and np.linalg.norm(place - q) < REGRASP_CLEARANCE_M for g, q in self._pair_tries):
                return plan
            plans.append(plan)
        return plans[0]

    def _smooth_strays(self, reply: dict, by_id: dict) -> list[tuple[str, primitives.Plan, list]]:
        """When no pair is left to bin, lay the refused flat socks out sideways by their opening
        (the matcher compares socks best in the same flat state, and mates lying in different
        ones were the pairs it refused): first those seen heel up or heel down; when none of
        those is left and several socks still wait, those seen sideways too (the mode the daemon
        saw is wrong on about one flat sock in ten). Each sock is smoothed once; a smooth that
        slipped (the sock still lies there) is tried once more at the other end."""
        waiting = []
        for sid in reply.get("strays") or []:
            sock = by_id.get(sid)
            xy = None if sock is None else sock_xy(sock)
            if xy is None or not is_flat(sock) or self._believed_inside_out(sock):
                continue
            slipped = self._stuck(xy, "smooth")
            if self._tries_near("smooth", xy) > slipped or slipped >= 2:
                continue                     # smoothed already (it moved), or slipped twice
            waiting.append((sock, xy, slipped))
        heel = [w for w in waiting if w[0].get("mode") in ("heel_up", "heel_down")]
        chosen = heel or (waiting if len(reply.get("strays") or []) > 1 else [])
        batch = []
        for sock, xy, slipped in chosen:
            use = (swapped_ends(sock) if slipped else None) or sock
            try:
                batch.append(("smooth", primitives.plan_smooth(use), [xy]))
            except primitives.PlanError as exc:
                self._refuse("smooth", sock, exc.code, exc.message, "planned here")
        return batch

    def _untangle(self, by_id: dict) -> list[tuple[str, primitives.Plan, list]]:
        """When nothing else is left to do: turn one region the daemon fitted no sock model to
        (mode null: on this table, socks lying against each other and seen as one region) half
        round (:meth:`_plan_relay`), so that the next look sees the socks apart. Once per place,
        within the relay budget; a region that stays unfitted is then left alone."""
        for sock in sorted(by_id.values(), key=lambda s: str(s.get("id"))):
            if sock.get("mode") is not None or sock.get("contour_px") is None:
                continue
            if not self._may_relay(sock_xy(sock)):
                continue
            relay = self._plan_relay(sock)
            if relay is not None:
                log.info("sock %s has no model fit (touching socks?): turning it for another look",
                         sock.get("id"))
                return [("relay", *relay)]
        return []

    def _judge_pairs(self, reply: dict, frame: dict, looked_at: dict) -> None:
        """Record the pair reply judged against the true mates (nothing has moved since the look,
        so a newer frame of the same view shows the same truth)."""
        if not self.report.perception_looks:
            return
        if frame is looked_at or frame.get("seq") == looked_at.get("seq"):
            look = self.report.perception_looks[-1]
        else:
            cam = self.scene.camera
            look = diagnosis.look_record(frame, self.table, k=cam.k, height_m=cam.height_m)
            self._look_ids = {**self._look_ids, **look["ids"]}
        self.report.pair_records.append(diagnosis.pair_record(reply, look, self.table))

    def _frame_of(self, reply: dict, fallback: dict) -> dict:
        seq = reply.get("frame_seq")
        return (self._inbox.by_seq(seq) if seq is not None else None) or fallback

    # ---- acting ---------------------------------------------------------------------------
    def execute(self, primitive: str, plan: primitives.Plan, places=()) -> Outcome:
        motion = self.scene.execute(plan)
        points = motion["points"]
        self.report.max_tracking_error_m = max(self.report.max_tracking_error_m,
                                               motion["max_tracking_error_m"])
        if motion["max_tracking_error_m"] > 0.02:
            log.warning("%s plan: a gripper strayed %.0f mm from its waypoints", primitive,
                        motion["max_tracking_error_m"] * 1000)
        needed = {"flip": ("grasp", "lay_start", "lay_end"), "flatten": ("grasp", "release"),
                  "pair": ("grasp", "place_on_mate", "grasp_pair"), "relay": ("grasp", "release"),
                  "smooth": ("grasp", "release")}[primitive]
        missing = [k for k in needed if k not in points]
        if missing:
            raise primitives.PlanError("E_BAD_VALUE", f"{primitive} plan lacks {missing}")
        turn = 0.0
        if primitive == "relay":
            turn = plan.find("release").yaw_rad - plan.find("grasp").yaw_rad
        outcome = self.table.apply(primitive, {k: points[k] for k in needed}, turn_rad=turn)
        if primitive == "relay" and len(places) == 2:
            # the looks so far follow the sock to where it was laid
            self._io_seen += [(places[1], p) for at, p in self._io_seen
                              if np.linalg.norm(at - places[0]) < SAME_SOCK_RADIUS_M]
            # and so do the points a flatten tried on it, turned with it
            c, s_ = math.cos(turn), math.sin(turn)
            rot = np.array([[c, -s_], [s_, c]])
            self._flatten_grasps = [(places[1], rot @ off) if np.linalg.norm(at - places[0]) < STUCK_RADIUS_M
                                    else (at, off) for at, off in self._flatten_grasps]
        if primitive == "pair":
            self._pair_tries.append((np.asarray(points["grasp"][:2], dtype=np.float64),
                                     np.asarray(points["place_on_mate"][:2], dtype=np.float64)))
        if primitive == "flatten" and places and places[0] is not None:
            at = np.asarray(places[0], dtype=np.float64)
            self._flatten_grasps.append((at, np.asarray(points["grasp"][:2], dtype=np.float64) - at))
        for xy in places or [np.asarray(points["grasp"][:2])]:
            if xy is not None:
                self._attempts.append((primitive, np.asarray(xy)))
                if primitive != "relay":
                    # the sock there changes (or was tried): its earlier looks no longer count
                    self._io_seen = [(at, p) for at, p in self._io_seen
                                     if np.linalg.norm(at - xy) >= SAME_SOCK_RADIUS_M]
        return outcome

    def _act(self, primitive: str, plan: primitives.Plan, places) -> None:
        rep = self.report
        t0 = time.perf_counter()
        outcome = self.execute(primitive, plan, places)
        rep.phase_s["motion"] += time.perf_counter() - t0
        rep.actions += 1
        rep.attempts[primitive] += 1
        rep.successes[primitive] += int(outcome.success)
        rep.wrong[primitive] += int(outcome.wrong and (outcome.success or primitive != "pair"))
        rep.outcomes.append(outcome.to_json())
        log.info("action %d: %s of sock(s) %s -> %s (%s)", rep.actions, primitive,
                 list(plan.sock_ids), "ok" if outcome.success else "failed", outcome.reason)
        if primitive == "pair" and outcome.success:
            self._tell_gone(list(plan.sock_ids), reason="binned")

    def _tell_gone(self, sock_ids: list[str], *, reason: str) -> None:
        """Tell the daemon's inventory that these socks left the table (as a robot would)."""
        answer = self.link.request(net.INVENTORY_GONE_KEY, {"camera": self.camera, "sock_ids": sock_ids,
                                                            "reason": reason}, timeout_s=self.request_timeout_s)
        if answer is None or not answer[0]:
            log.warning("the daemon's inventory was not told that %s left (%s): %s", sock_ids, reason,
                        "no answer" if answer is None else answer[1])
        elif answer[1]["not_found"]:
            log.info("inventory: no entry at the place of %s (not sighted yet)", answer[1]["not_found"])

    def run(self) -> LoopReport:
        """Run the loop until the daemon's view shows nothing left to do, or a limit is hit."""
        started = time.perf_counter()
        stream = self.link.camera_stream(camera=self.camera, k=self.scene.camera.k, rate_hz=self.rate_hz)
        self._inbox = self.link.perception_inbox(camera=self.camera)
        rep = self.report
        try:
            rep.stop_reason = f"max_actions ({self.max_actions}) reached"
            idle_looks = 0
            while rep.actions < self.max_actions:
                if self.stop_event.is_set():
                    rep.stop_reason = "stopped"
                    break
                msg = self.look(stream, self._inbox)
                t0 = time.perf_counter()
                batch = self.next_actions(msg)
                rep.phase_s["requests"] += time.perf_counter() - t0
                if not batch:
                    # confirm on a fresh frame before stopping (a transient daemon error reply or
                    # a frame perceived while a stage was still loading must not end the run)
                    idle_looks += 1
                    if idle_looks >= 2:
                        rep.stop_reason = "nothing left to do in view"
                        break
                    continue
                idle_looks = 0
                for primitive, plan, places in batch:
                    if rep.actions >= self.max_actions or self.stop_event.is_set():
                        break
                    self._act(primitive, plan, places)
        except ExecutiveError as exc:
            rep.stop_reason = f"error: {exc}"
            log.error("%s", exc)
        finally:
            rep.frames_published = stream.published
            stream.close()
            self._inbox.close()
        status = self.table.status()
        rep.complete = status["complete"]
        rep.problems = status["problems"]
        rep.sim_s = self.scene.sim_time_s
        rep.wall_s = time.perf_counter() - started
        return rep
