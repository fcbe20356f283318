"""The scale of uncalibrated frames from the socks' widths, and the region flags it goes with."""

import numpy as np
import pytest

from daemon.perception.segment.scale import estimate_scale
from daemon.perception.segment.core import NOMINAL_SOCK_WIDTH_MM, segment_socks
from daemon.perception.types import ScaleEstimate
from tests.perception.segment.test_segmentation_splits import _scene, _sock_mask


def _flat_socks(px_per_mm, *, shape_mm=(400, 560), n=2):
    """Frame of ``n`` grey-sheet socks, 90 mm wide and 240 mm long, at ``px_per_mm``."""
    shape = (round(shape_mm[0] * px_per_mm), round(shape_mm[1] * px_per_mm))
    colours = [(40, 40, 45), (200, 60, 50), (60, 70, 190)]
    items = []
    for i in range(n):
        centre = (round((150 + 260 * i) * px_per_mm), round(200 * px_per_mm))
        mask = _sock_mask(shape, centre, length_px=240 * px_per_mm,
                          width_px=NOMINAL_SOCK_WIDTH_MM * px_per_mm, angle_deg=80 + 20 * i)
        items.append((mask, colours[i % 3]))
    return _scene(items, shape=shape)


@pytest.mark.parametrize("px_per_mm", [1.2, 3.0, 8.0])
def test_estimate_scale_finds_the_scale_from_overhead_to_close_up(px_per_mm):
    est = estimate_scale(_flat_socks(px_per_mm), fallback_px_per_mm=2.0)
    assert est.source == "sock_width" and not est.calibrated
    assert est.px_per_mm == pytest.approx(px_per_mm, rel=0.1)
    # the prior alone (sock widths vary) makes it at least ~18% uncertain
    assert 0.15 * est.px_per_mm <= est.sd_px_per_mm <= 0.5 * est.px_per_mm


def test_estimate_scale_without_socks_falls_back():
    empty = _scene([], shape=(240, 320))
    est = estimate_scale(empty, fallback_px_per_mm=2.5)
    assert est == ScaleEstimate(px_per_mm=2.5, sd_px_per_mm=0.0, calibrated=False, source="fallback")


def test_estimate_scale_bad_input():
    with pytest.raises(ValueError, match="fallback_px_per_mm"):
        estimate_scale(_scene([], shape=(20, 20)), fallback_px_per_mm=0.0)
    with pytest.raises(ValueError, match="source"):
        ScaleEstimate(px_per_mm=1.0, sd_px_per_mm=0.0, calibrated=False, source="guess")
    with pytest.raises(ValueError, match="sd_px_per_mm"):
        ScaleEstimate(px_per_mm=1.0, sd_px_per_mm=-1.0, calibrated=False, source="fallback")
    assert ScaleEstimate.from_camera(2.0).calibrated


def test_regions_cut_by_the_image_border_are_flagged():
    shape = (480, 640)
    inside = _sock_mask(shape, (200, 240), length_px=240, width_px=90, angle_deg=90)
    cut = _sock_mask(shape, (560, 240), length_px=240, width_px=90, angle_deg=0)  # runs off the right
    regions = segment_socks(_scene([(inside, (40, 40, 45)), (cut, (200, 60, 50))], shape=shape), px_per_mm=1.0)
    assert len(regions) == 2
    flags = {bool(r.mask[240, 200]): r.at_image_border for r in regions}
    assert flags == {True: False, False: True}


def test_the_pipeline_uses_the_estimated_scale_when_uncalibrated():
    from daemon.node.pipeline import CameraContext, Perceiver, Stages

    shape = (300, 400)
    mask = _sock_mask(shape, (200, 150), length_px=240, width_px=60)
    seen = {}

    def segment(rgb, *, px_per_mm):
        seen["px_per_mm"] = px_per_mm
        from daemon.perception.segment.core import region_from_mask
        return [region_from_mask(mask)]

    def scale(rgb, *, fallback_px_per_mm):
        seen["fallback"] = fallback_px_per_mm
        return ScaleEstimate(px_per_mm=4.0, sd_px_per_mm=0.7, calibrated=False, source="sock_width")

    perceiver = Perceiver(Stages(segment=segment, scale=scale))
    result = perceiver.process(np.zeros((*shape, 3), np.uint8), camera=CameraContext(name="top", px_per_mm=2.0))
    assert seen == {"px_per_mm": 4.0, "fallback": 2.0}
    assert result.px_per_mm == 4.0 and result.scale.source == "sock_width"
    sock = result.socks[0]
    assert sock["size_mm"] == pytest.approx(240 / 4.0, abs=1.0)
    assert sock["size_calibrated"] is False and sock["at_image_border"] is False


def test_the_wire_names_the_same_scale_sources():
    import json
    from pathlib import Path

    from schemas.vocab import SCALE_SOURCES

    schema = json.loads((Path(__file__).parents[3] / "schemas" / "perception.schema.json").read_text())
    assert tuple(schema["properties"]["scale_source"]["enum"]) == SCALE_SOURCES


def test_a_sock_filling_the_frame_is_kept_a_strip_along_the_border_is_not():
    shape = (240, 240)  # a close-up 240 mm across at 1 px/mm: the sock runs off two sides
    sock = _sock_mask(shape, (150, 120), length_px=330, width_px=95, angle_deg=70)
    strip = np.zeros(shape, bool)
    strip[226:, :] = True  # the sheet's edge along the bottom, 14 mm wide
    rgb = _scene([(sock, (40, 40, 45)), (strip, (90, 60, 50))], shape=shape)
    regions = segment_socks(rgb, px_per_mm=1.0)
    assert len(regions) == 1 and regions[0].at_image_border
    assert (regions[0].mask & sock).sum() > 0.9 * sock[:226].sum()
    from daemon.perception.segment.options import SegmentOptions

    assert segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(keep_sock_sized_at_border=False)) == []


def test_estimate_scale_keeps_to_what_a_camera_over_socks_sees():
    # socks 90 px wide in a frame 6000 px long would make it 6 m long at 1 px/mm: no camera
    # over a table sees that, so the widths are not taken (the fallback is)
    shape = (300, 6000)
    items = [(_sock_mask(shape, (1500 + 2500 * i, 150), length_px=240, width_px=90), (40, 40, 45))
             for i in range(2)]
    est = estimate_scale(_scene(items, shape=shape), fallback_px_per_mm=2.5)
    assert est.source == "fallback" and est.px_per_mm == 2.5
    # socks of that width in a frame 560 mm long at 1 px/mm are measured
    assert estimate_scale(_flat_socks(1.0), fallback_px_per_mm=2.5).px_per_mm == pytest.approx(1.0, rel=0.1)


def test_a_sock_covering_much_of_a_close_up_is_not_taken_for_the_floor():
    # a dark sock across a 200 mm frame, corner to corner: two thirds of the frame and nearly
    # half its border are sock, the floor is the border's larger group of colours, and the sock
    # runs off the frame on both sides (its box fills the frame)
    shape = (200, 200)
    sock = _sock_mask(shape, (100, 100), length_px=400, width_px=120, angle_deg=45)
    rgb = _scene([(sock, (30, 30, 35))], shape=shape, sheet=(200, 180, 150))
    border = np.concatenate([sock[0], sock[-1], sock[:, 0], sock[:, -1]])
    assert 0.4 < border.mean() < 0.5 and 0.6 < sock.mean() < 0.7
    regions = segment_socks(rgb, px_per_mm=1.0)
    assert len(regions) == 1 and regions[0].at_image_border
    assert (regions[0].mask & sock).sum() > 0.9 * sock.sum()
