"""Scenes: rendered socks placed on a background, lit and photographed (noise, blur, JPEG)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import cv2
import numpy as np

from sim.world import labels as L
from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty
from sim.world.render import RenderedSock
from sim.world.shading import (BACKGROUND_KINDS, CLASSIC_BACKGROUNDS, CLASSIC_LOOKS, WorldLooks,
                                 lamp_glare, light_relief, oblique_homography, phone_processing,
                                 sample_key_light, smooth_noise)
from sim.world.specs import as_generator, pairing_key

#: the classic world's backgrounds; every kind the composer draws is ``BACKGROUND_KINDS``
BACKGROUNDS = CLASSIC_BACKGROUNDS
GT_FORMAT = "sockd-world-gt/1"
#: colours of the new grounds, RGB in [0, 1] (one drawn per background, then jittered)
_SHEET_COLOURS = {"grey_sheet": ((0.62, 0.62, 0.63), (0.80, 0.80, 0.80)),
                  "white_sheet": ((0.86, 0.87, 0.89), (0.95, 0.95, 0.95))}
_STONE_BASES = ((0.86, 0.80, 0.68), (0.90, 0.88, 0.84), (0.80, 0.78, 0.74), (0.88, 0.82, 0.74))
_WOOD_BASES = ((0.62, 0.44, 0.28), (0.74, 0.58, 0.40), (0.45, 0.30, 0.18), (0.82, 0.70, 0.52))
_CARPET_BASES = ((0.45, 0.45, 0.46), (0.62, 0.56, 0.48), (0.35, 0.38, 0.45), (0.50, 0.40, 0.33))
_PRINT_COLOURS = ((0.80, 0.35, 0.35), (0.30, 0.45, 0.75), (0.90, 0.75, 0.30), (0.40, 0.65, 0.45),
                  (0.55, 0.40, 0.65), (0.35, 0.35, 0.38))


def _threads(rng: np.random.Generator, n: int, pitch_px: float) -> np.ndarray:
    """Per-pixel value of a row (or column) of woven threads: random shade per thread + its round profile."""
    idx = np.arange(n) / pitch_px
    shade = rng.normal(0.0, 1.0, int(idx[-1]) + 2).astype(np.float32)
    return shade[idx.astype(np.int64)] * 0.5 + np.cos(2 * np.pi * idx).astype(np.float32) * 0.5


def background_image(kind: str, *, size_wh: tuple[int, int], px_per_mm: float,
                     rng: np.random.Generator | int) -> np.ndarray:
    """A background's colour, (H, W, 3) float32 RGB in [0, 1] before lighting: one of
    ``BACKGROUND_KINDS`` (see :func:`background_layers`)."""
    return background_layers(kind, size_wh=size_wh, px_per_mm=px_per_mm, rng=rng)[0]


def background_layers(kind: str, *, size_wh: tuple[int, int], px_per_mm: float,
                      rng: np.random.Generator | int,
                      relief: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A background: colour, height and gloss.

    Kinds: ``"green_cloth"`` (the paper's tablecloth), ``"grey_sheet"`` and ``"white_sheet"`` (bed
    sheets: weave, mottling, folds), ``"printed_sheet"`` (a sheet with a print of pale blotches,
    dots or checks), ``"light_floor"`` (pale marble with veins), ``"stone"`` (limestone: mottled
    patches, thin cracks; glossy), ``"wood"`` (boards with grain), ``"carpet"`` (fibres).

    Parameters
    ----------
    kind : one of ``BACKGROUND_KINDS``.
    size_wh : (width, height) px; px_per_mm : scale (weave, grain and folds are sized in mm).
    rng : numpy Generator or int seed.
    relief : the sheets' folds are heights (lit by the scene) instead of painted shading; the
        classic kinds are otherwise drawn exactly as without it.

    Returns
    -------
    albedo : (H, W, 3) float32 in [0, 1]; height_mm : (H, W) float32 mm (0 for flat grounds);
    gloss : (H, W) float32 in [0, 1] (lamp glare shows where it is high).
    """
    if kind not in BACKGROUND_KINDS:
        raise ValueError(f"unknown background {kind!r}; use one of {BACKGROUND_KINDS}")
    rng = as_generator(rng)
    w, h = size_wh
    height = np.zeros((h, w), np.float32)
    gloss = 0.0
    if kind in ("green_cloth", "grey_sheet"):
        if kind == "green_cloth":
            base = np.array([0.16, 0.42, 0.22]) + rng.normal(0, 0.03, 3)
            weave_amp, mottle_amp, wrinkle_amp, pitch_mm = 0.06, 0.025, 0.05, 0.7
        else:
            base = np.full(3, rng.uniform(0.62, 0.80)) + rng.normal(0, 0.015, 3)   # light, as the real sheet
            weave_amp, mottle_amp, wrinkle_amp, pitch_mm = 0.04, 0.03, 0.12, 0.5
        pitch = max(pitch_mm * px_per_mm, 1.5)
        weave = _threads(rng, h, pitch)[:, None] + _threads(rng, w, pitch)[None, :]
        lum = 1.0 + weave_amp * weave + mottle_amp * smooth_noise(rng, size_wh, 10)
        # creases: a few long folds (ridges of light and shade), as heights where the scene lights them
        folds = smooth_noise(rng, size_wh, 5)
        if relief:
            height = _FOLD_HEIGHT_MM * wrinkle_amp / 0.12 * np.sin(3.0 * folds)
        else:
            lum = lum + wrinkle_amp * np.sin(3.0 * folds)
        img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    elif kind == "light_floor":
        base = np.array([0.86, 0.84, 0.80]) + rng.normal(0, 0.02, 3)
        turb = smooth_noise(rng, size_wh, 6) + 0.5 * smooth_noise(rng, size_wh, 14) + 0.25 * smooth_noise(rng, size_wh, 40)
        a = rng.uniform(0, np.pi)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        phase = (xx * np.cos(a) + yy * np.sin(a)) / (90.0 * px_per_mm) * 2 * np.pi + 2.5 * turb
        vein = np.exp(-np.abs(np.sin(phase)) * 12.0)
        lum = 1.0 - 0.18 * vein + 0.03 * turb + 0.015 * rng.normal(0, 1, (h, w)).astype(np.float32)
        img = lum[:, :, None] * base[None, None, :].astype(np.float32)
        gloss = 1.0
    elif kind in ("white_sheet", "printed_sheet"):
        img, height = _sheet(kind, rng, size_wh, px_per_mm)
    elif kind == "stone":
        img = _stone(rng, size_wh, px_per_mm)
        gloss = 1.0
    elif kind == "wood":
        img = _wood(rng, size_wh, px_per_mm)
        gloss = 0.5
    else:
        img, height = _carpet(rng, size_wh, px_per_mm)
    gloss_map = np.full((h, w), gloss, np.float32)
    return np.clip(img, 0.0, 1.0).astype(np.float32), height.astype(np.float32), gloss_map


