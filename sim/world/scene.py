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
from sim.world.specs import as_generator, pairing_key

BACKGROUNDS = ("green_cloth", "grey_sheet", "light_floor")
GT_FORMAT = "sockd-world-gt/1"


def _low_freq(rng: np.random.Generator, size_wh: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth noise, zero mean, unit-ish spread: ``cells`` random values across the width, upsampled."""
    w, h = size_wh
    cw = max(2, cells)
    ch = max(2, int(round(cells * h / w)))
    small = rng.normal(0.0, 1.0, (ch, cw)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def _threads(rng: np.random.Generator, n: int, pitch_px: float) -> np.ndarray:
    """Per-pixel value of a row (or column) of woven threads: random shade per thread + its round profile."""
    idx = np.arange(n) / pitch_px
    shade = rng.normal(0.0, 1.0, int(idx[-1]) + 2).astype(np.float32)
    return shade[idx.astype(np.int64)] * 0.5 + np.cos(2 * np.pi * idx).astype(np.float32) * 0.5


def background_image(kind: str, *, size_wh: tuple[int, int], px_per_mm: float,
                     rng: np.random.Generator | int) -> np.ndarray:
    """A background: ``"green_cloth"`` (the paper's tablecloth), ``"grey_sheet"`` (a bed sheet) or
    ``"light_floor"`` (pale marble), as (H, W, 3) float32 RGB in [0, 1] before lighting."""
    if kind not in BACKGROUNDS:
        raise ValueError(f"unknown background {kind!r}; use one of {BACKGROUNDS}")
    rng = as_generator(rng)
    w, h = size_wh
    if kind in ("green_cloth", "grey_sheet"):
        if kind == "green_cloth":
            base = np.array([0.16, 0.42, 0.22]) + rng.normal(0, 0.03, 3)
            weave_amp, mottle_amp, wrinkle_amp, pitch_mm = 0.06, 0.025, 0.05, 0.7
        else:
            base = np.full(3, rng.uniform(0.62, 0.80)) + rng.normal(0, 0.015, 3)   # light, as the real sheet
            weave_amp, mottle_amp, wrinkle_amp, pitch_mm = 0.04, 0.03, 0.12, 0.5
        pitch = max(pitch_mm * px_per_mm, 1.5)
        weave = _threads(rng, h, pitch)[:, None] + _threads(rng, w, pitch)[None, :]
        lum = 1.0 + weave_amp * weave + mottle_amp * _low_freq(rng, size_wh, 10)
        # creases: a few long folds (ridges of light and shade)
        folds = _low_freq(rng, size_wh, 5)
        lum = lum + wrinkle_amp * np.sin(3.0 * folds)
        img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    else:
        base = np.array([0.86, 0.84, 0.80]) + rng.normal(0, 0.02, 3)
        turb = _low_freq(rng, size_wh, 6) + 0.5 * _low_freq(rng, size_wh, 14) + 0.25 * _low_freq(rng, size_wh, 40)
        a = rng.uniform(0, np.pi)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        phase = (xx * np.cos(a) + yy * np.sin(a)) / (90.0 * px_per_mm) * 2 * np.pi + 2.5 * turb
        vein = np.exp(-np.abs(np.sin(phase)) * 12.0)
        lum = 1.0 - 0.18 * vein + 0.03 * turb + 0.015 * rng.normal(0, 1, (h, w)).astype(np.float32)
        img = lum[:, :, None] * base[None, None, :].astype(np.float32)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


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
def _background_bank(kind: str, w: int, h: int, px_per_mm: float, k: int) -> np.ndarray:
    """The k-th stored background texture of a kind (a little larger than the image, so that a
    random crop and flip make each image's background different)."""
    seed = [BACKGROUNDS.index(kind), k, int(round(px_per_mm * 1000))]
    return background_image(kind, size_wh=(w + _PAD, h + _PAD), px_per_mm=px_per_mm,
                            rng=np.random.default_rng(seed))


def _noise_tile(w: int, h: int) -> np.ndarray:
    return _noise_bank(w + _PAD, h + _PAD)


@lru_cache(maxsize=2)
def _noise_bank(w: int, h: int) -> np.ndarray:
    return np.random.default_rng(12345).standard_normal((h, w, 3), dtype=np.float32)


def _random_crop(rng: np.random.Generator, tile: np.ndarray, w: int, h: int) -> np.ndarray:
    y0 = int(rng.integers(0, tile.shape[0] - h + 1))
    x0 = int(rng.integers(0, tile.shape[1] - w + 1))
    crop = tile[y0:y0 + h, x0:x0 + w]
    if rng.random() < 0.5:
        crop = crop[::-1]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    return crop


def compose_scene(socks: Sequence[RenderedSock], *, rng: np.random.Generator | int,
                  background: str = "green_cloth", size_wh: tuple[int, int] = (1280, 960),
                  positions: Sequence[tuple[int, int]] | None = None,
                  difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> Scene:
    """Place rendered socks (same ``px_per_mm``) on a background and photograph them.

    Parameters
    ----------
    socks : rendered socks, at least one, all at one ``px_per_mm``.
    rng : numpy Generator or int seed.
    background : one of ``BACKGROUNDS``.
    size_wh : image (width, height) in px.
    positions : top-left pixel of each sock's patch; None: random, non-overlapping.
    difficulty : knobs for shadow, lighting, white balance, noise, blur, JPEG quality.

    Returns
    -------
    Scene
    """
    if len(socks) == 0:
        raise ValueError("compose_scene needs at least one rendered sock, got none")
    scales = {s.px_per_mm for s in socks}
    if len(scales) != 1:
        raise ValueError(f"all socks of a scene need the same px_per_mm, got {sorted(scales)}")
    if background not in BACKGROUNDS:
        raise ValueError(f"unknown background {background!r}; use one of {BACKGROUNDS}")
    w, h = (int(v) for v in size_wh)
    if w < 16 or h < 16:
        raise ValueError(f"size_wh must be at least 16 x 16 px, got {size_wh}")
    rng = as_generator(rng)
    d = difficulty
    ppm = scales.pop()
    if positions is None:
        positions = place_socks(socks, size_wh=(w, h), rng=rng)
    if len(positions) != len(socks):
        raise ValueError(f"need one position per sock: {len(socks)} socks, {len(positions)} positions")
    bank = _background_bank(background, w, h, float(ppm), int(rng.integers(_BANK_SIZE)))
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
    img = _random_crop(rng, bank, w, h) * cv2.resize(shaded, (w, h), interpolation=cv2.INTER_LINEAR)
    light_full = None
    for sock, (x0, y0) in zip(socks, positions):
        # alpha-blend each sock with a slightly soft edge, inside its own patch
        ph, pw = sock.alpha.shape
        win = (slice(y0, y0 + ph), slice(x0, x0 + pw))
        if light_full is None:
            light_full = cv2.resize(light, (w, h), interpolation=cv2.INTER_LINEAR)
        a = sock.alpha.astype(np.float32)
        soft = np.maximum(cv2.GaussianBlur(a, (0, 0), 0.6), 0.6 * a)[:, :, None]
        colour = cv2.dilate(sock.rgb, np.ones((3, 3), np.uint8))   # sock colour a pixel outward
        colour = np.where(sock.alpha[:, :, None], sock.rgb, colour).astype(np.float32) / 255.0
        img[win] = img[win] * (1.0 - soft) + colour * light_full[win] * soft
    blur = rng.uniform(*d.blur_sigma_px)
    if blur > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    # sensor noise: read noise plus photon noise growing with the signal (linearised)
    sigma_read = rng.uniform(*d.noise_sigma) / 255.0
    noise = _random_crop(rng, _noise_tile(w, h), w, h)
    img += noise * (np.float32(sigma_read) + np.float32(d.shot_noise / 255.0) * img)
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
        "jpeg_quality": quality, "blur_sigma_px": round(float(blur), 3),
        "noise_sigma": round(float(sigma_read * 255.0), 3),
        "socks": [_sock_truth(k, sock, pos, ppm) for k, (sock, pos) in
                  enumerate(zip(socks, positions), start=1)],
    }
    return Scene(rgb=stored, jpeg=buf.tobytes(), instances=instances, labels=labels, side=side,
                 ground_truth=gt)


def _sock_truth(k: int, sock: RenderedSock, pos: tuple[int, int], ppm: float) -> dict:
    x0, y0 = pos
    ys, xs = np.nonzero(sock.alpha)
    spec = sock.spec
    marks = {}
    for name, p in sock.landmarks_px.items():
        px = (float(p[0] + x0), float(p[1] + y0))
        marks[name] = {"px": [round(px[0], 2), round(px[1], 2)],
                       "mm": [round(px[0] / ppm, 2), round(px[1] / ppm, 2)],
                       "sock_mm": [round(float(v), 2) for v in sock.landmarks_mm[name]],
                       "visible": bool(sock.landmarks_visible[name])}
    return {
        "instance": k, "sock_id": spec.sock_id, "pair_id": spec.pair_id,
        "design_id": spec.design.design_id, "design_kind": spec.design.kind,
        "pairing_key": pairing_key(spec), "family_id": spec.design.family_id,
        "mirrored_print": spec.design.mirrored,
        "wear": {k2: round(float(v), 4) for k2, v in vars(spec.wear).items()},
        "mode": sock.mode, "inside_out": sock.inside_out,
        "rotation_rad": round(sock.pose.rotation_rad, 5), "reflect": sock.pose.reflect,
        "bbox_px": [int(xs.min() + x0), int(ys.min() + y0), int(xs.max() + x0 + 1), int(ys.max() + y0 + 1)],
        "area_px": int(sock.alpha.sum()),
        "landmarks": marks,
        "shape": {k2: round(float(v), 4) for k2, v in vars(spec.shape).items()},
        "label_counts": {L.LABEL_NAMES[int(v)]: int(c) for v, c in
                         zip(*np.unique(sock.labels[sock.alpha], return_counts=True))},
    }
