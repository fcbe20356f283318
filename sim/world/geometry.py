"""Flattened sock geometry in the four canonical modes, and its placement in an image.

Three frames (all mm unless ``_px``):

* **material** ``(s, t)``: ``s`` along the tube from the opening (0) to the toe tip
  (``shape.total_length_mm``), ``t`` across it, ``t = +width/2`` on the instep (front) edge.
* **sock frame** (``x_mm, y_mm``, y down like an image): the flattened sock of one mode, origin at
  the centre of the opening edge with the leg along +x. Sideways: the foot bends towards +y about the
  inner (front) ankle corner, the heel bulges out on the -y side. Heel up / heel down: a straight
  tube along +x. Bunched: a straight tube whose first ``fold_mm`` are rolled back over it, so its
  visible part starts at ``x = fold_mm`` and the opening rim lies at ``x = 2 * fold_mm``.
* **image** ``(x_px, y_px)``: the sock frame deformed by a smooth field, reflected (y -> -y),
  rotated by ``rotation_rad`` (counter-clockwise as seen, the image's y pointing down), scaled by
  ``px_per_mm`` and translated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.world.specs import SockShape

from schemas.vocab import LANDMARK_NAMES, MODES  # noqa: F401  (re-exported by sim.world)


#: landmarks sit this far inside the sock's edge (so a gripper aiming at them lands on cloth)
LANDMARK_INSET_MM = 6.0
#: thickening of the rolled-over part of a bunched sock (two layers and the roll)
_ROLL_WIDEN = 1.07
_FOLD_CORNER_MM = 8.0


def check_mode(mode: str) -> str:
    """Return ``mode`` if it is one of ``MODES``, else raise ValueError."""
    if mode not in MODES:
        raise ValueError(f"unknown sock mode {mode!r}; use one of {MODES}")
    return mode


@dataclass(frozen=True)
class ModeLayout:
    """A sock shape laid flat in one mode (see module docstring for the frames)."""

    shape: SockShape
    mode: str
    fold_mm: float = 0.0
    heel_bulge_mm: float = 0.0
    #: bunched: relative widening of the rolled-over part (a tight roll is thick, a loose one flat)
    roll_widen: float = _ROLL_WIDEN
    #: bunched: darkening of the roll's crease (tight roll deep, loose roll shallow), in [0, 1]
    roll_shade: float = 0.25

    @property
    def bend_rad(self) -> float:
        """Angle the foot turns away from the leg's direction (sideways mode)."""
        return float(np.pi - self.shape.heel_angle_rad)

    @property
    def pivot_mm(self) -> np.ndarray:
        """Inner ankle corner about which the foot bends (sideways mode)."""
        return np.array([self.shape.leg_length_mm, self.shape.width_mm / 2])


def layout_mode(shape: SockShape, mode: str, *, bunched_inside_share: float = 0.5,
                bunched_looseness: float = 0.0) -> ModeLayout:
    """Lay ``shape`` flat in ``mode``.

    Parameters
    ----------
    shape : SockShape
    mode : one of ``MODES``.
    bunched_inside_share : for ``"bunched"``, the share of the visible length that is rolled over
        (shows the other face), in (0, 1).
    bunched_looseness : for ``"bunched"``, in [0, 1]: 0 a tight roll (thick, deep crease), 1 a
        loose fold that lies nearly as flat as the sock itself.
    """
    check_mode(mode)
    if not 0.0 < bunched_inside_share < 1.0:
        raise ValueError(f"bunched_inside_share must be in (0, 1), got {bunched_inside_share}")
    if not 0.0 <= bunched_looseness <= 1.0:
        raise ValueError(f"bunched_looseness must be in [0, 1], got {bunched_looseness}")
    if mode == "sideways":
        return ModeLayout(shape, mode, heel_bulge_mm=0.25 * shape.heel_size_mm)
    if mode in ("heel_up", "heel_down"):
        return ModeLayout(shape, mode, heel_bulge_mm=0.1 * shape.heel_size_mm)
    total = shape.total_length_mm
    fold = bunched_inside_share * total / (1.0 + bunched_inside_share)
    fold = float(np.clip(fold, shape.cuff_length_mm + 10.0, shape.leg_length_mm + shape.heel_size_mm))
    loose = float(bunched_looseness)
    return ModeLayout(shape, mode, fold_mm=fold, heel_bulge_mm=0.1 * shape.heel_size_mm,
                      roll_widen=1.0 + (_ROLL_WIDEN - 1.0) * (1.0 - 0.8 * loose),
                      roll_shade=0.25 * (1.0 - 0.7 * loose))