#: peak height of a sheet's folds, mm
_FOLD_HEIGHT_MM = 6.0


def _cells(size_wh: tuple[int, int], px_per_mm: float, wavelength_mm: float) -> float:
    """Noise cells across the width for features ``wavelength_mm`` apart."""
    return max(2.0, size_wh[0] / px_per_mm / wavelength_mm)


def _sheet(kind: str, rng: np.random.Generator, size_wh: tuple[int, int], ppm: float):
    """A white or printed bed sheet: weave, mottling, folds and sharp creases (as heights)."""
    w, h = size_wh
    lo, hi = _SHEET_COLOURS["white_sheet" if kind == "white_sheet" or rng.random() < 0.5 else "grey_sheet"]
    base = np.asarray(lo) + rng.uniform() * (np.asarray(hi) - np.asarray(lo)) + rng.normal(0, 0.01, 3)
    pitch = 0.4 * ppm
    weave = _threads(rng, h, max(pitch, 1.5))[:, None] + _threads(rng, w, max(pitch, 1.5))[None, :]
    # threads finer than the pixels average out (a phone photo of a sheet shows no weave)
    weave_amp = 0.035 * float(np.clip((pitch - 1.0) / 2.0, 0.0, 1.0))
    lum = 1.0 + weave_amp * weave + 0.03 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 40.0))
    img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    if kind == "printed_sheet":
        img = _print(rng, img, size_wh, ppm)
    folds = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 220.0))
    crease_field = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 90.0))
    # creases: ridges where a field crosses 0, fading in and out along their length
    creases = np.exp(-np.abs(crease_field) / 0.15) * np.clip(
        smooth_noise(rng, size_wh, _cells(size_wh, ppm, 150.0)) + 0.3, 0.0, 1.0)
    height = _FOLD_HEIGHT_MM * rng.uniform(0.4, 1.0) * np.sin(2.5 * folds) + 2.0 * creases
    return img, height


def _print(rng: np.random.Generator, img: np.ndarray, size_wh: tuple[int, int], ppm: float) -> np.ndarray:
    """A printed fabric: pale washed blotches, polka dots or a check, over the sheet's colour."""
    w, h = size_wh
    style = int(rng.integers(3))
    colour = np.asarray(_PRINT_COLOURS[int(rng.integers(len(_PRINT_COLOURS)))], np.float32)
    if style == 0:                # pale blotches (the real grey sheet's print)
        field = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 25.0)) \
            + 0.5 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 8.0))
        cover = np.clip((field - 0.3) / 0.4, 0.0, 1.0) * 0.6
        colour = np.minimum(img.mean(axis=(0, 1)) + 0.12, 1.0).astype(np.float32)
    else:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32) / np.float32(ppm)
        period = rng.uniform(12.0, 40.0)
        if style == 1:            # polka dots
            row = np.floor(yy / period)
            xs = xx + (row % 2) * period / 2
            d = np.hypot(xs - (np.floor(xs / period) + 0.5) * period, yy - (row + 0.5) * period)
            cover = np.clip((period * rng.uniform(0.15, 0.3) - d) / 0.6, 0.0, 1.0)
        else:                     # a check of two stripe sets
            bx = ((xx % period) < period * 0.3).astype(np.float32)
            by = ((yy % period) < period * 0.3).astype(np.float32)
            cover = 0.45 * bx + 0.45 * by
    return img * (1.0 - cover[:, :, None]) + colour[None, None, :] * cover[:, :, None] * \
        (img / np.maximum(img.mean(axis=2, keepdims=True), 1e-3))


