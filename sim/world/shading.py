"""How the world's scenes look: cloth relief, lighting, soft shadows, glare and phone processing.

A sock is given a smooth height field (a flattened tube with rounded edges, wrinkles across the
knit, a fold line now and then, the bunched roll); the scene stacks the socks' heights on the
ground's (sheet folds) in occlusion order and lights the result with one soft key light plus
ambient light: Lambert shading of the normals, a little cloth sheen, cast shadows traced through
the height field, contact shadows (ambient occlusion) where cloth meets the ground, and the glare
of a lamp on glossy floors. All of it is switched by one frozen :class:`WorldLooks`; the named
presets are ``"classic"`` (the world before these looks: painted shading, byte for byte) and
``"photo"``.

Units: heights in mm, image scale ``px_per_mm``, angles in radians. Pure numpy + OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.world.difficulty import options_from_json, options_to_json

#: the backgrounds of the classic world (the data set's piles cycle over these)
CLASSIC_BACKGROUNDS = ("green_cloth", "grey_sheet", "light_floor")
#: every background kind the scene composer draws (``sim.world.scene.background_layers``)
BACKGROUND_KINDS = CLASSIC_BACKGROUNDS + ("white_sheet", "printed_sheet", "stone", "wood", "carpet")
PILE_LAYOUTS = ("scattered", "column")


@dataclass(frozen=True)
class WorldLooks:
    """The looks of the sock world's scenes (recorded in data set manifests).

    Attributes
    ----------
    name : the preset's name (``"classic"``, ``"photo"``, or a custom name).
    cloth_relief : socks get a height field lit by the scene's key light (instead of the painted
        edge and crease shading of the classic world); grounds get their folds as heights.
    sock_thickness_mm : ``(low, high)`` height of a flattened sock's middle above the ground, mm.
    edge_radius_mm : width of the rounded edge of the flattened tube, mm.
    wrinkle_height_mm : rms height of the cloth's wrinkles, mm.
    wrinkle_wavelength_mm : ``(low, high)`` wavelength of the wrinkles, mm.
    fold_share : share of flat socks with a fold line (a raised crease across the tube).
    key_elevation_rad : ``(low, high)`` elevation of the key light above the table, radians.
    key_wrap : softness of the key light (0 a point light; larger wraps light round the form).
    ambient : share of the light that comes from everywhere (sky, walls), in [0, 1].
    sheen : strength of the cloth's broad specular sheen (relative to white).
    shadow_softness_mm : blur of the cast shadows' edges (an area light's penumbra), mm.
    contact_shadow : darkening of the ground right beside a sock (ambient occlusion), in [0, 1].
    contact_radius_mm : reach of the contact shadow, mm.
    glare : strength of the lamp's glare on glossy grounds (stone, wood, marble), in [0, 1].
    backgrounds : the kinds the data set's piles cycle over (``BACKGROUND_KINDS``).
    pile_layout : ``"scattered"`` (no two socks touch) or ``"column"`` (socks lying across a
        column, touching and overlapping their neighbours, mates together, as in real piles).
    overlap_mm : ``(low, high)`` overlap of neighbours in a column pile, mm (negative: a gap).
    end_to_end_share : share of a column pile's socks that lie end to end with the previous one
        (in its row) rather than below it.
    optics_blur_px : ``(low, high)`` blur of the phone's lens and demosaicing, px, added in
        quadrature to ``WorldDifficulty.blur_sigma_px`` (cloth rendered per pixel is sharper than any
        camera sees it).
    oblique_share : share of scenes photographed by a hand-held phone at an angle instead of the
        overhead camera (a perspective view; the ground truth carries its homography).
    oblique_tilt_rad : ``(low, high)`` tilt of the oblique camera from straight down, radians.
    warmth_sd : spread of the colour temperature of the light (a shift along blue - amber),
        relative; phones' white balance leaves indoor light amber or cool.
    sharpen : strength of the phone's unsharp mask (halos at edges), 0 = none.
    chroma_noise : colour noise relative to the sensor noise (phones' noise is blotchy colour).
    """

    name: str = "classic"
    cloth_relief: bool = False
    sock_thickness_mm: tuple[float, float] = (3.0, 6.0)
    edge_radius_mm: float = 9.0
    wrinkle_height_mm: float = 1.2
    wrinkle_wavelength_mm: tuple[float, float] = (14.0, 40.0)
    fold_share: float = 0.3
    key_elevation_rad: tuple[float, float] = (0.7, 1.25)
    key_wrap: float = 0.4
    ambient: float = 0.4
    sheen: float = 0.03
    shadow_softness_mm: float = 2.5
    contact_shadow: float = 0.45
    contact_radius_mm: float = 5.0
    glare: float = 0.0
    backgrounds: tuple[str, ...] = CLASSIC_BACKGROUNDS
    pile_layout: str = "scattered"
    overlap_mm: tuple[float, float] = (-4.0, 14.0)
    end_to_end_share: float = 0.0
    optics_blur_px: tuple[float, float] = (0.0, 0.0)
    oblique_share: float = 0.0
    oblique_tilt_rad: tuple[float, float] = (0.17, 0.52)
    warmth_sd: float = 0.0
    sharpen: float = 0.0
    chroma_noise: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fold_share", "ambient", "contact_shadow", "glare", "oblique_share", "end_to_end_share"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"WorldLooks.{name} must be in [0, 1], got {value}")
        for name in ("edge_radius_mm", "wrinkle_height_mm", "key_wrap", "sheen", "shadow_softness_mm",
                     "contact_radius_mm", "warmth_sd", "sharpen", "chroma_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"WorldLooks.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("sock_thickness_mm", "wrinkle_wavelength_mm", "key_elevation_rad", "overlap_mm",
                     "optics_blur_px", "oblique_tilt_rad"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"WorldLooks.{name} must be a (low, high) pair, got {(lo, hi)}")
        if self.sock_thickness_mm[0] <= 0 or self.wrinkle_wavelength_mm[0] <= 0:
            raise ValueError("WorldLooks.sock_thickness_mm and wrinkle_wavelength_mm must be > 0, got "
                             f"{self.sock_thickness_mm} and {self.wrinkle_wavelength_mm}")
        if not (0.0 <= self.oblique_tilt_rad[0] and self.oblique_tilt_rad[1] < 1.2):
            raise ValueError(f"WorldLooks.oblique_tilt_rad must lie in [0, 1.2) rad, got {self.oblique_tilt_rad}")
        if not (0.0 < self.key_elevation_rad[0] and self.key_elevation_rad[1] <= np.pi / 2):
            raise ValueError(f"WorldLooks.key_elevation_rad must lie in (0, pi/2], got {self.key_elevation_rad}")
        unknown = set(self.backgrounds) - set(BACKGROUND_KINDS)
        if not self.backgrounds or unknown:
            raise ValueError(f"WorldLooks.backgrounds must be a non-empty subset of {BACKGROUND_KINDS}, "
                             f"got {self.backgrounds}")
        if self.pile_layout not in PILE_LAYOUTS:
            raise ValueError(f"WorldLooks.pile_layout must be one of {PILE_LAYOUTS}, got {self.pile_layout!r}")

    def to_json(self) -> dict:
        """The looks as a JSON-ready dict (tuples become lists)."""
        return options_to_json(self)

    @classmethod
    def from_json(cls, data: dict) -> "WorldLooks":
        """Inverse of :meth:`to_json`; unknown keys raise ``ValueError``."""
        return options_from_json(cls, data)


#: the world before these looks (painted shading, scattered socks on three grounds)
CLASSIC_LOOKS = WorldLooks()
#: scenes that look like the phone photographs in ``../shared/real-socks``
PHOTO_LOOKS = WorldLooks(
    name="photo", cloth_relief=True, glare=0.8,
    backgrounds=("grey_sheet", "white_sheet", "printed_sheet", "stone", "wood", "carpet",
                 "green_cloth", "light_floor"),
    pile_layout="column", end_to_end_share=0.2, optics_blur_px=(0.5, 1.0), oblique_share=0.3, warmth_sd=0.05, sharpen=0.5, chroma_noise=0.6)
LOOKS_PRESETS = {"classic": CLASSIC_LOOKS, "photo": PHOTO_LOOKS}


def looks_preset(name: str) -> WorldLooks:
    """The named preset (``LOOKS_PRESETS``)."""
    if name not in LOOKS_PRESETS:
        raise ValueError(f"unknown looks preset {name!r}; use one of {sorted(LOOKS_PRESETS)}")
    return LOOKS_PRESETS[name]


def smooth_noise(rng: np.random.Generator, size_wh: tuple[int, int], cells: float) -> np.ndarray:
    """Smooth noise (H, W) float32, zero mean, unit-ish spread: ``cells`` random values across the
    width, upsampled bicubically (``cells`` >= 2)."""
    w, h = size_wh
    cw = max(2, int(cells))
    ch = max(2, int(round(cells * h / w)))
    small = rng.normal(0.0, 1.0, (ch, cw)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def sock_relief_mm(alpha: np.ndarray, *, s_mm: np.ndarray, rolled: np.ndarray, heel: np.ndarray,
                   mode: str, fold_mm: float, px_per_mm: float, rng: np.random.Generator,
                   looks: WorldLooks) -> np.ndarray:
    """The height of one sock's cloth above the ground in its patch.

    Parameters
    ----------
    alpha : (H, W) bool, the sock's mask.
    s_mm : (H, W) float, material coordinate along the tube (valid where ``alpha``).
    rolled : (H, W) bool, the rolled-back part of a bunched sock (False elsewhere).
    heel : (H, W) bool, the heel cup (raised a little where it shows).
    mode : the sock's mode; ``fold_mm`` the bunched roll's fold (``ModeLayout.fold_mm``).
    px_per_mm : image scale; rng : draws thickness, wrinkles, the fold line.
    looks : thickness, edge radius, wrinkles, fold share.

    Returns
    -------
    (H, W) float32 mm, 0 off the sock, continuous at its edge.
    """
    if alpha.shape != s_mm.shape or alpha.shape != rolled.shape or alpha.shape != heel.shape:
        raise ValueError(f"alpha, s_mm, rolled and heel need one shape, got {alpha.shape}, "
                         f"{s_mm.shape}, {rolled.shape}, {heel.shape}")
    h, w = alpha.shape
    ppm = float(px_per_mm)
    a8 = alpha.astype(np.uint8)
    dist_mm = cv2.distanceTransform(a8, cv2.DIST_L2, 3) / ppm
    thick = rng.uniform(*looks.sock_thickness_mm)
    u = np.clip(dist_mm / looks.edge_radius_mm, 0.0, 1.0)
    height = thick * (1.0 - (1.0 - u) ** 2)                  # the flattened tube's rounded edge
    height += 0.25 * thick * (1.0 - np.exp(-dist_mm / 25.0))  # and a slight dome
    # wrinkles: soft isotropic bumps plus ridges across the knit (the tube bunches along its length)
    lam = rng.uniform(*looks.wrinkle_wavelength_mm)
    size_mm = max(h, w) / ppm
    bumps = smooth_noise(rng, (w, h), max(2.0, size_mm / lam * (w / max(h, w))))
    s = np.where(alpha, s_mm, 0.0).astype(np.float32)
    phase = smooth_noise(rng, (w, h), max(2.0, size_mm / 60.0 * (w / max(h, w))))
    ridges = np.sin(2 * np.pi * s / np.float32(lam * 1.3) + 2.0 * phase)
    wrinkles = looks.wrinkle_height_mm * (0.7 * bumps + 0.7 * ridges)
    height += wrinkles * np.clip(dist_mm / 4.0, 0.0, 1.0)      # wrinkles fade at the edge
    extra = np.zeros_like(height)
    if mode == "bunched":
        # two more layers over the rolled part, a fat roll at the fold and a rim at the opening
        rolled_f = cv2.GaussianBlur(rolled.astype(np.float32), (0, 0), 2.0 * ppm)
        x = np.where(rolled, 2 * fold_mm - s_mm, s_mm)
        roll = np.exp(-((x - fold_mm) / 7.0) ** 2) * alpha
        extra += thick * (0.8 * rolled_f + 0.6 * roll)
    elif rng.random() < looks.fold_share:
        s_fold = rng.uniform(np.min(s_mm[alpha]), np.max(s_mm[alpha])) if alpha.any() else 0.0
        extra += 0.5 * thick * np.exp(-np.abs(s - s_fold) / 4.0) * alpha
    if heel.any():
        extra += 0.35 * thick * cv2.GaussianBlur(heel.astype(np.float32), (0, 0), 4.0 * ppm)
    height += extra * u                                        # every layer meets the ground rounded
    height = np.where(alpha, np.maximum(height, 0.0), 0.0).astype(np.float32)
    return cv2.GaussianBlur(height, (0, 0), max(0.5 * ppm, 0.5))


@dataclass(frozen=True)
class KeyLight:
    """The scene's key light: direction (towards the light) and colour gain."""

    azimuth_rad: float
    elevation_rad: float
    rgb_gain: tuple[float, float, float]

    @property
    def direction(self) -> np.ndarray:
        """(3,) float32 unit vector towards the light, image axes (x right, y down, z up)."""
        ce = np.cos(self.elevation_rad)
        return np.array([ce * np.cos(self.azimuth_rad), ce * np.sin(self.azimuth_rad),
                         np.sin(self.elevation_rad)], dtype=np.float32)


def sample_key_light(rng: np.random.Generator, looks: WorldLooks) -> KeyLight:
    """A key light for one scene: random azimuth, elevation in ``looks.key_elevation_rad``, colour
    temperature shifted along blue - amber by ``looks.warmth_sd`` (a little towards amber)."""
    az = float(rng.uniform(-np.pi, np.pi))
    el = float(rng.uniform(*looks.key_elevation_rad))
    # indoor lamps leave phone photos a little amber more often than blue
    warm = float(np.clip(rng.normal(0.4 * looks.warmth_sd, looks.warmth_sd), -0.2, 0.2)) \
        if looks.warmth_sd > 0 else 0.0
    gain = (1.0 + warm, 1.0 + 0.2 * warm, 1.0 - warm)
    return KeyLight(azimuth_rad=az, elevation_rad=el, rgb_gain=gain)


def light_relief(albedo: np.ndarray, height_mm: np.ndarray, *, px_per_mm: float, light: KeyLight,
                 looks: WorldLooks, gloss: np.ndarray | None = None,
                 glare: np.ndarray | None = None) -> np.ndarray:
    """Light a height field's surface with the key light and ambient light.

    Parameters
    ----------
    albedo : (H, W, 3) float32 in [0, 1], the surface colour.
    height_mm : (H, W) float32 mm, the surface's height (ground and cloth).
    px_per_mm : image scale; light : the key light; looks : ambient, wrap, sheen, shadows.
    gloss : (H, W) float32 in [0, 1] or None, how mirror-like the surface is (lamp glare).
    glare : (H, W) float32 >= 0 or None, the lamp's reflection over the image (where gloss is 1).

    Returns
    -------
    (H, W, 3) float32 radiance (1 = white lit flat), before the camera.
    """
    if albedo.ndim != 3 or albedo.shape[:2] != height_mm.shape:
        raise ValueError(f"albedo (H, W, 3) and height_mm (H, W) must match, got {albedo.shape} "
                         f"and {height_mm.shape}")
    h, w = height_mm.shape
    ppm = float(px_per_mm)
    hgt = height_mm.astype(np.float32)
    # normals from the height's gradient (mm per mm)
    gx = cv2.Sobel(hgt, cv2.CV_32F, 1, 0, ksize=3) * np.float32(ppm / 8.0)
    gy = cv2.Sobel(hgt, cv2.CV_32F, 0, 1, ksize=3) * np.float32(ppm / 8.0)
    inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
    lx, ly, lz = (float(v) for v in light.direction)
    ndotl = (-gx * lx - gy * ly + lz) * inv
    wrap = np.float32(looks.key_wrap)
    diffuse = np.maximum(ndotl + wrap, 0.0) / np.float32(lz + wrap)
    # cast shadows and contact shadows are smooth: traced at about 1 px per mm
    q = max(1, int(round(ppm)))
    sw, sh = max(2, w // q), max(2, h // q)
    small = cv2.resize(hgt, (sw, sh), interpolation=cv2.INTER_AREA)
    mm_per_px = q / ppm
    tan_el = np.tan(light.elevation_rad)
    reach_mm = max(float(small.max() - small.min()), 1.0) / max(tan_el, 0.05)
    n_steps = int(min(24, max(2, np.ceil(reach_mm / mm_per_px))))
    step_px = reach_mm / mm_per_px / n_steps
    occl = np.zeros_like(small)
    dx, dy = np.cos(light.azimuth_rad), np.sin(light.azimuth_rad)
    for k in range(1, n_steps + 1):
        d = k * step_px
        shift = np.float32([[1, 0, -d * dx], [0, 1, -d * dy]])   # sample towards the light
        ahead = cv2.warpAffine(small, shift, (sw, sh), borderMode=cv2.BORDER_REPLICATE)
        occl = np.maximum(occl, ahead - small - np.float32(d * mm_per_px * tan_el))
    shadow = np.clip(occl / 1.5, 0.0, 1.0)
    shadow = cv2.GaussianBlur(shadow, (0, 0), max(looks.shadow_softness_mm / mm_per_px, 0.5))
    around = cv2.GaussianBlur(small, (0, 0), max(looks.contact_radius_mm / mm_per_px, 0.5))
    scale_mm = np.float32(max(looks.sock_thickness_mm[1], 1.0) * 0.5)
    occlusion = looks.contact_shadow * np.clip((around - small) / scale_mm, 0.0, 1.0)
    shadow = cv2.resize(shadow, (w, h), interpolation=cv2.INTER_LINEAR)
    occlusion = cv2.resize(occlusion, (w, h), interpolation=cv2.INTER_LINEAR)
    amb = np.float32(looks.ambient)
    direct = (1.0 - amb) * diffuse * (1.0 - shadow)
    radiance = albedo * (amb * (1.0 - occlusion) + direct)[:, :, None]
    radiance = radiance * np.asarray(light.rgb_gain, dtype=np.float32)[None, None, :]
    if looks.sheen > 0:
        hx, hy, hz = lx, ly, lz + 1.0
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        ndoth = np.maximum((-gx * hx - gy * hy + hz) * inv / np.float32(hn), 0.0)
        ndoth *= ndoth
        ndoth *= ndoth
        ndoth *= ndoth                                       # a broad lobe: (n.h)^8
        radiance += (np.float32(looks.sheen) * ndoth * (1.0 - shadow))[:, :, None]
    if gloss is not None and glare is not None and looks.glare > 0:
        g = np.float32(looks.glare) * gloss * glare * (1.0 - shadow)
        radiance = radiance + (1.0 - radiance) * np.clip(g, 0.0, 1.0)[:, :, None]
    return radiance


def lamp_glare(rng: np.random.Generator, size_wh: tuple[int, int]) -> np.ndarray:
    """The reflection of lamps and windows in a glossy floor as seen by the camera: one to three
    soft, elongated blobs of ``(H, W)`` float32 in [0, 1]. Its size depends on the camera's
    distance, not the floor's scale, so it is drawn in image units."""
    w, h = size_wh
    diag = float(np.hypot(w, h))
    sw, sh = max(2, w // 8), max(2, h // 8)
    yy, xx = np.mgrid[0:sh, 0:sw].astype(np.float32) * 8.0
    out = np.zeros((sh, sw), np.float32)
    for k in range(int(rng.integers(1, 4))):
        cx, cy = rng.uniform(-0.1, 1.1) * w, rng.uniform(-0.1, 1.1) * h
        sx = rng.uniform(0.03, 0.12) * diag
        sy = sx * rng.uniform(0.4, 1.0)
        a = rng.uniform(0, np.pi)
        ex = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
        ey = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
        peak = rng.uniform(0.5, 1.0) if k == 0 else rng.uniform(0.2, 0.6)
        out = np.maximum(out, peak * np.exp(-0.5 * ((ex / sx) ** 2 + (ey / sy) ** 2)))
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)


#: a phone's main camera: horizontal field of view of about 70 degrees
PHONE_FOCAL_PER_WIDTH = 0.73


def oblique_homography(rng: np.random.Generator, size_wh: tuple[int, int], tilt_rad: float) -> np.ndarray:
    """The homography (3, 3) float64 from the overhead image to a phone's view of the same ground
    tilted by ``tilt_rad`` about a random horizontal axis (a camera rotated about its centre sees a
    plane through exactly this map), re-aimed at the ground's centre and zoomed just enough that
    every pixel of the view sees the overhead image."""
    w, h = size_wh
    f = PHONE_FOCAL_PER_WIDTH * w
    k = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], dtype=np.float64)
    az = rng.uniform(0, 2 * np.pi)
    rot, _ = cv2.Rodrigues(np.array([np.cos(az), np.sin(az), 0.0]) * float(tilt_rad))
    hom = k @ rot @ np.linalg.inv(k)
    c = hom @ np.array([w / 2, h / 2, 1.0])              # keep the ground's centre in the middle
    hom = np.array([[1, 0, w / 2 - c[0] / c[2]], [0, 1, h / 2 - c[1] / c[2]], [0, 0, 1]]) @ hom
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], dtype=np.float64).T
    for zoom in np.arange(1.0, 4.0, 0.02):
        z = np.array([[zoom, 0, (1 - zoom) * w / 2], [0, zoom, (1 - zoom) * h / 2], [0, 0, 1]])
        full = z @ hom
        back = np.linalg.solve(full, corners)
        back = back[:2] / back[2]
        if np.all(back[0] >= 0) and np.all(back[0] <= w - 1) and np.all(back[1] >= 0) and np.all(back[1] <= h - 1):
            return full / full[2, 2]
    raise ValueError(f"a tilt of {tilt_rad} rad leaves no view of the ground; use a smaller oblique_tilt_rad")


def phone_processing(img: np.ndarray, *, rng: np.random.Generator, noise: np.ndarray,
                     sigma: float, looks: WorldLooks) -> np.ndarray:
    """What a phone's pipeline adds after the sensor: blotchy colour noise and an unsharp mask.

    Parameters
    ----------
    img : (H, W, 3) float32 in [0, 1] (after the sensor's own noise).
    rng : draws the sharpening strength; noise : (H, W, 3) float32 standard normal field.
    sigma : the sensor's read noise (in [0, 1] units); looks : ``chroma_noise``, ``sharpen``.

    Returns
    -------
    (H, W, 3) float32.
    """
    if looks.chroma_noise > 0:
        h, w = img.shape[:2]
        small = cv2.resize(noise, (max(2, w // 4), max(2, h // 4)), interpolation=cv2.INTER_AREA)
        small -= small.mean(axis=2, keepdims=True)            # colour only, no luminance
        blotch = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        img = img + np.float32(looks.chroma_noise * sigma * 4.0) * blotch
    if looks.sharpen > 0:
        amount = np.float32(looks.sharpen * rng.uniform(0.5, 1.5))
        img = img + amount * (img - cv2.GaussianBlur(img, (0, 0), 1.2))
    return img
