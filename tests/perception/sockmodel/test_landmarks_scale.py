"""Socks seen finer than the fit's working scale are fitted on a resampled copy (issue 15)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from daemon.perception.sockmodel import geometry as geo
from daemon.perception.sockmodel.model import FitSettings, SockModelFitter, region_from_mask, resampled_box

PPM = 6.0


def bent_sock(ppm: float, shape_hw=(1600, 2200)):
    """A sideways tube (opening left, toe right, heel below) drawn at ``ppm``, and its params."""
    o = np.array([400.0, 1000.0])
    j = o + 120.0 * ppm * np.array([1.0, 0.0])
    t = j + 130.0 * ppm * np.array([np.cos(-0.6), np.sin(-0.6)])
    params = np.array([t[0], t[1], j[0], j[1], o[0], o[1], 0.4 * 80 * ppm, 80.0 * ppm])
    assert geo.tube_legal(params[None], heel_sign=1.0, px_per_mm=ppm)[0]
    poly, _, lms = geo.tube_polygon(params[None], heel_sign=1.0, inset_px=6.0 * ppm)
    mask = np.zeros(shape_hw, np.uint8)
    cv2.fillPoly(mask, [np.round(poly[0]).astype(np.int32)], 1)
    return mask.astype(bool), {n: v[0] for n, v in lms.items()}


def test_resampled_box_maps_back_onto_the_image():
    mask, _ = bent_sock(PPM)
    region = region_from_mask(mask)
    assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
    rgb = np.zeros(mask.shape + (3,), np.uint8)
    small, small_region, offset = resampled_box(rgb, region, scale=0.25)
    assert small.shape[:2] == small_region.mask.shape
    assert small_region.area_px == pytest.approx(region.area_px * 0.25 ** 2, rel=0.02)
    back = small_region.contour_px / 0.25 + offset
    # every mapped contour point lies within a small pixel of the full-size outline
    edge = cv2.Canny(mask.view(np.uint8) * 255, 1, 1) > 0
    dist = cv2.distanceTransform((~edge).view(np.uint8), cv2.DIST_L2, 5)
    ix = np.clip(np.round(back).astype(int), 0, np.array(mask.shape[::-1]) - 1)
    assert np.percentile(dist[ix[:, 1], ix[:, 0]], 95) <= 1.0 / 0.25
    with pytest.raises(ValueError, match="scale"):
        resampled_box(rgb, region, scale=1.5)


def test_fine_socks_are_fitted_at_the_working_scale_in_image_pixels():
    mask, truth = bent_sock(PPM)
    region = region_from_mask(mask)
    rgb = np.repeat(np.where(mask, 200, 40).astype(np.uint8)[..., None], 3, axis=2)
    resampled = SockModelFitter(None)
    assert resampled.settings.max_work_px_per_mm < PPM
    fits, obs = resampled.fit_models(rgb, region, px_per_mm=PPM, mode="sideways")
    assert obs.px_per_mm == pytest.approx(PPM)
    assert obs.crop_scale == pytest.approx(resampled.settings.max_work_px_per_mm / PPM)
    fit = resampled.to_sock_fit(fits, obs, rgb, region, mode="sideways")
    direct = SockModelFitter(None, settings=replace(FitSettings(), max_work_px_per_mm=None)).fit(
        rgb, region, px_per_mm=PPM, mode="sideways")
    assert fit.ok and direct.ok and fit.mode == direct.mode == "sideways"
    for name in ("opening", "heel", "toe"):
        # in image pixels, within a few mm of the drawn landmarks, as the full-size fit is
        err_mm = np.linalg.norm(np.array(fit.landmarks[name].px) - truth[name]) / PPM
        err_direct_mm = np.linalg.norm(np.array(direct.landmarks[name].px) - truth[name]) / PPM
        assert err_mm < 8.0 and err_mm < err_direct_mm + 4.0, (name, err_mm, err_direct_mm)
    # the outline lies on the sock's contour in image pixels
    d = obs.distance.sample(fit.polygon_px)
    assert np.median(d) / PPM < 3.0
