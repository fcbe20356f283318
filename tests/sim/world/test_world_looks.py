"""The world's looks (sim/world/shading.py): cloth relief, lighting, grounds, column piles."""

import json

import numpy as np
import pytest

from sim.world import render_sock, sample_sock_specs
from sim.world.dataset import make_dataset
from sim.world.scene import background_layers, column_positions, compose_scene
from dataclasses import replace

from sim.world.shading import (BACKGROUND_KINDS, CLASSIC_LOOKS, PHOTO_LOOKS, KeyLight, WorldLooks,
                               lamp_glare, light_relief, looks_preset, oblique_homography,
                               phone_processing)


def test_looks_validate_and_round_trip_through_json():
    assert WorldLooks.from_json(json.loads(json.dumps(PHOTO_LOOKS.to_json()))) == PHOTO_LOOKS
    assert looks_preset("classic") == CLASSIC_LOOKS and not CLASSIC_LOOKS.cloth_relief
    with pytest.raises(ValueError, match="unknown looks preset"):
        looks_preset("glossy")
    with pytest.raises(ValueError, match="ambient"):
        WorldLooks(ambient=1.5)
    with pytest.raises(ValueError, match="backgrounds"):
        WorldLooks(backgrounds=("lava",))
    with pytest.raises(ValueError, match="pile_layout"):
        WorldLooks(pile_layout="heap")
    with pytest.raises(ValueError, match="unknown WorldLooks"):
        WorldLooks.from_json({"shine": 1.0})


def test_sock_relief_is_a_rounded_tube_that_meets_the_ground():
    spec = sample_sock_specs(2, rng=1)[0]
    classic = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=2.0, rng=3)
    assert classic.height_mm is None
    sock = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=2.0, rng=3, looks=PHOTO_LOOKS)
    hgt, a = sock.height_mm, sock.alpha
    assert hgt.shape == a.shape and hgt.dtype == np.float32
    assert np.all(hgt[~a] < 0.5) and np.all(hgt >= 0)
    lo, hi = PHOTO_LOOKS.sock_thickness_mm
    inner = a.copy()
    for _ in range(30):                                   # 15 mm inside the edge
        inner[1:-1, 1:-1] &= inner[:-2, 1:-1] & inner[2:, 1:-1] & inner[1:-1, :-2] & inner[1:-1, 2:]
    assert 0.5 * lo < np.median(hgt[inner]) < 2.0 * hi
    edge = a & ~np.roll(a, 1, axis=0) | a & ~np.roll(a, -1, axis=0)
    assert np.median(hgt[edge]) < 0.3 * np.median(hgt[inner])      # continuous at the edge
    # the unlit colour replaces painted shading: the same sock's colours agree on average
    assert abs(float(sock.rgb[a].mean()) - float(classic.rgb[a].mean())) < 25


def _box_scene(elevation_rad=0.8):
    h, w, ppm = 120, 160, 1.0
    height = np.zeros((h, w), np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - 80, yy - 60)
    u = np.clip((30 - r) / 9.0, 0, 1)
    height[:] = 6.0 * (1 - (1 - u) ** 2)                        # a 6 mm sock-like mound, 60 mm across
    albedo = np.full((h, w, 3), 0.5, np.float32)
    light = KeyLight(azimuth_rad=0.0, elevation_rad=elevation_rad, rgb_gain=(1.0, 1.0, 1.0))
    return albedo, height, ppm, light


def test_light_relief_lights_the_side_facing_the_light_and_shadows_the_ground_beyond():
    albedo, height, ppm, light = _box_scene()
    looks = PHOTO_LOOKS
    out = light_relief(albedo, height, px_per_mm=ppm, light=light, looks=looks)[:, :, 1]
    far = float(out[5, 5])
    toward, away = float(out[60, 105]), float(out[60, 55])   # light from +x
    assert toward > far > away
    # contact shadow: the ground right beside the mound is darker than open ground
    assert float(out[60, 48]) < far - 0.01 and float(out[28, 80]) < far - 0.01
    # cast shadow: on the ground just past the mound on the side away from the light
    low = light_relief(albedo, height, px_per_mm=ppm,
                       light=KeyLight(azimuth_rad=0.0, elevation_rad=0.3, rgb_gain=(1, 1, 1)), looks=looks)
    assert float(low[60, 46, 1]) < float(low[60, 114, 1]) - 0.02
    with pytest.raises(ValueError, match="must match"):
        light_relief(albedo[:10], height, px_per_mm=ppm, light=light, looks=looks)