def _stone(rng: np.random.Generator, size_wh: tuple[int, int], ppm: float) -> np.ndarray:
    """Polished limestone: a light unsaturated base, darker mottled patches, thin dark cracks."""
    w, h = size_wh
    base = np.asarray(_STONE_BASES[int(rng.integers(len(_STONE_BASES)))]) + rng.normal(0, 0.02, 3)
    mottle = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 60.0)) \
        + 0.6 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 20.0)) \
        + 0.3 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 6.0))
    patches = np.clip((mottle - 0.5) / 1.0, 0.0, 1.0)
    # thin cracks where a field crosses 0 (stretched along the stone's bedding, so they run long
    # rather than in loops), broken into pieces along their length
    cx, cy = _cells(size_wh, ppm, 250.0), _cells(size_wh, ppm, 60.0) * h / w
    grid = rng.normal(0.0, 1.0, (max(2, int(cy)), max(2, int(cx)))).astype(np.float32)
    bedding = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    if rng.random() < 0.5:
        bedding = cv2.resize(cv2.resize(grid.T.copy(), (h, w), interpolation=cv2.INTER_CUBIC).T.copy(), (w, h))
    crack_field = bedding + 0.12 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 10.0))
    pieces = np.clip(2.0 * smooth_noise(rng, size_wh, _cells(size_wh, ppm, 30.0)), 0.0, 1.0)
    cracks = np.exp(-np.abs(crack_field) / 0.015) * pieces
    speck = rng.normal(0.0, 1.0, (h, w)).astype(np.float32)
    lum = 1.0 + 0.025 * mottle - 0.25 * cracks + 0.012 * speck
    tan = np.array([0.80, 0.70, 0.54], np.float32)      # the iron-stained patches
    img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    mix = (0.5 * patches)[:, :, None]
    return img * (1.0 - mix) + mix * tan[None, None, :] * lum[:, :, None]


def _wood(rng: np.random.Generator, size_wh: tuple[int, int], ppm: float) -> np.ndarray:
    """A wooden table or floor: boards along one axis, each with its tone and grain."""
    w, h = size_wh
    base = np.asarray(_WOOD_BASES[int(rng.integers(len(_WOOD_BASES)))]) * rng.uniform(0.9, 1.1)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32) / np.float32(ppm)
    a = rng.choice([0.0, np.pi / 2]) + rng.normal(0, 0.05)
    along = xx * np.cos(a) + yy * np.sin(a)
    across = -xx * np.sin(a) + yy * np.cos(a)
    board_mm = rng.uniform(80.0, 180.0)
    board = np.floor(across / board_mm)
    tone = 1.0 + 0.12 * np.sin(board * 12.9898 + rng.uniform(0, 6.28)).astype(np.float32)
    turb = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 80.0))
    grain = np.sin(2 * np.pi * (across / rng.uniform(2.0, 5.0) + 1.5 * turb + board * 0.37))
    fine = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 3.0))
    seam = np.clip(1.0 - np.abs(across - (board + 0.5) * board_mm - board_mm / 2) / 0.8, 0.0, 1.0)
    lum = tone * (1.0 + 0.08 * grain + 0.03 * fine + 0.04 * np.sin(along / 300.0 + turb)) - 0.35 * seam
    return lum[:, :, None] * base[None, None, :].astype(np.float32)


def _carpet(rng: np.random.Generator, size_wh: tuple[int, int], ppm: float):
    """A carpet: a two-tone mix of fibre tufts (as small heights) over a slow mottle."""
    w, h = size_wh
    base = np.asarray(_CARPET_BASES[int(rng.integers(len(_CARPET_BASES)))]) + rng.normal(0, 0.02, 3)
    tufts = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 2.5))
    fibre = rng.normal(0.0, 1.0, (h, w)).astype(np.float32)
    mottle = smooth_noise(rng, size_wh, _cells(size_wh, ppm, 50.0))
    lum = 1.0 + 0.10 * tufts + 0.06 * fibre + 0.04 * mottle
    img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    return img, 0.8 * tufts


@dataclass
class Scene:
    """A composed image and its ground truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8, the image as stored (after JPEG compression).
    jpeg : bytes, the JPEG file.
    instances : (H, W) uint8, 0 background, k = the k-th sock of ``ground_truth["socks"]`` (1-based).
    labels : (H, W) uint8 micro-texture labels; side : (H, W) uint8 visible face (``sim.world.labels``).
    ground_truth : dict, the JSON ground truth (see ``docs/world.md``), file names not yet set.
    """

    rgb: np.ndarray
    jpeg: bytes
    instances: np.ndarray
    labels: np.ndarray
    side: np.ndarray
    ground_truth: dict = field(default_factory=dict)


