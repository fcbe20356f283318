"""Sock appearance: a design layer over a knit micro-texture (pure numpy, vectorised).

Every function here works on flat arrays of material coordinates ``s_mm, t_mm`` (see
``sim.world.geometry``) of the sock's visible pixels, so a sock is coloured in a handful of array
operations whatever its size. Colours are float32 RGB in [0, 1].

Micro-texture, in stitch cells of ``wale`` (across) by ``course`` (along) mm:

* outside: knit stitches, columns of V shapes (two slanted yarn legs per stitch);
* inside: purl bumps (horizontal loops, staggered by half a stitch every row), floats of the
  pattern's other yarns (horizontal strands a few stitches long), terry loops in the sole, heel
  and toe;
* opening: a ribbed cuff, raised knit columns alternating with sunken purl columns (both faces);
* heel and toe: reinforced (denser stitches, a darker yarn mix); the toe has a linking seam.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sim.world import labels as L
from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty
from sim.world.specs import NO_WEAR, Design, SockShape, SockWear

_FUZZ_SAMPLES = 1
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def hash01(a: np.ndarray, b: np.ndarray | int, seed: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer pair ``(a, b)`` (vectorised)."""
    x = (np.asarray(a, dtype=np.int64) * 73856093) ^ (np.asarray(b, dtype=np.int64) * 19349663) \
        ^ np.int64((seed * 83492791) & 0x7FFFFFFF)
    x = x & 0xFFFFFFFF
    x = (x ^ (x >> 16)) * 0x45D9F3B & 0xFFFFFFFF
    x = (x ^ (x >> 16)) * 0x45D9F3B & 0xFFFFFFFF
    x = x ^ (x >> 16)
    return (x & 0xFFFFFF).astype(np.float32) / np.float32(0x1000000)


# ----------------------------------------------------------------------------------------------
# design layer