def _rounded_end(half_width, dist_from_end, radius):
    """Half-width of a band whose end has corners of ``radius`` (dist_from_end >= 0 inside)."""
    d = np.clip(dist_from_end, 0.0, None)
    corner = half_width - radius + np.sqrt(np.clip(radius**2 - (radius - d) ** 2, 0.0, None))
    return np.where(d < radius, np.minimum(corner, half_width), half_width)


def _tube_half_width(layout: ModeLayout, s):
    """Half-width of the straight tube at material ``s`` (heel bulge and rounded toe included)."""
    sh = layout.shape
    u = (s - sh.leg_length_mm) / sh.heel_size_mm
    bulge = np.where((u > 0) & (u < 1), np.sin(np.pi * np.clip(u, 0, 1)), 0.0) * layout.heel_bulge_mm
    hw = sh.width_mm / 2 + bulge
    return _rounded_end(hw, sh.total_length_mm - s, sh.toe_radius_mm)


@dataclass(frozen=True)
class MaterialCoords:
    """Per-point material coordinates: ``s``, ``t`` (mm), ``valid`` (on the sock), ``flipped``
    (the point shows the sock's other face: the rolled-over part of a bunched sock)."""

    s: np.ndarray
    t: np.ndarray
    valid: np.ndarray
    flipped: np.ndarray


def _as_float(a) -> np.ndarray:
    """float32 arrays stay float32 (fast raster work); anything else becomes float64."""
    a = np.asarray(a)
    return a if a.dtype in (np.float32, np.float64) else a.astype(np.float64)


def plane_to_material(layout: ModeLayout, x_mm: np.ndarray, y_mm: np.ndarray) -> MaterialCoords:
    """Map sock-frame points to material coordinates (vectorised).

    Parameters
    ----------
    layout : ModeLayout
    x_mm, y_mm : float arrays of one shape, sock-frame coordinates.

    Returns
    -------
    MaterialCoords with arrays of the same shape.
    """
    x = _as_float(x_mm)
    y = _as_float(y_mm)
    if x.shape != y.shape:
        raise ValueError(f"x_mm and y_mm need the same shape, got {x.shape} and {y.shape}")
    sh = layout.shape
    total = sh.total_length_mm
    flipped = np.zeros(x.shape, dtype=bool)
    if layout.mode in ("heel_up", "heel_down"):
        s, t = x, y
        valid = (s >= 0) & (s <= total) & (np.abs(t) <= _tube_half_width(layout, s))
        return MaterialCoords(s, t, valid, flipped)
    if layout.mode == "bunched":
        fold = layout.fold_mm
        rolled = x < 2 * fold
        s = np.where(rolled, 2 * fold - x, x)
        t = y
        hw = np.where(rolled, sh.width_mm / 2 * layout.roll_widen, _tube_half_width(layout, s))
        hw = np.where(rolled, _rounded_end(hw, x - fold, _FOLD_CORNER_MM), hw)
        valid = (x >= fold) & (x <= total) & (np.abs(t) <= hw)
        return MaterialCoords(s, t, valid, rolled)
    # sideways: leg for x <= L; heel sector about the inner ankle corner; foot rotated by the bend
    leg_len, heel_len, width = sh.leg_length_mm, sh.heel_size_mm, sh.width_mm
    bend = layout.bend_rad
    px, py = (float(v) for v in layout.pivot_mm)
    vx, vy = x - px, y - py
    c, sn = float(np.cos(bend)), float(np.sin(bend))
    fx = c * vx + sn * vy            # rotate back by the bend: foot frame
    fy = -sn * vx + c * vy
    phi = np.arctan2(vx, -vy)        # 0 along the leg's end edge, bend along the foot's start edge
    radius = np.hypot(vx, vy)
    in_leg = vx <= 0
    in_foot = (~in_leg) & (fx >= 0)
    in_heel = (~in_leg) & (~in_foot)
    s_leg, t_leg = x, y
    s_foot = leg_len + heel_len + fx
    t_foot = width / 2 + fy
    frac = np.clip(phi / bend, 0.0, 1.0)
    s_heel = leg_len + frac * heel_len
    t_heel = width / 2 - radius
    s = np.where(in_leg, s_leg, np.where(in_foot, s_foot, s_heel))
    t = np.where(in_leg, t_leg, np.where(in_foot, t_foot, t_heel))
    valid_leg = in_leg & (x >= 0) & (np.abs(y) <= width / 2)
    valid_foot = in_foot & (s_foot <= total) & (np.abs(t_foot) <= _tube_half_width(layout, np.maximum(s_foot, leg_len + heel_len)))
    # the heel sector also bulges out beyond the tube's width
    r_max = width + layout.heel_bulge_mm * np.sin(np.pi * frac)
    valid_heel = in_heel & (phi >= 0) & (phi <= bend) & (radius <= r_max)
    return MaterialCoords(s, t, valid_leg | valid_foot | valid_heel, flipped)


