"""Scenarios: which socks lie on the table in which state, the camera, the rules, the executive's
limits. Loaded from TOML (``sockd sim --scenario FILE.toml``) or the embedded default.

Format (every table and key optional; unknown keys are refused, naming the key)::

    [scenario]
    name = "default"
    seed = 0                  # socks, their states, their poses, the noise
    pairs = 6
    strays = 1
    inside_out_share = 0.35   # share of socks that start inside-out (rounded, at least one if > 0)
    bunched_share = 0.25      # share that start bunched

    [camera]                  # the overhead camera (defaults: schemas/camera.py)
    width_px = 2560
    height_px = 1920
    focal_px = 2000.0
    height_m = 1.0
    noise_sigma = 2.0
    rate_hz = 0.2             # re-sends per second of the current frame while looking

    [rules]                   # outcome tolerances (sim/cell/rules.py)
    opening_tolerance_m = 0.035
    place_tolerance_m = 0.05

    [executive]
    max_actions = 60          # primitives tried before giving up
    max_attempts_per_sock = 4 # tries of one primitive at one place on the table
    perception_timeout_s = 180.0
    request_timeout_s = 30.0

    [[socks]]                 # optional, one per sock in order (mates are 0-1, 2-3, ...; strays last)
    mode = "bunched"          # sideways | heel_up | heel_down | bunched
    inside_out = true
    xy_m = [0.1, 0.2]         # optional pose (else random, non-overlapping)
    yaw_rad = 0.5
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from schemas import camera as camera_defaults
from sim.cell.rules import FLAT_MODES, Rules, Table, make_layout

MODES = (*FLAT_MODES, "bunched")
#: socks are scattered this far inside the camera's view
VIEW_MARGIN_M = 0.04


@dataclass(frozen=True)
class SockSetup:
    mode: str
    inside_out: bool
    xy_m: tuple[float, float] | None = None
    yaw_rad: float | None = None


@dataclass(frozen=True)
class Scenario:
    name: str = "default"
    seed: int = 0
    pairs: int = 6
    strays: int = 1
    inside_out_share: float = 0.35
    bunched_share: float = 0.25
    width_px: int = camera_defaults.TOP_WIDTH_PX
    height_px: int = camera_defaults.TOP_HEIGHT_PX
    focal_px: float = camera_defaults.TOP_FOCAL_PX
    height_m: float = camera_defaults.TOP_HEIGHT_M
    noise_sigma: float = 2.0
    rate_hz: float = 0.2
    opening_tolerance_m: float = Rules.opening_tolerance_m
    place_tolerance_m: float = Rules.place_tolerance_m
    max_actions: int = 60
    max_attempts_per_sock: int = 4
    perception_timeout_s: float = 180.0
    request_timeout_s: float = 30.0
    socks: tuple[SockSetup, ...] = field(default_factory=tuple)

    @property
    def n_socks(self) -> int:
        return 2 * self.pairs + self.strays

    def camera_spec(self):
        from sim.cell.bullet import CameraSpec  # pybullet-free import of the dataclass module is fine

        return CameraSpec(width_px=self.width_px, height_px=self.height_px, focal_px=self.focal_px,
                          height_m=self.height_m, noise_sigma=self.noise_sigma)

    def rules(self) -> Rules:
        return Rules(opening_tolerance_m=self.opening_tolerance_m,
                     place_tolerance_m=self.place_tolerance_m)

    def view_bounds_m(self) -> tuple[tuple[float, float], tuple[float, float]]:
        hx = self.width_px / 2 / self.focal_px * self.height_m - VIEW_MARGIN_M
        hy = self.height_px / 2 / self.focal_px * self.height_m - VIEW_MARGIN_M
        return (-hx, hx), (-hy, hy)


_SECTIONS = {
    "scenario": ("name", "seed", "pairs", "strays", "inside_out_share", "bunched_share"),
    "camera": ("width_px", "height_px", "focal_px", "height_m", "noise_sigma", "rate_hz"),
    "rules": ("opening_tolerance_m", "place_tolerance_m"),
    "executive": ("max_actions", "max_attempts_per_sock", "perception_timeout_s", "request_timeout_s"),
}


def _typed(key: str, value, default):
    if isinstance(default, bool) or isinstance(value, bool):
        raise ValueError(f"{key}: expected a number or string, got {value!r}")
    if isinstance(default, int):
        if not isinstance(value, int):
            raise ValueError(f"{key}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"{key}: expected a string, got {value!r}")
    return value


def parse_scenario(mapping: dict) -> Scenario:
    """A :class:`Scenario` from a TOML-shaped mapping; refuses unknown keys and bad values."""
    base = Scenario()
    values = {}
    for section, table in mapping.items():
        if section == "socks":
            continue
        if section not in _SECTIONS:
            raise ValueError(f"unknown scenario table [{section}]; known: {sorted(_SECTIONS) + ['socks']}")
        if not isinstance(table, dict):
            raise ValueError(f"[{section}] must be a table, got {type(table).__name__}")
        for key, value in table.items():
            if key not in _SECTIONS[section]:
                raise ValueError(f"{section}.{key}: unknown key; known: {list(_SECTIONS[section])}")
            values[key] = _typed(f"{section}.{key}", value, getattr(base, key))
    socks = []
    for i, entry in enumerate(mapping.get("socks", [])):
        if not isinstance(entry, dict):
            raise ValueError(f"socks[{i}] must be a table")
        unknown = set(entry) - {"mode", "inside_out", "xy_m", "yaw_rad"}
        if unknown:
            raise ValueError(f"socks[{i}].{sorted(unknown)[0]}: unknown key; known: mode, inside_out, "
                             "xy_m, yaw_rad")
        mode = entry.get("mode", "sideways")
        if mode not in MODES:
            raise ValueError(f"socks[{i}].mode: expected one of {MODES}, got {mode!r}")
        inv = entry.get("inside_out", False)
        if not isinstance(inv, bool):
            raise ValueError(f"socks[{i}].inside_out: expected true or false, got {inv!r}")
        xy = entry.get("xy_m")
        if xy is not None and (not isinstance(xy, list) or len(xy) != 2
                               or not all(isinstance(v, (int, float)) for v in xy)):
            raise ValueError(f"socks[{i}].xy_m: expected 2 numbers, got {xy!r}")
        yaw = entry.get("yaw_rad")
        if yaw is not None and not isinstance(yaw, (int, float)):
            raise ValueError(f"socks[{i}].yaw_rad: expected a number, got {yaw!r}")
        socks.append(SockSetup(mode=mode, inside_out=inv,
                               xy_m=None if xy is None else (float(xy[0]), float(xy[1])),
                               yaw_rad=None if yaw is None else float(yaw)))
    scenario = replace(base, **values, socks=tuple(socks))
    _check(scenario)
    return scenario


def _check(s: Scenario) -> None:
    if s.pairs < 0 or s.strays < 0 or s.n_socks < 1:
        raise ValueError(f"scenario needs pairs >= 0, strays >= 0 and at least one sock, got "
                         f"{s.pairs} pairs, {s.strays} strays")
    for name in ("inside_out_share", "bunched_share"):
        if not 0.0 <= getattr(s, name) <= 1.0:
            raise ValueError(f"scenario.{name}: expected a share in [0, 1], got {getattr(s, name)}")
    if s.socks and len(s.socks) != s.n_socks:
        raise ValueError(f"[[socks]] lists {len(s.socks)} socks but pairs/strays make {s.n_socks}")
    if not s.rate_hz > 0:
        raise ValueError(f"camera.rate_hz: expected > 0, got {s.rate_hz}")
    for name in ("max_actions", "max_attempts_per_sock"):
        if getattr(s, name) < 1:
            raise ValueError(f"executive.{name}: expected >= 1, got {getattr(s, name)}")
    for name in ("perception_timeout_s", "request_timeout_s"):
        if not getattr(s, name) > 0:
            raise ValueError(f"executive.{name}: expected > 0, got {getattr(s, name)}")
    s.camera_spec()   # validates the camera numbers
    s.rules()


def load_scenario(path: str | Path | None = None, **overrides) -> Scenario:
    """The scenario in a TOML file (None: the embedded default), with keyword overrides."""
    scenario = Scenario() if path is None else parse_scenario(tomllib.loads(Path(path).read_text()))
    known = {f.name for f in fields(Scenario)}
    bad = set(overrides) - known
    if bad:
        raise ValueError(f"unknown scenario override(s) {sorted(bad)}")
    scenario = replace(scenario, **{k: v for k, v in overrides.items() if v is not None})
    _check(scenario)
    return scenario


def sock_states(scenario: Scenario, rng: np.random.Generator) -> tuple[list[str], list[bool]]:
    """Initial modes and inside-out flags: exact shares (rounded, at least one when the share is
    positive), flat socks in a random flat mode."""
    n = scenario.n_socks
    if scenario.socks:
        return [s.mode for s in scenario.socks], [s.inside_out for s in scenario.socks]

    def count(share):
        return 0 if share <= 0 else max(1, int(round(share * n)))

    modes = [str(m) for m in rng.choice(FLAT_MODES, size=n, p=[0.5, 0.25, 0.25])]
    for i in rng.permutation(n)[:count(scenario.bunched_share)]:
        modes[int(i)] = "bunched"
    inside = [False] * n
    for i in rng.permutation(n)[:count(scenario.inside_out_share)]:
        inside[int(i)] = True
    return modes, inside


def build_table(scenario: Scenario, *, looks) -> Table:
    """Draw the scenario's socks (``sim.world``) and scatter them in the camera's view."""
    from sim.world.specs import sample_sock_specs

    rng = np.random.default_rng(scenario.seed)
    specs = sample_sock_specs(scenario.n_socks, rng=rng, n_strays=scenario.strays)
    modes, inside = sock_states(scenario, rng)
    poses = None
    if scenario.socks and any(s.xy_m is not None for s in scenario.socks):
        poses = [None if s.xy_m is None else (s.xy_m, s.yaw_rad or 0.0) for s in scenario.socks]
    view_x, view_y = scenario.view_bounds_m()
    return make_layout(specs, modes=modes, inside_out=inside, looks=looks, view_x_m=view_x,
                       view_y_m=view_y, rng=rng, rules=scenario.rules(), poses=poses)
