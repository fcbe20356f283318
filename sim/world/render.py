"""Render one sock (any mode, either face out) into an image patch with its ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.world import labels as L
from sim.world.appearance import hash01, part_labels, shade_sock
from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty
from sim.world.geometry import (LANDMARK_NAMES, ModeLayout, SmoothDeformation, SockPose,
                                check_mode, frame_extent_mm, landmarks_mm, layout_mode,
                                plane_to_material)
from sim.world.shading import CLASSIC_LOOKS, WorldLooks, sock_relief_mm
from sim.world.specs import SockSpec, as_generator

_OUTLINE_GRID_MM = 1.0


@dataclass(frozen=True)
class RenderedSock:
    """One rendered sock in its own patch (pixel ``(0, 0)`` of the patch is its top-left corner).

    Attributes
    ----------
    rgb : (H, W, 3) uint8, the sock's colour (undefined where ``alpha`` is False).
    alpha : (H, W) bool, the sock's mask.
    labels : (H, W) uint8, micro-texture labels (``sim.world.labels``; 0 off the sock).
    side : (H, W) uint8, visible face: 1 outside, 2 inside, 0 off the sock.
    landmarks_px : {"opening", "heel", "toe"} -> (2,) float64 (x, y) in the patch.
    landmarks_mm : the same in the sock frame (mm, undeformed).
    landmarks_visible : name -> bool (a heel facing the table, or under a bunched roll, is hidden).
    outline_mm : (N, 2) float64, the sock's outline in the sock frame (mm, undeformed).
    outline_px : (M, 2) float64, the outline of ``alpha`` in the patch.
    pose : SockPose mapping the sock frame to patch pixels.
    spec, mode, inside_out, px_per_mm : what was rendered.
    height_mm : (H, W) float32 mm, the cloth's height above the ground (``WorldLooks.cloth_relief``;
        ``rgb`` is then the unlit colour), or None (classic: ``rgb`` carries painted shading).
    """

    rgb: np.ndarray
    alpha: np.ndarray
    labels: np.ndarray
    side: np.ndarray
    landmarks_px: dict[str, np.ndarray]
    landmarks_mm: dict[str, np.ndarray]
    landmarks_visible: dict[str, bool]
    outline_mm: np.ndarray
    outline_px: np.ndarray
    pose: SockPose
    spec: SockSpec
    mode: str
    inside_out: bool
    px_per_mm: float
    layout: ModeLayout
    height_mm: np.ndarray | None = None


def frame_outline_mm(layout: ModeLayout, *, grid_mm: float = _OUTLINE_GRID_MM) -> np.ndarray:
    """The sock's outer outline in the sock frame, ``(N, 2)`` float64 mm (counter-clockwise as
    seen with y down, last point != first), traced on a ``grid_mm`` raster."""
    x0, y0, x1, y1 = frame_extent_mm(layout)
    xs = np.arange(x0, x1, grid_mm)
    ys = np.arange(y0, y1, grid_mm)
    gx, gy = np.meshgrid(xs, ys)
    valid = plane_to_material(layout, gx, gy).valid
    return _largest_contour(valid).astype(np.float64) * grid_mm + np.array([x0, y0])


def _largest_contour(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise ValueError("the sock has no visible pixels (is px_per_mm too small?)")
    c = max(contours, key=cv2.contourArea)
    return c[:, 0, :].astype(np.float64)


def _deformation(deform, *, mode: str, rng: np.random.Generator,
                 difficulty: WorldDifficulty) -> SmoothDeformation:
    if deform is None or deform is False:
        return SmoothDeformation.identity()
    if isinstance(deform, SmoothDeformation):
        return deform
    if deform == "random" or deform is True:
        amp = difficulty.bunched_deform_mm if mode == "bunched" else difficulty.deform_mm
        return SmoothDeformation.random(rng=rng, amplitude_mm=amp,
                                        wavelength_mm=difficulty.deform_wavelength_mm)
    if isinstance(deform, (int, float)) and not isinstance(deform, bool):
        return SmoothDeformation.random(rng=rng, amplitude_mm=float(deform),
                                        wavelength_mm=difficulty.deform_wavelength_mm)
    raise ValueError(f"deform must be None, 'random', an amplitude in mm or a SmoothDeformation, "
                     f"got {deform!r}")


def sock_layout(spec: SockSpec, mode: str, *,
                difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> ModeLayout:
    """The sock laid out in ``mode``; a bunched sock's share and looseness come from its texture
    seed (``difficulty.bunched_share_spread``, ``bunched_looseness``), so one sock bunches the same
    way in the data set, its ground truth and the simulator."""
    if mode != "bunched":
        return layout_mode(spec.shape, mode, bunched_inside_share=difficulty.bunched_inside_share)
    u_share = float(hash01(np.int64(spec.texture_seed), 11, 2027))
    u_loose = float(hash01(np.int64(spec.texture_seed), 13, 2027))
    share = difficulty.bunched_inside_share + difficulty.bunched_share_spread * (2.0 * u_share - 1.0)
    lo, hi = difficulty.bunched_looseness
    return layout_mode(spec.shape, mode, bunched_inside_share=share,
                       bunched_looseness=lo + (hi - lo) * u_loose)


def render_sock(spec: SockSpec, *, mode: str, inside_out: bool, px_per_mm: float,
                rotation_rad: float = 0.0, reflect: bool = False, deform="random",
                rng: np.random.Generator | int,
                difficulty: WorldDifficulty = DEFAULT_DIFFICULTY,
                looks: WorldLooks = CLASSIC_LOOKS) -> RenderedSock:
    """Render one sock into a tight patch.

    Parameters
    ----------
    spec : SockSpec
    mode : "sideways", "heel_up", "heel_down" or "bunched".
    inside_out : the sock is turned inside out (its inside face shows; a bunched sock's rolled part
        then shows the outside).
    px_per_mm : float > 0, image scale.
    rotation_rad : in-plane rotation, counter-clockwise as seen.
    reflect : mirror the sock (a left / right sock).
    deform : "random" (drawn with ``difficulty.deform_mm`` or ``bunched_deform_mm``), None (rigid),
        an amplitude in mm, or a ``SmoothDeformation``.
    rng : numpy Generator or int seed (deformation, fuzz).
    difficulty : the world's knobs.
    looks : with ``cloth_relief`` the sock gets a height field (``height_mm``) for the scene's
        light instead of painted shading (``sim.world.shading``).

    Returns
    -------
    RenderedSock
    """
    check_mode(mode)
    if not np.isfinite(px_per_mm) or px_per_mm <= 0:
        raise ValueError(f"px_per_mm must be a positive number, got {px_per_mm}")
    if px_per_mm > 20:
        raise ValueError(f"px_per_mm must be at most 20 (a sock would be thousands of px), got {px_per_mm}")
    rng = as_generator(rng)
    layout = sock_layout(spec, mode, difficulty=difficulty)
    deformation = _deformation(deform, mode=mode, rng=rng, difficulty=difficulty)
    outline_mm = frame_outline_mm(layout)
    pose = SockPose(px_per_mm=float(px_per_mm), rotation_rad=float(rotation_rad), reflect=bool(reflect),
                    deformation=deformation)
    outline_img = pose.to_image(outline_mm)
    lo = np.floor(outline_img.min(axis=0)) - 4
    hi = np.ceil(outline_img.max(axis=0)) + 4
    pose = SockPose(px_per_mm=pose.px_per_mm, rotation_rad=pose.rotation_rad, reflect=pose.reflect,
                    deformation=deformation, origin_px=(float(-lo[0]), float(-lo[1])))
    width, height = int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1
    fx, fy = _frame_coordinates(pose, width, height)
    mat = plane_to_material(layout, fx, fy)
    alpha = mat.valid
    s = mat.s[alpha]
    t = mat.t[alpha]
    inside = mat.flipped[alpha] ^ bool(inside_out)
    part = part_labels(spec.shape, mode, s, t)
    colour = shade_sock(spec.design, spec.shape, mode=mode, s_mm=s, t_mm=t, inside=inside, part=part,
                        texture_seed=spec.texture_seed, rng=rng, px_per_mm=px_per_mm,
                        difficulty=difficulty, wear=spec.wear)
    labels = np.zeros((height, width), dtype=np.uint8)
    labels[alpha] = part
    rgb = np.zeros((height, width, 3), dtype=np.float32)
    relief = None
    if looks.cloth_relief:
        rgb[alpha] = colour
        relief = sock_relief_mm(alpha, s_mm=np.where(alpha, mat.s, 0.0), rolled=alpha & mat.flipped,
                                heel=(labels == L.HEEL) & (mode == "heel_up"), mode=mode,
                                fold_mm=layout.fold_mm, px_per_mm=px_per_mm, rng=rng, looks=looks)
    else:
        shading = _shading(alpha, mat, layout, px_per_mm=px_per_mm, rng=rng, difficulty=difficulty)
        rgb[alpha] = colour * shading[alpha][:, None]
    side = np.zeros((height, width), dtype=np.uint8)
    side[alpha] = np.where(inside, L.SIDE_INSIDE, L.SIDE_OUTSIDE)
    marks = landmarks_mm(layout)
    lm_mm = {k: np.array(marks[k]["mm"]) for k in LANDMARK_NAMES}
    lm_px = {k: pose.to_image(lm_mm[k])[0] for k in LANDMARK_NAMES}
    return RenderedSock(
        rgb=np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8), alpha=alpha, labels=labels, side=side,
        landmarks_px=lm_px, landmarks_mm=lm_mm,
        landmarks_visible={k: marks[k]["visible"] for k in LANDMARK_NAMES},
        outline_mm=outline_mm, outline_px=_largest_contour(alpha), pose=pose, spec=spec, mode=mode,
        inside_out=bool(inside_out), px_per_mm=float(px_per_mm), layout=layout, height_mm=relief)


def _frame_coordinates(pose: SockPose, width: int, height: int, *, step_px: int = 8):
    """Sock-frame coordinates (mm) of every patch pixel. The map is smooth (affine plus a
    deformation of wavelength >> step), so it is solved on a coarse grid and interpolated."""
    nx = width // step_px + 2
    ny = height // step_px + 2
    gx, gy = np.meshgrid(np.arange(nx, dtype=np.float64) * step_px,
                         np.arange(ny, dtype=np.float64) * step_px)
    cx, cy = pose.to_frame(gx, gy)
    # pixel (i, j) of the patch -> coarse cell coordinates (i / step, j / step)
    scale = np.float32([[1.0 / step_px, 0, 0], [0, 1.0 / step_px, 0]])
    out = []
    for coarse in (cx, cy):
        out.append(cv2.warpAffine(coarse.astype(np.float32), scale, (width, height),
                                  flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE))
    return out[0], out[1]


def _shading(alpha: np.ndarray, mat, layout: ModeLayout, *, px_per_mm: float,
             rng: np.random.Generator, difficulty: WorldDifficulty) -> np.ndarray:
    """Brightness of the cloth from its form: darker towards the edges of the flattened tube, low
    creases, and for a bunched sock the shadowed roll at its fold and beyond the rolled rim."""
    h, w = alpha.shape
    dist_mm = cv2.distanceTransform(alpha.astype(np.uint8), cv2.DIST_L2, 3) / px_per_mm
    edge = 1.0 - difficulty.edge_shading * np.exp(-dist_mm / 8.0)
    cell_px = 25.0 * px_per_mm       # creases some 25 mm apart
    small = rng.normal(0.0, 1.0, (max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2))).astype(np.float32)
    crease = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    shade = edge * (1.0 + difficulty.wrinkle_shading * crease)
    if layout.mode == "bunched":
        fold = layout.fold_mm
        x = np.where(mat.flipped, 2 * fold - mat.s, mat.s)
        roll = np.exp(-((x - fold) / 6.0) ** 2)
        rim_shadow = np.where(x > 2 * fold, np.exp(-(x - 2 * fold) / 4.0), 0.0)
        shade = shade * (1.0 - layout.roll_shade * roll) * (1.0 - 1.4 * layout.roll_shade * rim_shadow)
    return shade.astype(np.float32)


@dataclass(frozen=True)
class SockTexture:
    """A sock's texture in its own frame, for the simulator's textured mesh.

    Attributes
    ----------
    rgba : (H, W, 4) uint8, colour and mask (A = 255 on the sock, 0 off it).
    outline_mm : (N, 2) float64, the outline in the sock frame (mm), counter-clockwise as seen
        with y down, simplified to about 0.5 mm.
    landmarks_mm : {"opening", "heel", "toe"} -> (2,) float64 in the sock frame.
    landmarks_visible : name -> bool.
    px_per_mm : the texture's scale.
    origin_px : (x, y) texture pixel of the sock frame's origin: frame point ``(x_mm, y_mm)`` lies at
        texture pixel ``origin_px + px_per_mm * (x_mm, y_mm)`` (pixel centres at integers).
    labels, side : (H, W) uint8 micro-texture labels and visible face.
    """

    rgba: np.ndarray
    outline_mm: np.ndarray
    landmarks_mm: dict[str, np.ndarray]
    landmarks_visible: dict[str, bool]
    px_per_mm: float
    origin_px: tuple[float, float]
    labels: np.ndarray
    side: np.ndarray

    def uv_of(self, points_mm: np.ndarray) -> np.ndarray:
        """Texture coordinates in [0, 1] of sock-frame points ``(N, 2)`` mm: ``u`` to the right,
        ``v`` down the image rows (flip ``v`` for OpenGL-style bottom-up textures)."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        h, w = self.rgba.shape[:2]
        px = p * self.px_per_mm + np.asarray(self.origin_px)
        return np.stack([(px[:, 0] + 0.5) / w, (px[:, 1] + 0.5) / h], axis=1)


def sock_texture(spec: SockSpec, *, mode: str, inside_out: bool, px_per_mm: float,
                 rng: np.random.Generator | int = 0,
                 difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> SockTexture:
    """The sock's texture in its own (undeformed, unrotated) frame; see :class:`SockTexture`."""
    r = render_sock(spec, mode=mode, inside_out=inside_out, px_per_mm=px_per_mm, rotation_rad=0.0,
                    reflect=False, deform=None, rng=rng, difficulty=difficulty)
    rgba = np.dstack([r.rgb, np.where(r.alpha, 255, 0).astype(np.uint8)])
    simple = cv2.approxPolyDP(r.outline_mm.astype(np.float32).reshape(-1, 1, 2), 0.5, True)[:, 0, :]
    return SockTexture(rgba=rgba, outline_mm=simple.astype(np.float64), landmarks_mm=r.landmarks_mm,
                       landmarks_visible=r.landmarks_visible, px_per_mm=r.px_per_mm,
                       origin_px=r.pose.origin_px, labels=r.labels, side=r.side)
