"""Fakes for the daemon's tests: pipeline stages (simple but real computations on the image) and a
transport that records what the daemon publishes.

The fake segmenter thresholds non-background pixels (the background is black) and returns one
SockRegion per connected component; the fake fitter puts the opening at the contour point with the
smallest x, the toe at the largest x and the heel at the lowest point,
with a response grid peaking at the opening.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import cv2
import numpy as np

from daemon.node.pipeline import Perceiver, Stages
from daemon.perception.types import Landmark, SockFit, SockRegion


@dataclass(frozen=True)
class FakeGrid:
    """A response grid like the sock model's (values, origin_px, cell_px)."""

    values: np.ndarray
    origin_px: tuple[float, float]
    cell_px: float


def fake_segment(rgb, *, px_per_mm):
    mask_all = rgb.max(axis=2) > 40
    n, labels = cv2.connectedComponents(mask_all.astype(np.uint8))
    regions = []
    for label in range(1, n):
        mask = labels == label
        area = int(mask.sum())
        if area < 50:
            continue
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(contours, key=len).reshape(-1, 2).astype(np.float64)
        ys, xs = np.nonzero(mask)
        regions.append(SockRegion(mask=mask, contour_px=contour,
                                  bbox_px=(int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1),
                                  area_px=area))
    return regions


def fake_bunched(rgb, region, *, px_per_mm):
    # green socks are "bunched"
    mean = rgb[region.mask].mean(axis=0)
    return float(mean[1] > mean[0] and mean[1] > mean[2])


def fake_inside_out(rgb, region, *, px_per_mm):
    mean = rgb[region.mask].mean(axis=0)
    p = float(mean[2] / (mean.sum() + 1e-9))  # blue socks are inside out
    return p, p > 0.5


def fake_fit(rgb, region, *, px_per_mm, mode):
    c = region.contour_px
    opening = c[np.argmin(c[:, 0])]
    toe = c[np.argmax(c[:, 0])]
    heel = c[np.argmax(c[:, 1])]
    lms = {"opening": Landmark(px=tuple(opening), theta_rad=np.pi, confidence=0.9),
           "toe": Landmark(px=tuple(toe), theta_rad=0.0, confidence=0.8),
           "heel": Landmark(px=tuple(heel), theta_rad=-np.pi / 2, confidence=0.7)}
    fit = SockFit(ok=True, mode=mode or "sideways", landmarks=lms, polygon_px=c[::10], cost=1.0)
    # a response grid over the bbox, 8 px cells, peaking at the opening
    x0, y0, x1, y1 = region.bbox_px
    gx, gy = np.meshgrid(np.arange(x0, x1, 8.0), np.arange(y0, y1, 8.0))
    values = np.exp(-((gx - opening[0]) ** 2 + (gy - opening[1]) ** 2) / (2 * 15.0 ** 2))
    return fit, {"sideways.opening": FakeGrid(values, (float(x0), float(y0)), 8.0)}


def fake_signature(rgb, mask, *, px_per_mm):
    mean = rgb[mask].mean(axis=0)
    return mean / (mean.sum() + 1e-9)


def fake_perceiver(**kwargs) -> Perceiver:
    return Perceiver(Stages(segment=fake_segment, inside_out=fake_inside_out, bunched=fake_bunched,
                            fit=fake_fit, signature=fake_signature), **kwargs)


def scene(colors=((200, 40, 40), (200, 40, 40), (40, 40, 200)), *, width=320, height=240):
    """Black image with one filled ellipse per colour, left to right."""
    img = np.zeros((height, width, 3), np.uint8)
    n = len(colors)
    for i, color in enumerate(colors):
        cx = int((i + 0.5) * width / n)
        cv2.ellipse(img, (cx, height // 2), (max(8, width // (3 * n)), height // 5), 15, 0, 360, color, -1)
    return img


@dataclass
class FakeTransport:
    """Records everything published, for tests: ``published`` is a list of ``(key, dict)``."""

    published: list[tuple[str, dict]] = field(default_factory=list)

    def publish(self, key: str, payload: bytes) -> None:
        self.published.append((key, json.loads(payload)))

    def on(self, key: str) -> list[dict]:
        return [msg for k, msg in self.published if k == key]