def rotation_that_fits(outline_mm: np.ndarray, *, px_per_mm: float, size_wh: tuple[int, int],
                       rng: np.random.Generator, rotation_range_rad: tuple[float, float],
                       margin_px: float, tries: int = 40) -> float:
    """An in-plane rotation (drawn from ``rotation_range_rad``) at which the sock's rigid outline fits
    inside the image with ``margin_px`` to spare; if none is drawn in ``tries``, the best of a sweep.

    Raises ValueError when the sock does not fit at any rotation.
    """
    w, h = size_wh
    pts = np.asarray(outline_mm, dtype=np.float64) * px_per_mm

    def extent(theta: float) -> tuple[float, float]:
        c, s = np.cos(theta), np.sin(theta)
        x = c * pts[:, 0] + s * pts[:, 1]
        y = -s * pts[:, 0] + c * pts[:, 1]
        return x.max() - x.min(), y.max() - y.min()

    def fits(theta: float) -> bool:
        ex, ey = extent(theta)
        return ex + 2 * margin_px <= w and ey + 2 * margin_px <= h

    for _ in range(tries):
        theta = float(rng.uniform(*rotation_range_rad))
        if fits(theta):
            return theta
    sweep = np.linspace(-np.pi, np.pi, 361)
    ok = [t for t in sweep if fits(t)]
    if not ok:
        ex, ey = min((extent(t) for t in sweep), key=lambda e: max(e[0] / w, e[1] / h))
        raise ValueError(f"a sock of {ex:.0f} x {ey:.0f} px (at {px_per_mm} px/mm) does not fit in a "
                         f"{w} x {h} image with {margin_px:.0f} px margins; lower px_per_mm")
    return float(ok[int(rng.integers(len(ok)))])


def place_socks(socks: Sequence[RenderedSock], *, size_wh: tuple[int, int], rng: np.random.Generator,
                gap_px: int = 6, margin_px: int = 4, max_tries: int = 400) -> list[tuple[int, int]]:
    """Top-left image positions for the socks' patches, no two socks closer than ``gap_px``.

    Raises ValueError when a sock cannot be placed in ``max_tries`` random positions.
    """
    w, h = size_wh
    occupied = np.zeros((h, w), dtype=bool)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    positions = []
    for k, sock in enumerate(socks):
        ph, pw = sock.alpha.shape
        if pw + 2 * margin_px > w or ph + 2 * margin_px > h:
            raise ValueError(f"sock {k} ({pw} x {ph} px) does not fit in the {w} x {h} image")
        grown = cv2.dilate(sock.alpha.astype(np.uint8), kernel).astype(bool)
        for _ in range(max_tries):
            x0 = int(rng.integers(margin_px, w - pw - margin_px + 1))
            y0 = int(rng.integers(margin_px, h - ph - margin_px + 1))
            if not np.any(occupied[y0:y0 + ph, x0:x0 + pw] & grown):
                occupied[y0:y0 + ph, x0:x0 + pw] |= sock.alpha
                positions.append((x0, y0))
                break
        else:
            raise ValueError(f"could not place sock {k} of {len(socks)} without overlap in "
                             f"{max_tries} tries; use fewer socks or a lower px_per_mm")
    return positions


