"""The sock inventory: every sock the daemon has seen, in an embedded SQLite database (WAL mode).

One row per physical sock: its pairing signature (float64 bytes + length, never pickled), the
camera and where (table metres and image pixels) and when it was seen, its state (inside-out,
bunched, flat) and, once matched, its mate. Socks that find no mate ("strays") simply stay waiting,
across restarts, until a later load brings their mate.

Re-sighting (the same sock seen again is the same entry)
--------------------------------------------------------
``add`` first looks for an existing, waiting entry that the new sighting can be:

1. ``sock_id=`` given by the caller (the executive knows which sock it just flipped or moved):
   that entry, no questions asked.
2. Appearance and place: an entry last seen within ``ResightRule.window_s`` seconds, at most
   ``radius_m`` away on the table (or ``radius_px`` in the same camera when no table position is
   known), whose signature costs at most ``max_cost`` against the new one. The cost is the
   matching's own (``pairing.signature_costs`` with the learned weights: the same-mode weights
   when both flat modes are known and equal, else the cross-mode ones; without the scale cues
   when either scale was estimated rather than calibrated), and ``max_cost`` a quarter of the
   learned stray threshold. Of several, the cheapest wins.
3. State change in place: the sighting's state (inside-out / bunched) differs from the entry's,
   exactly one entry lies within ``radius_m`` / ``radius_px`` inside the window, and their
   colours agree (the colour cues alone, which a flip or a flattening keeps, cost at most
   ``max_state_change_cost``, half the stray threshold).

Otherwise it is a new sock. Why place and time are required: a sock re-posed and photographed
again differs from itself about as much as from its mate, so appearance alone cannot tell "the
same sock again" from "its mate"; an unmoved sock in the next frame differs only by sensor noise
and passes rule 2. Why appearance is required too: a robot that shows socks one at a time puts
each at the same spot, so place and time alone would merge every sock with the one before (real
single-sock photographs, cross-mode weights without the scale cues: the same photograph
re-encoded, shifted and 5% brighter costs 0.6-0.9, a mate 3.2-3.7, another sock 4.4 and more).
A sock the robot moved should be re-sighted with ``sock_id=``. A re-sighting updates
where/when/state and counts the sighting; the stored signature is replaced only by one taken in
the pairable state (flat, rightside-out), since that is what pairing compares. Matched or
removed socks are not re-sighted by rules 2-3 (a matched pair has left the table).

Scale
-----
Each signature is stored with whether its image scale was calibrated (CameraInfo and pose) or
estimated from the frame (``scale_calibrated``; None: unknown, taken as calibrated, as every
sighting was before schema 4). The scale cues (``pairing.SCALE_CUES``) compare only signatures
at one scale, so :meth:`Inventory.match` drops them when any waiting sock's scale was estimated.

Durability and concurrency
--------------------------
Each operation is one transaction (``BEGIN IMMEDIATE`` for writes), WAL journal with
``synchronous=FULL``: a committed sock survives the writer being killed (even by SIGKILL) and a
power cut. Readers (``Inventory(path, read_only=True)``) see consistent snapshots while the daemon
writes. A file that is not a sockd inventory, is corrupt, or has a newer schema version is refused
with :class:`InventoryError`; it is never overwritten.
"""

from __future__ import annotations

import math
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daemon.perception.pairing.matching import FLAT_MODES, match_socks, signature_costs
from daemon.perception.pairing.modelfile import load_pairing_model
from daemon.perception.pairing.signature import (
    COLOUR_CUES,
    default_layout,
    only_cues,
    validate_signatures,
    without_scale_cues,
)