def design_colour(design: Design, shape: SockShape, s_mm: np.ndarray, t_mm: np.ndarray,
                  part: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The design's yarn colour at material points.

    Parameters
    ----------
    design, shape : the sock's design and shape.
    s_mm, t_mm : (N,) float arrays, material coordinates.
    part : (N,) uint8 labels (``sim.world.labels``) or None; where given, the cuff / heel / toe
        take their contrasting colours.

    Returns
    -------
    rgb : (N, 3) float32 in [0, 1]
    slot : (N,) int8, which yarn: 0 base, k >= 1 the k-th accent, -1 a contrasting part.
    """
    s = np.asarray(s_mm, dtype=np.float32) + np.float32(design.offset_s_mm)
    t = np.asarray(t_mm, dtype=np.float32)
    t = (-t if design.mirrored else t) + np.float32(design.offset_t_mm)
    n = s.shape[0]
    slot = np.zeros(n, dtype=np.int8)
    period = np.float32(design.period_mm)
    size = np.float32(design.size_mm)
    n_acc = len(design.accent_rgb)
    kind = design.kind
    if kind == "stripes":
        band = np.floor(s / period)
        on = (s - band * period) < size
        slot = np.where(on, 1 + (band.astype(np.int64) % n_acc), 0).astype(np.int8)
    elif kind == "dots":
        row = np.floor(s / period)
        tt = t + (row % 2) * period / 2
        ds = s - (row + 0.5) * period
        dt = tt - (np.floor(tt / period) + 0.5) * period
        on = ds * ds + dt * dt < (size / 2) ** 2
        slot = np.where(on, 1 + (row.astype(np.int64) % n_acc), 0).astype(np.int8)
    elif kind == "argyle":
        a = s / period + t / (0.6 * period)
        b = s / period - t / (0.6 * period)
        diamond = (np.floor(a) + np.floor(b)) % 2 == 0
        slot = np.where(diamond, 1, 0).astype(np.int8)
        if n_acc > 1:   # thin diagonal over-check lines in the second accent
            line = (np.abs(a - np.round(a)) < 0.04) | (np.abs(b - np.round(b)) < 0.04)
            slot = np.where(line, 2, slot).astype(np.int8)
    elif kind == "chevron":
        zig = np.abs((t / period) % 1.0 - 0.5) * size
        band = np.floor((s + zig) / (period / 2))
        slot = np.where(band % 2 == 1, 1 + (np.floor(band / 2).astype(np.int64) % n_acc), 0).astype(np.int8)
    elif kind == "blocks":
        # colour blocks along the sock: leg / foot in different yarns, narrow bands between
        edges = np.array([shape.leg_length_mm * 0.5, shape.leg_length_mm + shape.heel_size_mm,
                          shape.leg_length_mm + shape.heel_size_mm + shape.foot_length_mm * 0.5],
                         dtype=np.float32) + np.float32(design.offset_s_mm)
        block = np.searchsorted(edges, s)
        slot = np.where(block % 2 == 1, 1 + (block // 2) % n_acc, 0).astype(np.int8)
    elif kind == "motif":
        # a lattice of small crosses (plus signs), every other row shifted
        row = np.floor(s / period)
        tt = t + (row % 2) * period / 2
        ds = np.abs(s - (row + 0.5) * period)
        dt = np.abs(tt - (np.floor(tt / period) + 0.5) * period)
        arm = size / 2
        bar = size / 6
        on = ((ds < arm) & (dt < bar)) | ((ds < bar) & (dt < arm))
        slot = np.where(on, 1 + (row.astype(np.int64) % n_acc), 0).astype(np.int8)
    colours = [design.base_rgb, *design.accent_rgb]
    if design.logo_rgb is not None:
        ds = s - np.float32(design.logo_s_mm)      # s, t already carry the pattern's offset
        dt = t - np.float32(design.logo_t_mm)
        on = ds * ds + dt * dt < np.float32(design.logo_size_mm / 2) ** 2
        slot = np.where(on, len(colours), slot).astype(np.int8)
        colours.append(design.logo_rgb)
    palette = np.array(colours, dtype=np.float32)
    rgb = palette[slot.astype(np.int64)]
    if part is not None:
        for label, colour in ((L.OPENING, design.cuff_rgb), (L.HEEL, design.heel_rgb),
                              (L.TOE, design.toe_rgb)):
            if colour is not None:
                where = part == label
                rgb[where] = np.asarray(colour, dtype=np.float32)
                slot[where] = -1
    return rgb, slot


# ----------------------------------------------------------------------------------------------
# micro-texture (brightness, mean about 1)

def knit_stitches(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Knit face: V-shaped stitches in columns. ``u`` across (wales), ``v`` along (courses)."""
    fu = u - np.floor(u) - 0.5
    fv = v - np.floor(v)
    # each leg of the V runs from the column's centre at the stitch's foot to its side at the top
    d = np.abs(fu) - (0.06 + 0.34 * fv)
    leg = np.exp(-(d / 0.15) ** 2)
    twist = 1.0 + 0.18 * np.sin(2 * np.pi * (2.0 * fv + np.sign(fu) * 1.5 * fu))
    return (0.45 + 0.75 * leg * twist).astype(np.float32)


def purl_bumps(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Purl face: horizontal loop bumps, staggered by half a stitch every other row."""
    row = np.floor(v)
    fv = v - row
    uu = u + 0.5 * (row % 2)
    fu = uu - np.floor(uu) - 0.5
    bump = np.exp(-(fu / 0.42) ** 2 - ((fv - 0.5) / 0.26) ** 2)
    sinker = 0.25 * np.exp(-((fv - 0.02) / 0.08) ** 2)
    return (0.5 + 0.7 * bump + sinker).astype(np.float32)


def rib(u: np.ndarray, v: np.ndarray, *, columns: int, inside: np.ndarray) -> np.ndarray:
    """Ribbed cuff: ``columns`` raised knit columns then ``columns`` sunken purl columns.

    Seen from the inside, the roles swap (a rib is the same fabric from both faces).
    """
    col = np.floor(u).astype(np.int64) % (2 * columns)
    raised = (col < columns) ^ inside
    knit = knit_stitches(u, v)
    sunk = 0.55 * purl_bumps(u, v)
    return np.where(raised, 1.1 * knit, sunk).astype(np.float32)


@lru_cache(maxsize=16)
def terry_tile(seed: int, *, loop_mm: float = 0.9, tile_mm: float = 12.0,
               res_mm: float = 0.1) -> np.ndarray:
    """A periodic tile of terry loops (small rings of yarn), ``(n, n)`` float32, mean about 1.

    Pixel ``(i, j)`` covers material ``(t, s) = (i, j) * res_mm`` modulo ``tile_mm``.
    """
    rng = np.random.default_rng(seed)
    n = int(round(tile_mm / res_mm))
    n_loops = int(tile_mm**2 / loop_mm**2 * 1.3)
    centres = rng.uniform(0, tile_mm, (n_loops, 2))
    radius = rng.uniform(0.25, 0.45, n_loops) * loop_mm
    grid = (np.arange(n) + 0.5) * res_mm
    value = np.zeros((n, n), dtype=np.float32)
    for k in range(0, n_loops, 64):     # chunks keep the (n, n, 64) block small
        c = centres[k:k + 64]
        dy = np.abs(grid[:, None, None] - c[None, None, :, 0])
        dx = np.abs(grid[None, :, None] - c[None, None, :, 1])
        dy = np.minimum(dy, tile_mm - dy)
        dx = np.minimum(dx, tile_mm - dx)
        ring = np.exp(-((np.sqrt(dx * dx + dy * dy) - radius[None, None, k:k + 64]) / (0.12 * loop_mm)) ** 2)
        value = np.maximum(value, ring.max(axis=2).astype(np.float32))
    value = 0.45 + 0.8 * value
    return (value / value.mean()).astype(np.float32)


def sample_tile(tile: np.ndarray, s_mm: np.ndarray, t_mm: np.ndarray, *, res_mm: float = 0.1) -> np.ndarray:
    """Nearest-neighbour lookup of a periodic tile at material points."""
    n = tile.shape[0]
    i = np.floor(t_mm / res_mm).astype(np.int64) % n
    j = np.floor(s_mm / res_mm).astype(np.int64) % n
    return tile[i, j]


def toe_seam_distance(shape: SockShape, s_mm: np.ndarray) -> np.ndarray:
    """Distance (mm) from the toe's linking seam, a line across the toe near its tip."""
    seam_s = shape.total_length_mm - 0.35 * shape.toe_radius_mm - 4.0
    return np.abs(s_mm - seam_s)


def part_labels(shape: SockShape, mode: str, s_mm: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    """Micro-texture part label (``sim.world.labels``) at material points of a visible sock."""
    s = np.asarray(s_mm)
    t = np.asarray(t_mm)
    lab = np.full(s.shape, L.OTHER, dtype=np.uint8)
    heel_start = shape.leg_length_mm
    heel_end = heel_start + shape.heel_size_mm
    in_heel_band = (s >= heel_start) & (s <= heel_end)
    if mode == "sideways":
        lab[in_heel_band] = L.HEEL              # the whole heel pocket shows in profile
    elif mode in ("heel_up", "bunched"):
        # the heel pocket's cup shows as an oval on the face turned to the camera
        cs = (s - (heel_start + heel_end) / 2) / (shape.heel_size_mm / 2)
        ct = t / (0.45 * shape.width_mm)
        lab[(cs * cs + ct * ct) <= 1.0] = L.HEEL
    lab[s >= shape.total_length_mm - shape.toe_length_mm] = L.TOE
    lab[s <= shape.cuff_length_mm] = L.OPENING
    return lab


def sole_weight(shape: SockShape, mode: str, s_mm: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    """How much of the sole (where terry loops are on the inside) a point shows, in [0, 1]."""
    in_foot = np.clip((s_mm - shape.leg_length_mm) / 10.0, 0.0, 1.0)
    if mode == "sideways":      # in profile the sole is the outer (-t) half
        across = np.clip(0.5 - t_mm / (shape.width_mm / 2), 0.0, 1.0)
        return (in_foot * across).astype(np.float32)
    if mode == "heel_down":     # the instep faces up; only the sole's edges show
        return (0.25 * in_foot).astype(np.float32)
    return in_foot.astype(np.float32)


def shade_sock(design: Design, shape: SockShape, *, mode: str, s_mm: np.ndarray, t_mm: np.ndarray,
               inside: np.ndarray, part: np.ndarray, texture_seed: int, rng: np.random.Generator,
               px_per_mm: float, difficulty: WorldDifficulty = DEFAULT_DIFFICULTY,
               wear: SockWear = NO_WEAR) -> np.ndarray:
    """Colour of the visible sock points: design x micro-texture, per face and part, worn.

    Parameters
    ----------
    design, shape : the sock.
    mode : its mode (sets where the sole shows).
    s_mm, t_mm : (N,) float arrays, material coordinates of the visible points.
    inside : (N,) bool, the point shows the sock's inside face.
    part : (N,) uint8 part labels from :func:`part_labels`.
    texture_seed : fixes the sock's own texture randomness (terry, floats).
    rng : per-render randomness (fuzz).
    px_per_mm : image scale; stitches smaller than about two pixels fade to their mean.
    difficulty : knobs ``texture_contrast``, ``inside_outside_contrast``, ``inside_dullness``,
        ``inside_fuzz_mm``, ``fuzz_strength``, ``inside_fuzz_factor``, ``float_share``,
        ``terry_strength``.
    wear : what wearing did to the sock (:class:`~sim.world.specs.SockWear`): faded dye, pills on
        the outside, thinned heel, toe and sole (:func:`apply_wear`).

    Returns
    -------
    (N, 3) float32 RGB in [0, 1].
    """
    n = s_mm.shape[0]
    if not (t_mm.shape == inside.shape == part.shape == (n,)):
        raise ValueError("s_mm, t_mm, inside and part need the same (N,) shape, got "
                         f"{s_mm.shape}, {t_mm.shape}, {inside.shape}, {part.shape}")
    d = difficulty
    s = s_mm.astype(np.float32)
    t = t_mm.astype(np.float32)
    wale = design.stitch_wale_mm
    course = wale * design.course_to_wale
    reinforced = (part == L.HEEL) | (part == L.TOE)
    dens = np.where(reinforced, np.float32(1.25), np.float32(1.0))   # denser stitches
    # a slow waviness of the columns, so they are not ruled lines
    wob = 0.25 * np.sin(s / 23.0 + texture_seed % 7) + 0.15 * np.sin(s / 7.3 + t / 31.0)
    u = t / wale * dens + wob
    v = s / course * dens
    is_rib = part == L.OPENING
    ur = t / (0.85 * wale)

    knit = knit_stitches(u, v)
    tex = knit.copy()
    c = np.float32(d.inside_outside_contrast)
    if inside.any():          # the inside's structures only where the inside shows
        ii = inside
        purl = purl_bumps(u[ii], v[ii])
        tile = terry_tile(int(texture_seed) % 100003, loop_mm=1.1 * wale)
        terry = sample_tile(tile, s[ii], t[ii])
        sole = sole_weight(shape, mode, s[ii], t[ii])
        terry_w = d.terry_strength * np.clip(sole + reinforced[ii].astype(np.float32), 0.0, 1.0)
        inside_tex = purl * (1 - terry_w) + terry * terry_w
        tex[ii] = c * inside_tex + (1 - c) * knit[ii]
    if is_rib.any():
        tex[is_rib] = rib(ur[is_rib], v[is_rib], columns=design.rib_columns, inside=inside[is_rib])
    tex = np.where(reinforced & ~inside, tex * 0.93, tex)
    # uneven yarn tension: every stitch a little lighter or darker
    irregular = hash01(np.floor(u).astype(np.int64), np.floor(v).astype(np.int64), texture_seed)
    tex = tex * (1.0 + np.float32(d.stitch_irregularity) * (2.0 * irregular - 1.0))
    # stitches below ~2 px per course are not resolved by the camera: fade towards flat
    resolve = np.clip((course * px_per_mm - 1.2) / 1.8, 0.0, 1.0)
    amp = np.float32(d.texture_contrast * resolve)
    tex = 1.0 + amp * (tex / np.float32(tex.mean() if n else 1.0) - 1.0)

    # toe seam: a raised ridge with small stitches, bulkier on the inside
    seam_d = toe_seam_distance(shape, s)
    seam_w = np.where(inside, 1.8, 1.1).astype(np.float32)
    ridge = np.exp(-(seam_d / seam_w) ** 2)
    ticks = 0.8 + 0.2 * np.sin(2 * np.pi * t / 1.6)
    tex = tex * (1 - 0.35 * ridge) + ridge * 0.35 * 1.15 * ticks

    # design: from the inside the yarns mix through, the colours dull and blur
    # (the mean of a few jittered samples: a soft blur of the design's edges)
    jitter = np.float32(d.inside_fuzz_mm) * inside.astype(np.float32)
    rgb, slot = design_colour(design, shape, s, t, part)
    if d.inside_fuzz_mm > 0 and inside.any():
        blurred = rgb.copy()
        for _ in range(_FUZZ_SAMPLES):
            ds = rng.normal(0.0, 1.0, n).astype(np.float32) * jitter
            dt = rng.normal(0.0, 1.0, n).astype(np.float32) * jitter
            blurred += design_colour(design, shape, s + ds, t + dt, part)[0]
        rgb = np.where(inside[:, None], blurred / (_FUZZ_SAMPLES + 1), rgb)
    grey = rgb @ _LUMA
    dull = np.float32(d.inside_dullness) * inside.astype(np.float32)
    rgb = rgb * (1 - 0.7 * dull[:, None]) + (grey * 0.7 * dull)[:, None]
    rgb = rgb * (1 - 0.25 * dull[:, None])

    # floats: on the inside of a patterned sock, the yarns not in use run across a few stitches
    if design.kind not in ("plain", "stripes") and d.float_share > 0:
        row = np.floor(v).astype(np.int64)
        seg_len = 3.0 + np.floor(hash01(row, 1, texture_seed) * 5.0)
        seg = np.floor((u + hash01(row, 2, texture_seed) * 10.0) / seg_len).astype(np.int64)
        present = (hash01(row, seg * 7 + 3, texture_seed) < d.float_share) & inside & (slot >= 0)
        fv = v - np.floor(v)
        strand = np.exp(-((fv - 0.55) / 0.2) ** 2) * present
        palette = np.array((design.base_rgb, *design.accent_rgb), dtype=np.float32)
        pick = 1 + (np.floor(hash01(row, seg, texture_seed + 1) * len(design.accent_rgb))).astype(np.int64)
        other = np.where(slot[:, None] == 0, palette[pick], palette[0])
        other = other * (1 - 0.7 * dull[:, None]) + (other @ _LUMA * 0.7 * dull)[:, None]
        w = (0.85 * c * strand)[:, None]
        rgb = rgb * (1 - w) + other * w
        tex = tex * (1 - 0.3 * strand * c) + 1.1 * 0.3 * strand * c

    if wear != NO_WEAR:
        rubbed = np.clip(reinforced.astype(np.float32) + sole_weight(shape, mode, s, t), 0.0, 1.0)
        rgb, tex = apply_wear(wear, rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed, inside=inside,
                              texture_seed=texture_seed)
    fuzz = np.float32(d.fuzz_strength) * np.where(inside, np.float32(d.inside_fuzz_factor), np.float32(1.0))
    # melange yarn: light and dark fibres, at the fibre (pixel) scale
    # (a pixel averages many fibres, so their spread shrinks with the pixel's size; ~0.1 mm fibres)
    fuzz = fuzz + np.float32(0.12 * design.heather * min(1.0, 0.1 * px_per_mm))
    noise = rng.normal(0.0, 1.0, n).astype(np.float32) * fuzz
    out = rgb * (tex + noise)[:, None]
    return soft_clip(out)


#: pills: one may sit in each cell of this size (mm), with a radius in this range (mm)
PILL_CELL_MM = 2.5
PILL_RADIUS_MM = (0.4, 0.9)


def apply_wear(wear: SockWear, rgb: np.ndarray, tex: np.ndarray, *, s_mm: np.ndarray,
               t_mm: np.ndarray, rubbed: np.ndarray, inside: np.ndarray,
               texture_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Wear on a sock's design colour and micro-texture.

    Parameters
    ----------
    wear : the sock's :class:`~sim.world.specs.SockWear`.
    rgb : (N, 3) float32 design colour in [0, 1]; tex : (N,) float32 micro-texture (mean ~1).
    s_mm, t_mm : (N,) material coordinates; rubbed : (N,) float in [0, 1], how much the foot rubs
        there (heel, toe, sole); inside : (N,) bool, the point shows the inside face.
    texture_seed : the sock's own seed (where its pills sit).

    Returns
    -------
    (rgb, tex) worn, same shapes and dtypes. Fading moves every colour towards a duller mid-light
    tone (dark dyes lighten, saturated ones grey, whites dull); thinning flattens and lightens the
    stitches where the foot rubs; pills (about 1 mm bobbles of loose fibre, flat and greyish,
    over the stitches) sit on the outside, ``wear.pilling`` times as dense as one per cell where
    it rubs most and a third of that elsewhere.
    """
    rgb = rgb.astype(np.float32, copy=True)
    tex = tex.astype(np.float32, copy=True)
    if wear.fade > 0:
        f = np.float32(wear.fade)
        grey = rgb @ _LUMA
        rgb = rgb * (1 - 0.6 * f) + (0.6 * f * grey)[:, None]
        rgb = rgb + 0.35 * f * (np.float32(0.7) - rgb)
    if wear.thinning > 0:
        w = (np.float32(wear.thinning) * rubbed).astype(np.float32)
        grey = rgb @ _LUMA
        rgb = rgb * (1 - 0.35 * w[:, None]) + (0.35 * w * (0.85 * grey + 0.1))[:, None]
        tex = 1.0 + (tex - 1.0) * (1 - 0.6 * w)
    if wear.pilling > 0:
        ci = np.floor(s_mm / PILL_CELL_MM).astype(np.int64)
        cj = np.floor(t_mm / PILL_CELL_MM).astype(np.int64)
        seed = int(texture_seed) + 5
        density = np.float32(wear.pilling) * (1 / 3 + 2 / 3 * rubbed)
        present = (hash01(ci, cj, seed) < density) & ~inside
        cs = (ci + 0.2 + 0.6 * hash01(ci, cj, seed + 1)) * PILL_CELL_MM
        ct = (cj + 0.2 + 0.6 * hash01(ci, cj, seed + 2)) * PILL_CELL_MM
        lo, hi = PILL_RADIUS_MM
        r = lo + (hi - lo) * hash01(ci, cj, seed + 3)
        dist = np.sqrt((s_mm - cs) ** 2 + (t_mm - ct) ** 2)
        w = (np.sqrt(np.clip(1.0 - dist / r, 0.0, 1.0)) * present).astype(np.float32)
        grey = rgb @ _LUMA
        pill = rgb * 0.75 + (0.25 * grey + 0.06)[:, None]
        rgb = rgb * (1 - 0.8 * w[:, None]) + pill * 0.8 * w[:, None]
        tex = tex * (1 - w) + w * (1.08 + 0.12 * hash01(ci, cj, seed + 4))
    return rgb, tex


def soft_clip(x: np.ndarray, *, knee: float = 0.8) -> np.ndarray:
    """Map values to [0, 1] with a smooth shoulder above ``knee`` (highlights keep their texture
    instead of clipping flat, as a camera's tone curve does)."""
    head = 1.0 - knee
    y = np.where(x > knee, knee + head * np.tanh((x - knee) / head), x)
    return np.clip(y, 0.0, 1.0).astype(np.float32)


def texture_patch(design: Design, shape: SockShape, *, mode: str, inside: bool,
                  centre_s_mm: float, centre_t_mm: float = 0.0, size_mm: float = 24.0,
                  px_per_mm: float, texture_seed: int = 0, rng: np.random.Generator | int = 0,
                  difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> np.ndarray:
    """A square close-up of the flat fabric around a material point, ``(n, n, 3)`` uint8 with
    ``n = round(size_mm * px_per_mm)``: s runs along the image's x, t along y. No form shading.
    For texture studies at high magnification without rendering the whole sock."""
    if size_mm <= 0 or px_per_mm <= 0:
        raise ValueError(f"size_mm and px_per_mm must be > 0, got {size_mm} and {px_per_mm}")
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    n = max(2, int(round(size_mm * px_per_mm)))
    offs = (np.arange(n, dtype=np.float32) - (n - 1) / 2) / np.float32(px_per_mm)
    tt, ss = np.meshgrid(offs + np.float32(centre_t_mm), offs + np.float32(centre_s_mm), indexing="ij")
    s, t = ss.ravel(), tt.ravel()
    part = part_labels(shape, mode, s, t)
    rgb = shade_sock(design, shape, mode=mode, s_mm=s, t_mm=t, inside=np.full(s.shape, bool(inside)),
                     part=part, texture_seed=texture_seed, rng=rng, px_per_mm=px_per_mm,
                     difficulty=difficulty)
    return (rgb.reshape(n, n, 3) * 255.0 + 0.5).astype(np.uint8)


def body_patches(spec, *, inside: bool, px_per_mm: float, size_mm: float = 24.0,
                 mode: str = "heel_up") -> list[np.ndarray]:
    """Two close-ups (:func:`texture_patch`) of a sock's plain body: mid-leg (between cuff and heel)
    and 40 % down the foot; each ``(n, n, 3)`` uint8."""
    sh = spec.shape
    return [texture_patch(spec.design, sh, mode=mode, inside=inside, centre_s_mm=s_mm,
                          size_mm=size_mm, px_per_mm=px_per_mm, texture_seed=spec.texture_seed)
            for s_mm in ((sh.cuff_length_mm + sh.leg_length_mm) / 2,
                         sh.leg_length_mm + sh.heel_size_mm + 0.4 * sh.foot_length_mm)]