def _lighting(rng: np.random.Generator, size_wh: tuple[int, int], d: WorldDifficulty) -> np.ndarray:
    """Per-pixel RGB gain (H, W, 3) float32: light gradient, vignette, exposure, white balance.
    Smooth, so computed on a 1/16 grid and upsampled."""
    w, h = size_wh
    sw, sh = max(2, w // 16), max(2, h // 16)
    yy, xx = np.mgrid[0:sh, 0:sw].astype(np.float32)
    xn = (xx + 0.5) / sw * 2 - 1
    yn = (yy + 0.5) / sh * 2 - 1
    a = rng.uniform(0, 2 * np.pi)
    ramp = (np.cos(a) * xn + np.sin(a) * yn) / np.sqrt(2)
    gain = (1.0 + d.lighting_gradient * rng.uniform(0.3, 1.0) * ramp) \
        * (1.0 - d.vignette * (xn * xn + yn * yn) / 2)
    exposure = rng.uniform(*d.exposure_range)
    wb = np.clip(1.0 + rng.normal(0.0, d.white_balance_sd, 3), 0.5, 1.5).astype(np.float32)
    small = (gain * exposure)[:, :, None] * wb[None, None, :]
    return cv2.resize(small.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)


_BANK_SIZE = 3
_PAD = 64


@lru_cache(maxsize=12)
def _background_bank(kind: str, w: int, h: int, px_per_mm: float, k: int,
                     relief: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k-th stored background (colour, height, gloss) of a kind, a little larger than the
    image, so that a random crop and flip make each image's background different."""
    seed = [BACKGROUND_KINDS.index(kind), k, int(round(px_per_mm * 1000))]
    return background_layers(kind, size_wh=(w + _PAD, h + _PAD), px_per_mm=px_per_mm,
                             rng=np.random.default_rng(seed), relief=relief)


def _noise_tile(w: int, h: int) -> np.ndarray:
    return _noise_bank(w + _PAD, h + _PAD)


@lru_cache(maxsize=2)
def _noise_bank(w: int, h: int) -> np.ndarray:
    return np.random.default_rng(12345).standard_normal((h, w, 3), dtype=np.float32)


def _random_crop(rng: np.random.Generator, tiles: Sequence[np.ndarray], w: int, h: int) -> list[np.ndarray]:
    """One random crop (and flips) of ``w x h`` applied to every tile (tiles of one size)."""
    y0 = int(rng.integers(0, tiles[0].shape[0] - h + 1))
    x0 = int(rng.integers(0, tiles[0].shape[1] - w + 1))
    crops = [t[y0:y0 + h, x0:x0 + w] for t in tiles]
    if rng.random() < 0.5:
        crops = [c[::-1] for c in crops]
    if rng.random() < 0.5:
        crops = [c[:, ::-1] for c in crops]
    return crops


def column_positions(socks: Sequence[RenderedSock], *, size_wh: tuple[int, int], rng: np.random.Generator,
                     overlap_mm: tuple[float, float], end_to_end_share: float = 0.0,
                     margin_px: int = 4) -> list[tuple[int, int]]:
    """Top-left positions that lay the socks in columns, each sock below the previous one, touching
    or overlapping it by ``overlap_mm`` (a negative value leaves a gap), as socks are laid out in a
    line on a bed; a share ``end_to_end_share`` of them lies end to end with the previous one
    instead (to its right, in the same row, where the image has room); a column that reaches the
    image's bottom continues to the right. Later socks lie on top (``compose_scene`` draws them in
    order).

    Raises ValueError when the socks need more columns than the image is wide.
    """
    w, h = size_wh
    ppm = socks[0].px_per_mm
    positions: list[tuple[int, int]] = []
    column = np.zeros((h, w), dtype=bool)       # the current column's socks
    col_x0, col_x1 = margin_px, margin_px
    y_top = margin_px + int(rng.integers(0, max(1, h // 20)))
    for k, sock in enumerate(socks):
        ph, pw = sock.alpha.shape
        overlap = int(round(rng.uniform(*overlap_mm) * ppm))
        beside = _end_to_end(sock, socks[k - 1], positions[-1], column, overlap=overlap, rng=rng,
                             margin_px=margin_px) if k and rng.random() < end_to_end_share else None
        for _ in range(0 if beside else 2):
            x0 = min(max(col_x0 + int(rng.integers(0, max(1, int(20 * ppm)))), margin_px), w - pw - margin_px)
            if x0 < margin_px:
                raise ValueError(f"sock {k} ({pw} px wide) does not fit the {w} px wide image")
            cols = sock.alpha.any(axis=0)
            top = np.argmax(sock.alpha, axis=0)                  # first sock row per patch column
            occupied = column[:, x0:x0 + pw]
            bottom = np.where(occupied.any(axis=0), h - 1 - np.argmax(occupied[::-1], axis=0), -1)
            need = np.where(cols & (bottom >= 0), bottom - top + 1, -10 ** 6)
            y0 = max(int(need.max()) - overlap, y_top) if need.max() > -10 ** 6 else y_top
            if y0 + ph + margin_px <= h:
                break
            # start a new column right of this one (touching or overlapping it a little)
            col_x0 = col_x1 - max(overlap, 0)
            column[:] = False
            y_top = margin_px + int(rng.integers(0, max(1, h // 20)))
        else:
            if beside is None:
                raise ValueError(f"sock {k} does not fit below the column nor in a new one ({w} x {h} image)")
            x0, y0 = beside
        if x0 + pw + margin_px > w:
            raise ValueError(f"the column pile of {len(socks)} socks is wider than the {w} px image; "
                             "use fewer socks or a lower px_per_mm")
        column[y0:y0 + ph, x0:x0 + pw] |= sock.alpha
        col_x1 = max(col_x1, x0 + pw)
        positions.append((x0, y0))
    # the pile lies anywhere on the ground, not in the top-left corner
    x_end = max(x + s.alpha.shape[1] for s, (x, _) in zip(socks, positions))
    y_end = max(y + s.alpha.shape[0] for s, (_, y) in zip(socks, positions))
    dx = int(rng.integers(0, max(1, w - margin_px - x_end + 1)))
    dy = int(rng.integers(0, max(1, h - margin_px - y_end + 1)))
    return [(x + dx, y + dy) for x, y in positions]


def _end_to_end(sock: RenderedSock, previous: RenderedSock, previous_xy: tuple[int, int], column: np.ndarray,
                *, overlap: int, rng: np.random.Generator, margin_px: int) -> tuple[int, int] | None:
    """The position right of the previous sock, in its row, touching (or overlapping) whatever lies
    there; None where the image has no room."""
    h, w = column.shape
    ph, pw = sock.alpha.shape
    px0, py0 = previous_xy
    y0 = py0 + (previous.alpha.shape[0] - ph) // 2 + int(rng.integers(-ph // 8, ph // 8 + 1))
    if y0 < margin_px or y0 + ph + margin_px > h:
        return None
    rows = sock.alpha.any(axis=1)
    left = np.argmax(sock.alpha, axis=1)                      # first sock column per patch row
    band = column[y0:y0 + ph]
    right = np.where(band.any(axis=1), w - 1 - np.argmax(band[:, ::-1], axis=1), -1)
    need = np.where(rows & (right >= 0), right - left + 1, -10 ** 6)
    x0 = int(need.max()) - overlap if need.max() > -10 ** 6 else px0 + previous.alpha.shape[1]
    return (x0, y0) if x0 >= margin_px and x0 + pw + margin_px <= w else None


def compose_scene(socks: Sequence[RenderedSock], *, rng: np.random.Generator | int,
                  background: str = "green_cloth", size_wh: tuple[int, int] = (1280, 960),
                  positions: Sequence[tuple[int, int]] | None = None,
                  difficulty: WorldDifficulty = DEFAULT_DIFFICULTY,
                  looks: WorldLooks = CLASSIC_LOOKS) -> Scene:
    """Place rendered socks (same ``px_per_mm``) on a background and photograph them.

    Parameters
    ----------
    socks : rendered socks, at least one, all at one ``px_per_mm``; later socks lie on top of
        earlier ones where they overlap (the maps and ground truth keep the occlusion order).
    rng : numpy Generator or int seed.
    background : one of ``BACKGROUND_KINDS``.
    size_wh : image (width, height) in px.
    positions : top-left pixel of each sock's patch (may overlap); None: random, non-overlapping.
    difficulty : knobs for shadow, lighting, white balance, noise, blur, JPEG quality.
    looks : cloth relief and its lighting, glare, phone processing (``sim.world.shading``); with
        ``cloth_relief`` every sock must have been rendered with it (``RenderedSock.height_mm``).

    Returns
    -------
    Scene
    """
    if len(socks) == 0:
        raise ValueError("compose_scene needs at least one rendered sock, got none")
    scales = {s.px_per_mm for s in socks}
    if len(scales) != 1:
        raise ValueError(f"all socks of a scene need the same px_per_mm, got {sorted(scales)}")
    if background not in BACKGROUND_KINDS:
        raise ValueError(f"unknown background {background!r}; use one of {BACKGROUND_KINDS}")
    w, h = (int(v) for v in size_wh)
    if w < 16 or h < 16:
        raise ValueError(f"size_wh must be at least 16 x 16 px, got {size_wh}")
    if looks.cloth_relief and any(s.height_mm is None for s in socks):
        raise ValueError("looks.cloth_relief needs socks rendered with it: pass the same looks to "
                         "render_sock")
    rng = as_generator(rng)
    d = difficulty
    ppm = scales.pop()
    if positions is None:
        positions = place_socks(socks, size_wh=(w, h), rng=rng)
    if len(positions) != len(socks):
        raise ValueError(f"need one position per sock: {len(socks)} socks, {len(positions)} positions")
    bank = _background_bank(background, w, h, float(ppm), int(rng.integers(_BANK_SIZE)),
                            bool(looks.cloth_relief))
    instances = np.zeros((h, w), dtype=np.uint8)
    labels = np.zeros((h, w), dtype=np.uint8)
    side = np.zeros((h, w), dtype=np.uint8)
    for k, (sock, (x0, y0)) in enumerate(zip(socks, positions), start=1):
        ph, pw = sock.alpha.shape
        if x0 < 0 or y0 < 0 or x0 + pw > w or y0 + ph > h:
            raise ValueError(f"sock {k - 1} at {(x0, y0)} ({pw} x {ph} px) leaves the {w} x {h} image")
        win = (slice(y0, y0 + ph), slice(x0, x0 + pw))
        a = sock.alpha
        instances[win][a] = k
        labels[win][a] = sock.labels[a]
        side[win][a] = sock.side[a]
    if looks.cloth_relief:
        img = _lit_relief(socks, positions, bank, rng=rng, d=d, looks=looks, ppm=float(ppm), w=w, h=h)
    else:
        img = _painted(socks, positions, bank[0], instances, rng=rng, d=d, ppm=float(ppm), w=w, h=h)
    truths = [_sock_truth(k, sock, pos, ppm, instances) for k, (sock, pos) in
              enumerate(zip(socks, positions), start=1)]
    view = {"view": "overhead"}
    if looks.oblique_share > 0 and rng.random() < looks.oblique_share:
        img, instances, labels, side, truths, view = _oblique(img, instances, labels, side, truths, rng=rng,
                                                              looks=looks)
    blur = rng.uniform(*d.blur_sigma_px)
    if looks.optics_blur_px[1] > 0:
        blur = float(np.hypot(blur, rng.uniform(*looks.optics_blur_px)))
    if blur > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    # sensor noise: read noise plus photon noise growing with the signal (linearised)
    sigma_read = rng.uniform(*d.noise_sigma) / 255.0
    noise = _random_crop(rng, [_noise_tile(w, h)], w, h)[0]
    img += noise * (np.float32(sigma_read) + np.float32(d.shot_noise / 255.0) * img)
    img = phone_processing(img, rng=rng, noise=noise[::-1], sigma=float(sigma_read), looks=looks)
    # |x| of the saturating conversion only touches values within noise of 0: none in practice
    rgb8 = cv2.convertScaleAbs(img, alpha=255.0, beta=0.5)
    quality = int(rng.integers(d.jpeg_quality[0], d.jpeg_quality[1] + 1))
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not encode the scene as JPEG")
    stored = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    gt = {
        "format": GT_FORMAT,
        "width": w, "height": h, "px_per_mm": float(ppm), "background": background,
        "looks": looks.name, **view,
        "jpeg_quality": quality, "blur_sigma_px": round(float(blur), 3),
        "noise_sigma": round(float(sigma_read * 255.0), 3),
        "socks": truths,
    }
    return Scene(rgb=stored, jpeg=buf.tobytes(), instances=instances, labels=labels, side=side,
                 ground_truth=gt)


#: an oblique view must keep at least this share of every sock in the picture
_MIN_IN_VIEW = 0.6


def _oblique(img, instances, labels, side, truths, *, rng: np.random.Generator, looks: WorldLooks):
    """The scene as a phone held at an angle sees it: the lit overhead image and its maps warped by
    :func:`oblique_homography` (maps by nearest neighbour); landmarks, boxes and areas follow. A
    tilt that would cut off much of a sock is drawn again smaller; the overhead view is kept when
    none fits."""
    h, w = instances.shape
    tilt = rng.uniform(*looks.oblique_tilt_rad)
    ys, xs = np.nonzero(instances[::4, ::4])
    ids = instances[::4, ::4][ys, xs]
    pts = np.stack([xs * 4.0, ys * 4.0, np.ones(len(xs))])
    for _ in range(3):
        hom = oblique_homography(rng, (w, h), tilt)
        q = hom @ pts
        qx, qy = q[0] / q[2], q[1] / q[2]
        seen = (qx >= 0) & (qx <= w - 1) & (qy >= 0) & (qy <= h - 1)
        shares = [seen[ids == t["instance"]].mean() if np.any(ids == t["instance"]) else 1.0 for t in truths]
        if min(shares) >= _MIN_IN_VIEW:
            in_view = dict(zip((t["instance"] for t in truths), shares))
            break
        tilt *= 0.6
    else:
        return img, instances, labels, side, truths, {"view": "overhead"}
    warped = cv2.warpPerspective(instances, hom, (w, h), flags=cv2.INTER_NEAREST,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    img = cv2.warpPerspective(img, hom, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    maps = [cv2.warpPerspective(m, hom, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0) for m in (labels, side)]
    out = []
    for t in truths:
        k = t["instance"]
        mine = warped == k
        ys, xs = np.nonzero(mine)
        t = dict(t, area_px=int(mine.sum()), truncated=bool(in_view[k] < 0.999),
                 bbox_px=[int(xs.min()), int(ys.min()), int(xs.max() + 1), int(ys.max() + 1)],
                 landmarks={name: dict(lm) for name, lm in t["landmarks"].items()})
        for lm in t["landmarks"].values():
            p = hom @ np.array([lm["px"][0], lm["px"][1], 1.0])
            x, y = p[0] / p[2], p[1] / p[2]
            r, c = int(round(y)), int(round(x))
            inside = 0 <= r < h and 0 <= c < w
            lm["px"] = [round(float(x), 2), round(float(y), 2)]
            lm["visible"] = bool(lm["visible"] and inside and warped[r, c] == k)
        out.append(t)
    view = {"view": "oblique", "tilt_rad": round(float(tilt), 4),
            "homography": [[round(float(v), 8) for v in row] for row in hom]}
    return img, warped, maps[0], maps[1], out, view


def _blend_socks(img: np.ndarray, socks: Sequence[RenderedSock], positions, light_full=None) -> None:
    """Alpha-blend each sock's colour into ``img`` (in place) with a slightly soft edge, in order;
    ``light_full`` (H, W, 3) multiplies the sock's colour where given."""
    for sock, (x0, y0) in zip(socks, positions):
        ph, pw = sock.alpha.shape
        win = (slice(y0, y0 + ph), slice(x0, x0 + pw))
        a = sock.alpha.astype(np.float32)
        soft = np.maximum(cv2.GaussianBlur(a, (0, 0), 0.6), 0.6 * a)[:, :, None]
        colour = cv2.dilate(sock.rgb, np.ones((3, 3), np.uint8))   # sock colour a pixel outward
        colour = np.where(sock.alpha[:, :, None], sock.rgb, colour).astype(np.float32) / 255.0
        if light_full is not None:
            colour = colour * light_full[win]
        img[win] = img[win] * (1.0 - soft) + colour * soft


def _painted(socks, positions, albedo, instances, *, rng, d: WorldDifficulty, ppm: float,
             w: int, h: int) -> np.ndarray:
    """The classic world's light: a smooth gain field and the union's offset, blurred shadow."""
    # light (gradient, vignette, exposure, white balance) and the socks' cast shadow are smooth:
    # both are made at 1/q scale; the shadow is the silhouette offset away from the light, blurred
    q = 4
    sw, sh = w // q, h // q
    light = _lighting(rng, (sw, sh), d)
    union_small = cv2.resize((instances > 0).astype(np.float32), (sw, sh), interpolation=cv2.INTER_AREA)
    angle = rng.uniform(0, 2 * np.pi)
    offset = rng.uniform(*d.shadow_offset_mm) * ppm / q
    shift = np.float32([[1, 0, offset * np.cos(angle)], [0, 1, offset * np.sin(angle)]])
    shadow = cv2.warpAffine(union_small, shift, (sw, sh))
    shadow = cv2.GaussianBlur(shadow, (0, 0), max(d.shadow_blur_mm * ppm / q, 0.5))
    shaded = light * (1.0 - np.float32(rng.uniform(*d.shadow_strength)) * shadow)[:, :, None]
    img = _random_crop(rng, [albedo], w, h)[0] * cv2.resize(shaded, (w, h), interpolation=cv2.INTER_LINEAR)
    _blend_socks(img, socks, positions, cv2.resize(light, (w, h), interpolation=cv2.INTER_LINEAR))
    return img


def _lit_relief(socks, positions, bank, *, rng, d: WorldDifficulty, looks: WorldLooks, ppm: float,
                w: int, h: int) -> np.ndarray:
    """The relief world's light: the socks' heights stacked on the ground's, lit by a soft key light
    (shading, cast and contact shadows, sheen, glare) times the smooth gain field."""
    q = 4
    light = _lighting(rng, (max(2, w // q), max(2, h // q)), d)
    albedo, height, gloss = (np.array(t, dtype=np.float32) for t in _random_crop(rng, bank, w, h))
    _blend_socks(albedo, socks, positions)
    for sock, (x0, y0) in zip(socks, positions):
        ph, pw = sock.alpha.shape
        win = (slice(y0, y0 + ph), slice(x0, x0 + pw))
        a = sock.alpha
        height[win][a] += sock.height_mm[a]        # on the ground, or on the socks beneath
        gloss[win][a] = 0.0
    key = sample_key_light(rng, looks)
    glare = lamp_glare(rng, (w, h)) if looks.glare > 0 and gloss.max() > 0 else None
    img = light_relief(albedo, height, px_per_mm=ppm, light=key, looks=looks, gloss=gloss, glare=glare)
    return img * cv2.resize(light, (w, h), interpolation=cv2.INTER_LINEAR)


def _sock_truth(k: int, sock: RenderedSock, pos: tuple[int, int], ppm: float,
                instances: np.ndarray) -> dict:
    """Ground truth of the k-th sock; area, box and landmark visibility count only what the socks
    above it leave visible."""
    x0, y0 = pos
    ph, pw = sock.alpha.shape
    visible = sock.alpha & (instances[y0:y0 + ph, x0:x0 + pw] == k)
    shown = visible if visible.any() else sock.alpha
    ys, xs = np.nonzero(shown)
    spec = sock.spec
    marks = {}
    for name, p in sock.landmarks_px.items():
        px = (float(p[0] + x0), float(p[1] + y0))
        r, c = int(round(px[1])), int(round(px[0]))
        covered = 0 <= r < instances.shape[0] and 0 <= c < instances.shape[1] and \
            instances[r, c] not in (0, k)
        marks[name] = {"px": [round(px[0], 2), round(px[1], 2)],
                       "mm": [round(px[0] / ppm, 2), round(px[1] / ppm, 2)],
                       "sock_mm": [round(float(v), 2) for v in sock.landmarks_mm[name]],
                       "visible": bool(sock.landmarks_visible[name]) and not covered}
    area = int(visible.sum())
    return {
        "instance": k, "sock_id": spec.sock_id, "pair_id": spec.pair_id,
        "design_id": spec.design.design_id, "design_kind": spec.design.kind,
        "pairing_key": pairing_key(spec), "family_id": spec.design.family_id,
        "mirrored_print": spec.design.mirrored,
        "wear": {k2: round(float(v), 4) for k2, v in vars(spec.wear).items()},
        "mode": sock.mode, "inside_out": sock.inside_out,
        "rotation_rad": round(sock.pose.rotation_rad, 5), "reflect": sock.pose.reflect,
        "bbox_px": [int(xs.min() + x0), int(ys.min() + y0), int(xs.max() + x0 + 1), int(ys.max() + y0 + 1)],
        "area_px": area,
        "occluded_share": round(1.0 - area / max(int(sock.alpha.sum()), 1), 4),
        "landmarks": marks,
        "shape": {k2: round(float(v), 4) for k2, v in vars(spec.shape).items()},
        "label_counts": {L.LABEL_NAMES[int(v)]: int(c) for v, c in
                         zip(*np.unique(sock.labels[visible], return_counts=True))},
    }