#: schema version written by this code; files with a higher one are refused. Version 2: the
#: signatures follow ``pairing.SIGNATURE_VERSION`` 2 (the paper's cues + the design cues);
#: a version-1 file holds paper-only signatures that no new sighting can be compared with, so it
#: is refused with a message saying so (never silently emptied or overwritten). Version 3 adds
#: ``signature_mode``, the flat mode (sideways / heel_up / heel_down) the stored signature was
#: taken in, which the matching uses to cost socks seen in different modes (a version-2 file is
#: migrated in place when opened for writing: its signatures are unchanged, their modes unknown).
#: Version 4 adds ``scale_calibrated`` (was the signature's image scale calibrated or estimated;
#: version-2 and -3 files are migrated in place the same way, their scales unknown). Version 5
#: adds ``session_id`` (the daemon run that last saw the sock) and ``gone_s`` / ``gone_reason``
#: (when and why it left the table, e.g. "binned"; older files: unknown / still there)
SCHEMA_VERSION = 5
#: SQLite application_id marking a sockd inventory ("SOCK")
APPLICATION_ID = 0x534F434B

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE socks (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    signature BLOB NOT NULL,
    signature_len INTEGER NOT NULL,
    signature_pairable INTEGER NOT NULL,
    camera TEXT NOT NULL,
    table_x_m REAL, table_y_m REAL,
    px_x REAL, px_y REAL,
    first_seen_s REAL NOT NULL,
    last_seen_s REAL NOT NULL,
    n_sightings INTEGER NOT NULL DEFAULT 1,
    inside_out INTEGER, bunched INTEGER, flat INTEGER,
    mate_id INTEGER REFERENCES socks(id),
    pair_cost REAL, pair_confidence REAL, matched_s REAL,
    removed INTEGER NOT NULL DEFAULT 0,
    signature_mode TEXT,
    scale_calibrated INTEGER,
    session_id TEXT,
    gone_s REAL,
    gone_reason TEXT
);
CREATE INDEX socks_waiting ON socks(removed, mate_id);
"""


#: schema version -> (what it lacks, the statements that move it one version up)
_MIGRATIONS = {
    2: ("signature modes", "ALTER TABLE socks ADD COLUMN signature_mode TEXT"),
    3: ("signature scales", "ALTER TABLE socks ADD COLUMN scale_calibrated INTEGER"),
    4: ("sessions and gone socks", "ALTER TABLE socks ADD COLUMN session_id TEXT",
        "ALTER TABLE socks ADD COLUMN gone_s REAL", "ALTER TABLE socks ADD COLUMN gone_reason TEXT"),
}


class InventoryError(RuntimeError):
    """The inventory file cannot be used (corrupt, newer schema, not an inventory, bad input)."""


@dataclass(frozen=True)
class ResightRule:
    """When a new sighting is an old sock (see module docstring).

    Costs are in the matching's units (``pairing.signature_costs``). ``max_cost`` None: a
    quarter of the learned stray threshold (0.2 without a model); ``max_state_change_cost``
    None: half of it (0.4 without a model), on the colour cues alone.
    """

    window_s: float = 300.0
    radius_m: float = 0.10
    radius_px: float = 120.0
    max_cost: float | None = None
    max_state_change_cost: float | None = None


@dataclass(frozen=True)
class SockRecord:
    """One inventory entry (``mate_id`` None while waiting)."""

    id: int
    signature: np.ndarray
    camera: str
    table_m: tuple[float, float] | None
    px: tuple[float, float] | None
    first_seen_s: float
    last_seen_s: float
    n_sightings: int
    inside_out: bool | None
    bunched: bool | None
    flat: bool | None
    mate_id: int | None
    pair_cost: float | None
    pair_confidence: float | None
    matched_s: float | None
    mode: str | None = None  # flat mode of the stored signature (None: unknown)
    scale_calibrated: bool | None = None  # the stored signature's scale (None: unknown)
    session_id: str | None = None  # the daemon run that last saw it (None: unknown)
    gone_s: float | None = None  # when it left the table (UNIX s; None: still there)
    gone_reason: str | None = None  # why: "binned", "removed", ...

    @property
    def waiting(self) -> bool:
        return self.mate_id is None


@dataclass(frozen=True)
class PairRecord:
    """A matched pair: ``sock_a < sock_b`` are inventory ids."""

    sock_a: int
    sock_b: int
    cost: float
    confidence: float
    matched_s: float


@dataclass(frozen=True)
class Sighting:
    """Result of :meth:`Inventory.add`: the entry's id and whether it is a new sock."""

    sock_id: int
    new: bool
    rule: str  # "new", "sock_id", "appearance", "state_change", "gone" (taken before it left: ignored)


def _opt_bool(v):
    return None if v is None else bool(v)