def test_glare_brightens_glossy_ground_towards_white():
    albedo, height, ppm, light = _box_scene()
    albedo[:] = (0.8, 0.7, 0.5)
    glare = lamp_glare(np.random.default_rng(0), (160, 120))
    assert glare.shape == (120, 160) and 0 <= glare.min() and glare.max() <= 1.0 and glare.max() > 0.2
    gloss = np.ones((120, 160), np.float32)
    plain = light_relief(albedo, height, px_per_mm=ppm, light=light, looks=PHOTO_LOOKS)
    shiny = light_relief(albedo, height, px_per_mm=ppm, light=light, looks=PHOTO_LOOKS, gloss=gloss,
                         glare=glare)
    y, x = np.unravel_index(np.argmax(glare), glare.shape)
    assert shiny[y, x].mean() > plain[y, x].mean() + 0.05
    assert np.ptp(shiny[y, x]) < np.ptp(plain[y, x])          # unsaturated: towards white


def test_phone_processing_adds_colour_noise_and_sharpens():
    rng = np.random.default_rng(2)
    img = np.full((64, 64, 3), 0.5, np.float32)
    img[:, 32:] = 0.7
    noise = rng.standard_normal((64, 64, 3)).astype(np.float32)
    out = phone_processing(img.copy(), rng=rng, noise=noise, sigma=0.01, looks=PHOTO_LOOKS)
    np.testing.assert_allclose(out.mean(axis=2)[:, 5:25], 0.5, atol=1e-4)   # colour, not brightness
    assert out[:, 5:25].std(axis=2).mean() > 1e-4
    assert out[:, 33, 1].mean() > 0.7 + 0.005 and out[:, 30, 1].mean() < 0.5 - 0.005   # halos
    np.testing.assert_array_equal(phone_processing(img.copy(), rng=rng, noise=noise, sigma=0.01,
                                                   looks=CLASSIC_LOOKS), img)


@pytest.mark.parametrize("kind", BACKGROUND_KINDS)
def test_every_background_kind_has_colour_height_and_gloss(kind):
    alb, hgt, gloss = background_layers(kind, size_wh=(200, 150), px_per_mm=1.0, rng=4, relief=True)
    assert alb.shape == (150, 200, 3) and hgt.shape == gloss.shape == (150, 200)
    assert alb.dtype == hgt.dtype == gloss.dtype == np.float32
    assert 0.0 <= alb.min() and alb.max() <= 1.0 and np.isfinite(hgt).all()
    assert alb.std() > 0.005                                    # textured, not a flat colour
    again = background_layers(kind, size_wh=(200, 150), px_per_mm=1.0, rng=4, relief=True)
    np.testing.assert_array_equal(alb, again[0])
    if kind in ("white_sheet", "printed_sheet", "grey_sheet"):
        assert np.ptp(hgt) > 1.0                                # folds as heights
    if kind in ("stone", "light_floor"):
        assert gloss.min() == 1.0
    if kind in ("white_sheet", "stone"):
        assert alb.mean() > 0.7                                 # light grounds, as in the photos


def _pile(looks, n=6, ppm=1.0, seed=0):
    specs = sample_sock_specs(n, rng=seed)
    rng = np.random.default_rng(seed)
    socks = [render_sock(s, mode="heel_up", inside_out=False, px_per_mm=ppm,
                         rotation_rad=float(rng.normal(0, 0.05)), rng=rng, looks=looks) for s in specs]
    return socks, rng


def test_column_pile_overlaps_with_exact_occlusion_order():
    overhead = replace(PHOTO_LOOKS, oblique_share=0.0)
    socks, rng = _pile(overhead)
    pos = column_positions(socks, size_wh=(900, 700), rng=rng, overlap_mm=(8.0, 12.0))
    scene = compose_scene(socks, rng=rng, background="grey_sheet", size_wh=(900, 700), positions=pos,
                          looks=overhead)
    gt = scene.ground_truth
    assert gt["looks"] == "photo" and gt["view"] == "overhead"
    occluded = [s["occluded_share"] for s in gt["socks"]]
    assert max(occluded) > 0.01 and occluded[-1] == 0.0          # the last sock lies on top
    for k, (sock, (x0, y0), truth) in enumerate(zip(socks, pos, gt["socks"]), start=1):
        ph, pw = sock.alpha.shape
        mine = scene.instances == k
        assert mine.sum() == truth["area_px"]
        full = int(sock.alpha.sum())
        assert truth["occluded_share"] == pytest.approx(1 - truth["area_px"] / full, abs=1e-4)
        # wherever a later sock covers this one, the later one owns the pixel
        patch = scene.instances[y0:y0 + ph, x0:x0 + pw]
        assert not np.any((patch[sock.alpha] < k))
        for name, lm in truth["landmarks"].items():
            x, y = (int(round(v)) for v in lm["px"])
            if scene.instances[y, x] not in (0, k):
                assert not lm["visible"], name
    assert ((scene.labels > 0) == (scene.instances > 0)).all()