def material_to_plane(layout: ModeLayout, s_mm, t_mm, *, rolled: bool = False) -> np.ndarray:
    """Map material points to the sock frame, shape ``(N, 2)`` float64.

    ``rolled`` selects the rolled-over layer of a bunched sock (only valid for ``s < fold_mm``).
    Sideways points in the heel pocket are placed on its sector at radius ``width/2 - t``.
    """
    s = np.atleast_1d(np.asarray(s_mm, dtype=np.float64))
    t = np.atleast_1d(np.asarray(t_mm, dtype=np.float64))
    sh = layout.shape
    if layout.mode in ("heel_up", "heel_down"):
        return np.stack([s, t], axis=-1)
    if layout.mode == "bunched":
        x = np.where(rolled, 2 * layout.fold_mm - s, s)
        return np.stack([x, t], axis=-1)
    leg_len, heel_len, width = sh.leg_length_mm, sh.heel_size_mm, sh.width_mm
    bend = layout.bend_rad
    pivot = layout.pivot_mm
    c, sn = np.cos(bend), np.sin(bend)
    out = np.stack([s, t], axis=-1)
    in_heel = (s > leg_len) & (s < leg_len + heel_len)
    phi = (s - leg_len) / heel_len * bend
    r = width / 2 - t
    heel_pts = pivot + np.stack([r * np.sin(phi), -r * np.cos(phi)], axis=-1)
    fx = s - leg_len - heel_len
    fy = t - width / 2
    foot_pts = pivot + np.stack([c * fx - sn * fy, sn * fx + c * fy], axis=-1)
    out = np.where(in_heel[:, None], heel_pts, out)
    out = np.where((s >= leg_len + heel_len)[:, None], foot_pts, out)
    return out


def landmarks_mm(layout: ModeLayout) -> dict[str, dict]:
    """Landmarks in the sock frame: ``{name: {"mm": (x, y), "visible": bool}}``.

    Each lies ``LANDMARK_INSET_MM`` inside the edge: the opening on the middle of the opening edge
    (bunched: of the rolled-back opening rim), the heel at the outer heel corner (sideways) or the
    heel pocket's centre, the toe on the middle of the toe's tip.
    """
    sh = layout.shape
    inset = LANDMARK_INSET_MM
    total = sh.total_length_mm
    heel_centre_s = sh.leg_length_mm + sh.heel_size_mm / 2
    if layout.mode == "sideways":
        pivot = layout.pivot_mm
        half = layout.bend_rad / 2
        r = sh.width_mm + layout.heel_bulge_mm - inset
        heel = pivot + r * np.array([np.sin(half), -np.cos(half)])
        toe = material_to_plane(layout, [total - inset], [0.0])[0]
        pts = {"opening": (np.array([inset, 0.0]), True), "heel": (heel, True), "toe": (toe, True)}
    elif layout.mode in ("heel_up", "heel_down"):
        pts = {"opening": (np.array([inset, 0.0]), True),
               "heel": (np.array([heel_centre_s, 0.0]), layout.mode == "heel_up"),
               "toe": (np.array([total - inset, 0.0]), True)}
    else:
        fold = layout.fold_mm
        heel_visible = heel_centre_s > 2 * fold + sh.heel_size_mm / 4
        pts = {"opening": (np.array([2 * fold - inset, 0.0]), True),
               "heel": (np.array([max(heel_centre_s, fold + inset), 0.0]), bool(heel_visible)),
               "toe": (np.array([total - inset, 0.0]), True)}
    return {k: {"mm": (float(p[0]), float(p[1])), "visible": bool(v)} for k, (p, v) in pts.items()}


def frame_extent_mm(layout: ModeLayout) -> tuple[float, float, float, float]:
    """A box ``(x0, y0, x1, y1)`` in the sock frame that holds the whole sock."""
    sh = layout.shape
    total = sh.total_length_mm
    pad = sh.width_mm / 2 + layout.heel_bulge_mm + 2.0
    if layout.mode != "sideways":
        x0 = layout.fold_mm - 2.0 if layout.mode == "bunched" else -2.0
        pad_b = pad * (layout.roll_widen if layout.mode == "bunched" else 1.0) + 2.0
        return (x0, -pad_b, total + 2.0, pad_b)
    # sample the far corners of the bent foot and the heel sector
    foot_len = sh.foot_length_mm
    s = np.array([0, sh.leg_length_mm, sh.leg_length_mm + sh.heel_size_mm / 2,
                  sh.leg_length_mm + sh.heel_size_mm + foot_len, total])
    pts = np.concatenate([material_to_plane(layout, s, np.full(5, -sh.width_mm / 2 - layout.heel_bulge_mm)),
                          material_to_plane(layout, s, np.full(5, sh.width_mm / 2))])
    lo = pts.min(axis=0) - 4.0
    hi = pts.max(axis=0) + 4.0
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