class Inventory:
    """Persistent sock inventory in one SQLite file (see module docstring).

    Parameters
    ----------
    path : file path (created with the schema when missing or empty)
    read_only : open for reading only (concurrent readers while the daemon writes)
    resight : ResightRule
    busy_timeout_s : how long a write waits for another writer's transaction
    session_id : the daemon run writing it, stored with every sock it sees (None: not recorded)
    """

    def __init__(self, path, *, read_only: bool = False, resight: ResightRule = ResightRule(),
                 busy_timeout_s: float = 10.0, session_id: str | None = None):
        self.path = Path(path)
        self.read_only = read_only
        self.session_id = session_id
        self.resight = resight
        self._lock = threading.RLock()
        exists = self.path.exists() and self.path.stat().st_size > 0
        if read_only and not exists:
            raise InventoryError(f"inventory {self.path} does not exist (read-only open)")
        if exists:
            self._check_header()
        uri = f"file:{self.path.resolve()}?mode={'ro' if read_only else 'rwc'}"
        try:
            self._db = sqlite3.connect(uri, uri=True, timeout=busy_timeout_s,
                                       isolation_level=None, check_same_thread=False)
            self._db.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            if not read_only:
                mode = self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                if mode.lower() != "wal":
                    raise InventoryError(f"inventory {self.path}: could not switch to WAL ({mode})")
                self._db.execute("PRAGMA synchronous = FULL")
            self._open_schema(exists)
        except sqlite3.DatabaseError as exc:
            self._close_quietly()
            raise InventoryError(f"inventory {self.path} is not a readable SQLite database "
                                 f"({exc}); refusing to use or overwrite it") from exc
        except InventoryError:
            self._close_quietly()
            raise

    # ---- opening -------------------------------------------------------------------------

    def _check_header(self) -> None:
        with open(self.path, "rb") as f:
            head = f.read(100)
        if not head.startswith(b"SQLite format 3\x00"):
            raise InventoryError(f"inventory {self.path} is not an SQLite database (corrupt or "
                                 "another kind of file); refusing to use or overwrite it")

    def _open_schema(self, existed: bool) -> None:
        db = self._db
        app = db.execute("PRAGMA application_id").fetchone()[0]
        version = db.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if app == 0 and version == 0 and not tables:
            if self.read_only:
                raise InventoryError(f"inventory {self.path} is empty (read-only open)")
            db.execute("BEGIN IMMEDIATE")
            try:
                for stmt in _SCHEMA.strip().split(";"):
                    if stmt.strip():
                        db.execute(stmt)
                db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            return
        if app != APPLICATION_ID:
            raise InventoryError(f"{self.path} is an SQLite database but not a sockd inventory "
                                 f"(application_id {app:#x}); refusing to use or overwrite it")
        if version > SCHEMA_VERSION:
            raise InventoryError(f"inventory {self.path} has schema version {version}, newer than "
                                 f"this sockd understands ({SCHEMA_VERSION}); upgrade sockd")
        if version == 1 and "socks" in tables:
            raise InventoryError(f"inventory {self.path} has schema version 1: its signatures use "
                                 "the paper-only layout (534 values), which this sockd no longer "
                                 "computes, so its socks cannot be paired with new sightings; "
                                 "move the file away and let the socks be seen again")
        if version in _MIGRATIONS and "socks" in tables:
            if self.read_only:
                raise InventoryError(f"inventory {self.path} has schema version {version} (no "
                                     f"{_MIGRATIONS[version][0]}); open it once for writing (the "
                                     f"daemon does) to migrate it to version {SCHEMA_VERSION}")
            db.execute("BEGIN IMMEDIATE")
            try:
                while version in _MIGRATIONS:
                    for statement in _MIGRATIONS[version][1:]:
                        db.execute(statement)
                    version += 1
                db.execute(f"PRAGMA user_version = {version}")
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
        if version < SCHEMA_VERSION or "socks" not in tables:
            raise InventoryError(f"inventory {self.path} has schema version {version} without a "
                                 f"migration to {SCHEMA_VERSION}")
        ok = db.execute("PRAGMA quick_check").fetchone()[0]
        if ok != "ok":
            raise InventoryError(f"inventory {self.path} failed its integrity check ({ok})")

    def _close_quietly(self) -> None:
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()
            self._db = None

    def close(self) -> None:
        """Close the database (committed data is already on disk)."""
        with self._lock:
            self._close_quietly()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- helpers -------------------------------------------------------------------------

    def _write(self):
        if self.read_only:
            raise InventoryError(f"inventory {self.path} is open read-only")
        return _Tx(self._db, self._lock)

    def _meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    @staticmethod
    def _record(row) -> SockRecord:
        (sid, blob, n, _pairable, camera, tx, ty, px, py, first, last, n_seen, inside_out,
         bunched, flat, mate, cost, conf, matched, _removed, mode, scale, session, gone_s, gone_reason) = row
        sig = np.frombuffer(blob, dtype="<f8", count=n).copy()
        return SockRecord(id=sid, signature=sig, camera=camera,
                          table_m=None if tx is None else (tx, ty),
                          px=None if px is None else (px, py), first_seen_s=first,
                          last_seen_s=last, n_sightings=n_seen, inside_out=_opt_bool(inside_out),
                          bunched=_opt_bool(bunched), flat=_opt_bool(flat), mate_id=mate,
                          pair_cost=cost, pair_confidence=conf, matched_s=matched, mode=mode,
                          scale_calibrated=_opt_bool(scale), session_id=session, gone_s=gone_s,
                          gone_reason=gone_reason)

    def _resight_costs(self) -> tuple[float, float, dict | None]:
        """(max_cost, max_state_change_cost, model or None) of the re-sighting rules."""
        try:
            model = load_pairing_model()
        except FileNotFoundError:
            model = None
        stray = 0.8 if model is None else float(model["stray_cost"])
        r = self.resight
        return (0.25 * stray if r.max_cost is None else r.max_cost,
                0.5 * stray if r.max_state_change_cost is None else r.max_state_change_cost,
                model)

    # ---- operations ----------------------------------------------------------------------

    def add(self, signature, *, camera: str, table_m=None, px=None, inside_out: bool | None = None,
            bunched: bool | None = None, flat: bool | None = None, seen_s: float | None = None,
            sock_id: int | None = None, mode: str | None = None,
            scale_calibrated: bool | None = None) -> Sighting:
        """Record a sighting of a sock: a new entry, or a re-sighting of an old one.

        Parameters
        ----------
        signature : (D,) float64, non-negative, finite (from ``sock_signature``); every sock in
            one inventory has the same D
        camera : camera name
        table_m : (x, y) metres in the table frame, or None
        px : (x, y) image pixels, or None
        inside_out, bunched, flat : state, None when unknown
        seen_s : UNIX time of the sighting (default: now)
        sock_id : the entry this sighting is known to be (skips recognition)
        mode : the sock's flat mode ("sideways", "heel_up", "heel_down"; the perception's
            ``mode``), "bunched" or None (unknown); kept with the signature for the matching
        scale_calibrated : was the image scale the signature was taken at calibrated (True) or
            estimated from the frame (False; the perception message's ``calibrated``); None:
            unknown, taken as calibrated
        """
        sig = validate_signatures(np.asarray(signature, dtype=np.float64).reshape(1, -1))[0]
        if not camera or not isinstance(camera, str):
            raise ValueError(f"camera must be a non-empty string, got {camera!r}")
        tm = _point(table_m, "table_m")
        pp = _point(px, "px")
        now = time.time() if seen_s is None else float(seen_s)
        if not math.isfinite(now):
            raise ValueError(f"seen_s must be finite, got {seen_s}")
        if mode not in FLAT_MODES + ("bunched", None):
            raise ValueError(f"mode must be one of {FLAT_MODES}, 'bunched' or None, got {mode!r}")
        pairable = inside_out is not True and bunched is not True and mode != "bunched"
        flat_mode = mode if mode in FLAT_MODES else None
        with self._write() as db:
            stored_len = self._meta("signature_len")
            if stored_len is None:
                db.execute("INSERT INTO meta VALUES ('signature_len', ?)", (str(len(sig)),))
            elif int(stored_len) != len(sig):
                raise ValueError(f"signature must have length {stored_len} (this inventory's), "
                                 f"got {len(sig)}")
            rule = "new"
            target = None
            if sock_id is not None:
                row = db.execute("SELECT id FROM socks WHERE id = ? AND removed = 0",
                                 (int(sock_id),)).fetchone()
                if row is None:
                    raise ValueError(f"sock_id {sock_id} is not in the inventory")
                target, rule = int(sock_id), "sock_id"
            else:
                stale = self._gone_since(db, camera, tm, pp, now)
                if stale is not None:  # a look from before it left the table (a late frame)
                    return Sighting(stale, False, "gone")
                target, rule = self._recognise(db, sig, camera, tm, pp, now, inside_out, bunched,
                                               flat_mode, scale_calibrated)
            blob = sig.astype("<f8").tobytes()
            if target is None:
                cur = db.execute(
                    "INSERT INTO socks (signature, signature_len, signature_pairable, camera, "
                    "table_x_m, table_y_m, px_x, px_y, first_seen_s, last_seen_s, inside_out, "
                    "bunched, flat, signature_mode, scale_calibrated, session_id) "
                    "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (blob, len(sig), int(pairable), camera, *(tm or (None, None)),
                     *(pp or (None, None)), now, now, _int(inside_out), _int(bunched), _int(flat),
                     flat_mode, _int(scale_calibrated), self.session_id))
                return Sighting(int(cur.lastrowid), True, "new")
            old_pairable = db.execute("SELECT signature_pairable FROM socks WHERE id = ?",
                                      (target,)).fetchone()[0]
            if pairable or not old_pairable:
                db.execute("UPDATE socks SET signature = ?, signature_pairable = ?, "
                           "signature_mode = ?, scale_calibrated = ? WHERE id = ?",
                           (blob, int(pairable), flat_mode, _int(scale_calibrated), target))
            db.execute(
                "UPDATE socks SET camera = ?, table_x_m = COALESCE(?, table_x_m), "
                "table_y_m = COALESCE(?, table_y_m), px_x = COALESCE(?, px_x), "
                "px_y = COALESCE(?, px_y), last_seen_s = MAX(last_seen_s, ?), "
                "n_sightings = n_sightings + 1, inside_out = COALESCE(?, inside_out), "
                "bunched = COALESCE(?, bunched), flat = COALESCE(?, flat), "
                "session_id = COALESCE(?, session_id) WHERE id = ?",
                (camera, *(tm or (None, None)), *(pp or (None, None)), now, _int(inside_out),
                 _int(bunched), _int(flat), self.session_id, target))
            return Sighting(target, False, rule)

    def _near(self, camera, tm, pp, cam, tx, ty, px, py) -> float | None:
        """How far an entry lies from a sighting, as a fraction of the resight radius (table
        metres, else pixels of the same camera); None when outside it or not comparable."""
        if tm is not None and tx is not None:
            d = math.hypot(tm[0] - tx, tm[1] - ty) / self.resight.radius_m
        elif pp is not None and px is not None and cam == camera:
            d = math.hypot(pp[0] - px, pp[1] - py) / self.resight.radius_px
        else:
            return None
        return d if d <= 1.0 else None

    def _nearest(self, db, where: str, args: tuple, camera, tm, pp) -> int | None:
        rows = db.execute("SELECT id, camera, table_x_m, table_y_m, px_x, px_y FROM socks WHERE "
                          + where, args).fetchall()
        scored = [(d, sid) for sid, cam, tx, ty, x, y in rows
                  if (d := self._near(camera, tm, pp, cam, tx, ty, x, y)) is not None]
        return min(scored)[1] if scored else None

    def find(self, *, camera: str, table_m=None, px=None) -> int | None:
        """The entry (on the table, not gone) nearest to a place within the resight radius, or None."""
        tm, pp = _point(table_m, "table_m"), _point(px, "px")
        with self._lock:
            return self._nearest(self._db, "removed = 0", (), camera, tm, pp)

    def _gone_since(self, db, camera, tm, pp, now) -> int | None:
        """A sock that left the table after ``now`` at this place (the sighting predates it)."""
        return self._nearest(db, "removed = 1 AND gone_s >= ?", (now,), camera, tm, pp)

    def _recognise(self, db, sig, camera, tm, pp, now, inside_out, bunched, mode, scale):
        rows = db.execute(
            "SELECT id, signature, signature_len, signature_pairable, camera, table_x_m, "
            "table_y_m, px_x, px_y, inside_out, bunched, signature_mode, scale_calibrated "
            "FROM socks WHERE removed = 0 AND mate_id IS NULL AND last_seen_s >= ?",
            (now - self.resight.window_s,)).fetchall()
        near = [(sid, np.frombuffer(blob, dtype="<f8", count=n), io, bu, md, sc)
                for sid, blob, n, pairable, cam, tx, ty, px, py, io, bu, md, sc in rows
                if self._near(camera, tm, pp, cam, tx, ty, px, py) is not None]
        if not near:
            return None, "new"
        max_cost, max_change_cost, model = self._resight_costs()
        full = model is not None and len(sig) == default_layout().length
        best, best_cost = None, math.inf
        costs = []
        for sid, old, io, bu, md, sc in near:
            if full:
                same_mode = mode is not None and md == mode
                w = model["cue_weights" if same_mode else "cross_mode_cue_weights"]
                if scale is False or sc == 0:
                    w = without_scale_cues(w)
                c = float(signature_costs(sig, old[None, :], cue_weights=w)[0])
                colour = float(signature_costs(sig, old[None, :], cue_weights=only_cues(
                    model["cross_mode_cue_weights"], COLOUR_CUES))[0])
            else:
                c = colour = float(signature_costs(sig, old[None, :])[0])
            costs.append(colour)
            if c <= max_cost and c < best_cost:
                best, best_cost = sid, c
        if best is not None:
            return int(best), "appearance"
        changed = [sid for (sid, _, io, bu, _, _), colour in zip(near, costs)
                   if ((inside_out is not None and io is not None and bool(io) != inside_out)
                       or (bunched is not None and bu is not None and bool(bu) != bunched))
                   and colour <= max_change_cost]
        if len(near) == 1 and len(changed) == 1:
            return int(changed[0]), "state_change"
        return None, "new"

    def match(self, *, method: str = "optimal", stray_cost: float | None = None,
              cue_weights: dict | None = None, matched_s: float | None = None,
              cross_mode_weights: dict | None = None) -> list[PairRecord]:
        """Pair the waiting socks (from this load and earlier ones); returns the new pairs.

        Only socks whose stored signature was taken flat and rightside-out take part. Pairs
        costing more than ``stray_cost`` are not made: those socks keep waiting.
        ``stray_cost``/``cue_weights`` None: the learned values (``daemon/models/pairing.json``),
        with its cross-mode weights for socks whose stored signatures were taken in different
        (or unknown) flat modes; ``cross_mode_weights`` gives those with explicit weights.
        """
        intercept = None
        if stray_cost is None or cue_weights is None:
            model = load_pairing_model()
            stray_cost = model["stray_cost"] if stray_cost is None else stray_cost
            if cue_weights is None:
                # the learned weights come with their calibrated mate probability
                cue_weights = model["cue_weights"]
                cross_mode_weights = model.get("cross_mode_cue_weights")
                intercept = model.get("confidence_intercept")
        when = time.time() if matched_s is None else float(matched_s)
        with self._write() as db:
            rows = db.execute("SELECT id, signature, signature_len, signature_mode, "
                              "scale_calibrated FROM socks "
                              "WHERE removed = 0 AND mate_id IS NULL AND signature_pairable = 1 "
                              "ORDER BY id").fetchall()
            if len(rows) < 2:
                return []
            ids = [r[0] for r in rows]
            sigs = np.stack([np.frombuffer(r[1], dtype="<f8", count=r[2]) for r in rows])
            layout = None
            if sigs.shape[1] == default_layout().length:
                layout = default_layout()
            cross = cross_mode_weights if layout is not None else None
            if layout is not None and any(r[4] == 0 for r in rows):
                # a scale estimated frame by frame: the scale cues compare nothing
                cue_weights = without_scale_cues(cue_weights)
                cross = None if cross is None else without_scale_cues(cross)
            m = match_socks(sigs, method=method, stray_cost=stray_cost,
                            cue_weights=cue_weights if layout is not None else None, layout=layout,
                            confidence_intercept=intercept if layout is not None else None,
                            modes=[r[3] for r in rows] if cross is not None else None,
                            cross_mode_weights=cross)
            out = []
            for p in m.pairs:
                a, b = sorted((ids[p.i], ids[p.j]))
                for x, y in ((a, b), (b, a)):
                    db.execute("UPDATE socks SET mate_id = ?, pair_cost = ?, pair_confidence = ?, "
                               "matched_s = ? WHERE id = ?", (y, p.cost, p.confidence, when, x))
                out.append(PairRecord(a, b, p.cost, p.confidence, when))
            return out

    def matches(self) -> list[PairRecord]:
        """All matched pairs, oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, mate_id, pair_cost, pair_confidence, matched_s FROM socks "
                "WHERE removed = 0 AND mate_id IS NOT NULL AND id < mate_id "
                "ORDER BY matched_s, id").fetchall()
        return [PairRecord(a, b, c, f, t) for a, b, c, f, t in rows]

    def list_socks(self, *, waiting_only: bool = False, include_gone: bool = False) -> list[SockRecord]:
        """Every entry on the table, by id; ``waiting_only``: those without a mate;
        ``include_gone``: the ones that left (binned, removed) too."""
        q = "SELECT * FROM socks WHERE " + ("1" if include_gone else "removed = 0")
        if waiting_only:
            q += " AND mate_id IS NULL"
        with self._lock:
            rows = self._db.execute(q + " ORDER BY id").fetchall()
        return [self._record(r) for r in rows]

    def get(self, sock_id: int) -> SockRecord:
        """One entry; KeyError when absent or removed."""
        with self._lock:
            row = self._db.execute("SELECT * FROM socks WHERE id = ? AND removed = 0",
                                   (int(sock_id),)).fetchone()
        if row is None:
            raise KeyError(f"sock {sock_id} is not in the inventory")
        return self._record(row)

    def remove(self, sock_id: int) -> None:
        """Remove one sock (it left the table unpaired); its mate, if any, waits again."""
        self.mark_gone([sock_id], reason="removed")

    def mark_gone(self, sock_ids, *, reason: str, gone_s: float | None = None) -> None:
        """Mark socks as having left the table (``reason`` e.g. "binned"); they stay in the file
        with the time and reason but are no longer listed, matched or re-sighted. A mate that is
        not among them waits again; two mates that go together keep their pair.

        Raises KeyError naming an id that is not on the table (nothing is changed then).
        """
        ids = [int(i) for i in sock_ids]
        if not reason:
            raise ValueError("reason must be a non-empty string")
        now = time.time() if gone_s is None else float(gone_s)
        with self._write() as db:
            for sid in ids:
                row = db.execute("SELECT mate_id FROM socks WHERE id = ? AND removed = 0", (sid,)).fetchone()
                if row is None:
                    raise KeyError(f"sock {sid} is not in the inventory")
                if row[0] is not None and row[0] not in ids:
                    db.execute("UPDATE socks SET mate_id = NULL, pair_cost = NULL, "
                               "pair_confidence = NULL, matched_s = NULL WHERE id = ?", (row[0],))
                    db.execute("UPDATE socks SET mate_id = NULL WHERE id = ?", (sid,))
                db.execute("UPDATE socks SET removed = 1, gone_s = ?, gone_reason = ? WHERE id = ?",
                           (now, reason, sid))

    def clear(self) -> int:
        """Forget every sock (the signature length too); returns how many were removed."""
        with self._write() as db:
            n = db.execute("SELECT COUNT(*) FROM socks").fetchone()[0]
            db.execute("DELETE FROM socks")
            db.execute("DELETE FROM meta WHERE key = 'signature_len'")
            return int(n)

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM socks WHERE removed = 0").fetchone()[0])


class _Tx:
    """``with`` block running one BEGIN IMMEDIATE ... COMMIT (ROLLBACK on error) under a lock."""

    def __init__(self, db, lock):
        self.db = db
        self.lock = lock

    def __enter__(self):
        self.lock.acquire()
        try:
            self.db.execute("BEGIN IMMEDIATE")
        except BaseException:
            self.lock.release()
            raise
        return self.db

    def __exit__(self, exc_type, exc, tb):
        try:
            self.db.execute("ROLLBACK" if exc_type else "COMMIT")
        finally:
            self.lock.release()
        return False


def _point(p, name):
    if p is None:
        return None
    a = np.asarray(p, dtype=np.float64).ravel()
    if a.size < 2 or not np.isfinite(a[:2]).all():
        raise ValueError(f"{name} must be a finite (x, y) pair, got {p!r}")
    return float(a[0]), float(a[1])


def _int(v):
    return None if v is None else int(bool(v))