def test_column_pile_lays_some_socks_end_to_end():
    socks, rng = _pile(PHOTO_LOOKS, n=6, ppm=0.8, seed=2)
    pos = column_positions(socks, size_wh=(1280, 960), rng=rng, overlap_mm=(0.0, 2.0), end_to_end_share=1.0)
    boxes = [(x, y, x + s.alpha.shape[1], y + s.alpha.shape[0]) for s, (x, y) in zip(socks, pos)]
    beside = [a for a, b in zip(boxes, boxes[1:]) if b[0] >= a[2] - 0.2 * (a[2] - a[0])
              and min(a[3], b[3]) - max(a[1], b[1]) > 0.5 * (a[3] - a[1])]
    assert beside                                      # in one row: to the right, rows overlapping
    for (x0, y0), s in zip(pos, socks):
        assert x0 >= 0 and y0 >= 0 and x0 + s.alpha.shape[1] <= 1280 and y0 + s.alpha.shape[0] <= 960


def test_column_pile_that_cannot_fit_raises():
    socks, rng = _pile(PHOTO_LOOKS, n=8, ppm=2.0)
    with pytest.raises(ValueError, match="column|fit"):
        column_positions(socks, size_wh=(600, 450), rng=rng, overlap_mm=(0.0, 1.0))


def test_relief_scene_needs_relief_socks_and_is_deterministic():
    spec = sample_sock_specs(2, rng=6)[0]
    flat = render_sock(spec, mode="sideways", inside_out=False, px_per_mm=1.0, rng=1)
    with pytest.raises(ValueError, match="cloth_relief"):
        compose_scene([flat], rng=0, size_wh=(640, 480), looks=PHOTO_LOOKS)
    relief = render_sock(spec, mode="sideways", inside_out=False, px_per_mm=1.0, rng=1, looks=PHOTO_LOOKS)
    a = compose_scene([relief], rng=3, background="stone", size_wh=(640, 480), looks=PHOTO_LOOKS)
    b = compose_scene([relief], rng=3, background="stone", size_wh=(640, 480), looks=PHOTO_LOOKS)
    assert a.jpeg == b.jpeg
    classic = compose_scene([flat], rng=3, background="light_floor", size_wh=(640, 480))
    assert classic.ground_truth["looks"] == "classic"


def test_photo_dataset_records_its_looks_and_uses_its_grounds(tmp_path):
    index = make_dataset(tmp_path, n_socks=4, seed=2, px_per_mm=0.8, size_wh=(480, 360), n_piles=2,
                         pile_socks=4, piles_px_per_mm=0.5, workers=1, looks=PHOTO_LOOKS,
                         paper_modes=("heel_up",))
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["params"]["looks"] == PHOTO_LOOKS.to_json() == index["params"]["looks"]
    grounds = {e["background"] for e in index["images"]}
    assert grounds <= set(PHOTO_LOOKS.backgrounds) and len(grounds) >= 2
    piles = [e for e in index["images"] if e["set"] == "piles"]
    for e in piles:
        gt = json.loads((tmp_path / e["truth"]).read_text())
        assert gt["looks"] == "photo" and all("occluded_share" in s for s in gt["socks"])
        pair_ids = [s["pair_id"] for s in gt["socks"]]
        assert pair_ids[0::2] == pair_ids[1::2]                  # mates lie together


def test_oblique_homography_keeps_the_view_on_the_ground():
    hom = oblique_homography(np.random.default_rng(1), (640, 480), 0.4)
    assert hom.shape == (3, 3) and abs(hom[2, 2] - 1.0) < 1e-9
    corners = np.array([[0, 0, 1], [639, 0, 1], [639, 479, 1], [0, 479, 1]], float).T
    back = np.linalg.solve(hom, corners)
    back = back[:2] / back[2]
    assert back.min() >= -1e-6 and back[0].max() <= 639 + 1e-6 and back[1].max() <= 479 + 1e-6
    assert not np.allclose(hom[2, :2], 0.0)                      # a real perspective, not affine


def test_oblique_scene_moves_masks_landmarks_and_boxes_together():
    looks = replace(PHOTO_LOOKS, oblique_share=1.0, oblique_tilt_rad=(0.3, 0.4))
    specs = sample_sock_specs(2, rng=3)
    rng = np.random.default_rng(41)
    socks = [render_sock(s, mode="sideways", inside_out=False, px_per_mm=1.2, rotation_rad=0.3, rng=rng,
                         looks=looks) for s in specs]
    scene = compose_scene(socks, rng=rng, background="wood", size_wh=(800, 600), looks=looks)
    gt = scene.ground_truth
    assert gt["view"] == "oblique" and len(gt["homography"]) == 3 and 0.1 < gt["tilt_rad"] <= 0.4
    for s in gt["socks"]:
        mine = scene.instances == s["instance"]
        ys, xs = np.nonzero(mine)
        assert mine.sum() == s["area_px"] > 0 and isinstance(s["truncated"], bool)
        assert s["bbox_px"] == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
        for name, lm in s["landmarks"].items():
            x, y = (int(round(v)) for v in lm["px"])
            if lm["visible"]:
                assert mine[y, x], name
    assert ((scene.labels > 0) == (scene.instances > 0)).all()
    overhead = compose_scene(socks, rng=5, background="wood", size_wh=(800, 600), looks=PHOTO_LOOKS)
    assert overhead.ground_truth["view"] in ("overhead", "oblique")