@dataclass(frozen=True)
class SmoothDeformation:
    """A smooth displacement field ``d(p) = sum_k a_k sin(w_k . p + phase_k)`` in mm.

    ``amplitude_mm`` (K, 2), ``wavevector_per_mm`` (K, 2), ``phase_rad`` (K,). The identity has K = 0.
    """

    amplitude_mm: np.ndarray
    wavevector_per_mm: np.ndarray
    phase_rad: np.ndarray

    @classmethod
    def identity(cls) -> "SmoothDeformation":
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    @classmethod
    def random(cls, *, rng: np.random.Generator, amplitude_mm: float,
               wavelength_mm: tuple[float, float] = (180.0, 400.0), n_waves: int = 3) -> "SmoothDeformation":
        """Draw ``n_waves`` waves of random direction, wavelength in ``wavelength_mm`` and amplitude
        about ``amplitude_mm`` (total RMS displacement)."""
        if amplitude_mm < 0:
            raise ValueError(f"amplitude_mm must be >= 0, got {amplitude_mm}")
        if n_waves < 1:
            raise ValueError(f"n_waves must be >= 1, got {n_waves}")
        lam = rng.uniform(wavelength_mm[0], wavelength_mm[1], n_waves)
        direction = rng.uniform(0, 2 * np.pi, n_waves)
        k = (2 * np.pi / lam)[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=1)
        amp = rng.normal(0.0, amplitude_mm / np.sqrt(n_waves), (n_waves, 2))
        # keep the map invertible: total gradient well below 1
        grad = np.sum(np.linalg.norm(amp, axis=1) * np.linalg.norm(k, axis=1))
        if grad > 0.35:
            amp *= 0.35 / grad
        return cls(amp, k, rng.uniform(0, 2 * np.pi, n_waves))

    def displacement(self, x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx = np.zeros(np.shape(x_mm))
        dy = np.zeros(np.shape(x_mm))
        for (ax, ay), (kx, ky), ph in zip(self.amplitude_mm, self.wavevector_per_mm, self.phase_rad):
            wave = np.sin(kx * x_mm + ky * y_mm + ph)
            dx = dx + ax * wave
            dy = dy + ay * wave
        return dx, dy

    def forward(self, x_mm, y_mm):
        """Deformed position ``p + d(p)``."""
        dx, dy = self.displacement(x_mm, y_mm)
        return x_mm + dx, y_mm + dy

    def inverse(self, x_mm, y_mm, *, iterations: int = 3):
        """Undeformed position ``p`` with ``p + d(p) = q`` (fixed-point iteration)."""
        px, py = x_mm, y_mm
        for _ in range(iterations):
            dx, dy = self.displacement(px, py)
            px, py = x_mm - dx, y_mm - dy
        return px, py


@dataclass(frozen=True)
class SockPose:
    """Where a sock frame lands in an image: deformation, reflection, rotation, scale, origin."""

    px_per_mm: float
    rotation_rad: float = 0.0
    reflect: bool = False
    deformation: SmoothDeformation = SmoothDeformation.identity()
    origin_px: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not np.isfinite(self.px_per_mm) or self.px_per_mm <= 0:
            raise ValueError(f"px_per_mm must be > 0, got {self.px_per_mm}")

    def _matrix(self) -> np.ndarray:
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        # counter-clockwise as seen in an image whose y axis points down
        rot = np.array([[c, s], [-s, c]])
        flip = np.diag([1.0, -1.0]) if self.reflect else np.eye(2)
        return self.px_per_mm * rot @ flip

    def to_image(self, points_mm: np.ndarray) -> np.ndarray:
        """Sock-frame points ``(N, 2)`` mm -> image points ``(N, 2)`` px."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        x, y = self.deformation.forward(p[:, 0], p[:, 1])
        return np.stack([x, y], axis=1) @ self._matrix().T + np.asarray(self.origin_px)

    def to_frame(self, x_px: np.ndarray, y_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image pixel coordinates (arrays) -> undeformed sock-frame coordinates, mm."""
        inv = np.linalg.inv(self._matrix())
        qx = x_px - self.origin_px[0]
        qy = y_px - self.origin_px[1]
        fx = inv[0, 0] * qx + inv[0, 1] * qy
        fy = inv[1, 0] * qx + inv[1, 1] * qy
        return self.deformation.inverse(fx, fy)
