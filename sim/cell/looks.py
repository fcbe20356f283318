"""Sock looks for the simulator from the procedural sock world (``sim.world``)."""

from __future__ import annotations

import numpy as np

from sim.cell.rules import SockLook


def world_looks(*, px_per_mm: float, supersample: int = 2):
    """A ``looks(spec, mode, inside_out) -> SockLook`` provider backed by ``sim.world.sock_texture``.

    The texture is drawn ``supersample`` times finer than the camera's scale on the table
    (``px_per_mm``) and area-averaged down to it, so TinyRenderer samples it about one texel per
    pixel and each texel holds what a camera pixel integrates over its footprint (point-sampling
    the knit at the pixel scale aliases the stitches into a texture no camera sees). Each
    (sock, mode, side) is deterministic (seeded by the spec's texture seed).
    """
    if not px_per_mm > 0:
        raise ValueError(f"px_per_mm must be > 0, got {px_per_mm}")
    if int(supersample) != supersample or supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample}")
    import cv2

    from sim.world.render import sock_texture

    def looks(spec, mode: str, inside_out: bool) -> SockLook:
        tex = sock_texture(spec, mode=mode, inside_out=bool(inside_out),
                           px_per_mm=px_per_mm * supersample,
                           rng=int(spec.texture_seed) + 7919 * int(bool(inside_out)))
        rgba = tex.rgba
        if supersample > 1:
            height, width = rgba.shape[:2]
            size = (max(1, round(width / supersample)), max(1, round(height / supersample)))
            rgba = cv2.resize(rgba, size, interpolation=cv2.INTER_AREA)
        scale = rgba.shape[1] / tex.rgba.shape[1]   # texture px per supersampled px
        texture_px_per_mm = tex.px_per_mm * scale
        # pixel centres at integers: a centre c in the fine texture lands at (c + 0.5) * scale - 0.5
        origin_px = ((tex.origin_px[0] + 0.5) * scale - 0.5, (tex.origin_px[1] + 0.5) * scale - 0.5)
        landmarks = {k: np.asarray(v, dtype=np.float64).reshape(2) for k, v in tex.landmarks_mm.items()}
        origin_mm = (-float(origin_px[0]) / texture_px_per_mm, -float(origin_px[1]) / texture_px_per_mm)
        return SockLook(outline_mm=np.asarray(tex.outline_mm, dtype=np.float64),
                        landmarks_mm=landmarks, rgba=rgba, origin_mm=origin_mm,
                        px_per_mm=float(texture_px_per_mm))

    return looks
