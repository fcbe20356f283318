"""The daemon's hot path made faster without changing what it computes: the C heap keeps freed
frame memory, the classifiers' feature cache keys on objects (not addresses), and the
segmentation's windowed steps give the same labels as on the whole image."""

import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest

from daemon.node.zenoh_io import retain_freed_memory
from daemon.perception.segment import core as seg

FAULTS_SCRIPT = textwrap.dedent("""
    import resource, sys
    import numpy as np
    from daemon.node.zenoh_io import retain_freed_memory

    def faults_per_frame(n=10, nbytes=4 * 1024 * 1024, at_once=6):
        # a frame holds several large temporaries at once, then frees them all
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for i in range(n):
            held = [np.empty(nbytes, np.uint8) for _ in range(at_once)]
            for a in held:
                a.fill(i)      # touch every page, as a frame's temporaries are
            del held, a
        return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / n

    faults_per_frame()
    plain = faults_per_frame()
    ok = retain_freed_memory()
    faults_per_frame()
    kept = faults_per_frame()
    print(ok, plain, kept)
""")


def test_retain_freed_memory_stops_the_page_faults_of_each_frame():
    out = subprocess.run([sys.executable, "-c", FAULTS_SCRIPT], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    ok, plain, kept = out[0] == "True", float(out[1]), float(out[2])
    if not ok:
        pytest.skip("no glibc mallopt here")
    # glibc hands the 24 MB back at each free (above its trim threshold): 6 x 1,024 new pages
    # a frame; kept, the next frame reuses the freed ones
    assert plain > 3000
    assert kept < 100


def test_retain_freed_memory_refuses_bad_thresholds():
    with pytest.raises(ValueError, match="thresholds must be > 0"):
        retain_freed_memory(mmap_threshold_bytes=0)


def test_classifier_features_are_not_reused_for_another_frame_at_the_same_address():
    from daemon.perception.classify.classifiers import SockClassifiers
    from tests.daemon_fakes import scene

    classifiers = SockClassifiers.load()
    first = scene(((200, 40, 40),), width=480)
    region = seg.segment_socks(first, px_per_mm=1.0)[0]
    # a second frame with another texture in the same place, decoded into the same buffer
    rng = np.random.default_rng(0)
    second = first.copy()
    noise = rng.integers(0, 255, size=second.shape, dtype=np.uint8)
    second[region.mask] = noise[region.mask]
    buffer = bytearray(first.tobytes())
    view_first = np.frombuffer(buffer, np.uint8).reshape(first.shape)
    p_first = classifiers.bunched(view_first, region, px_per_mm=1.0)
    buffer[:] = second.tobytes()
    view_second = np.frombuffer(buffer, np.uint8).reshape(first.shape)
    assert view_second.__array_interface__["data"][0] == view_first.__array_interface__["data"][0]
    p_second = classifiers.bunched(view_second, region, px_per_mm=1.0)
    fresh = SockClassifiers.load().bunched(second, region, px_per_mm=1.0)
    assert p_second == fresh
    assert p_second != p_first
    # the same image and region objects: the features computed by the first call are reused
    assert classifiers.inside_out(view_second, region, px_per_mm=1.0) == \
        SockClassifiers.load().inside_out(second, region, px_per_mm=1.0)


def _two_pieces(shape, *, at_border: bool):
    """Two split pieces of one blob (cut across its middle) and a third region apart."""
    h, w = shape
    labels = np.zeros(shape, np.int32)
    y0 = h - 30 if at_border else 10   # on the bottom edge, the third region in the top right corner
    labels[y0:y0 + 30, 5:25] = 1
    labels[y0:y0 + 30, 25:45] = 2      # a wide shared boundary: one sock cut across
    if at_border:
        labels[0:10, w - 30:w] = 3
    else:
        labels[h - 15:h - 5, w - 30:w - 5] = 3
    return labels


@pytest.mark.parametrize("at_border", [False, True])
def test_rejoin_pieces_is_the_same_on_a_padded_image(at_border):
    labels = _two_pieces((60, 80), at_border=at_border)
    mask = labels > 0
    out, n, touching = seg.rejoin_pieces(labels, 3, {1, 2}, mask, max_radius_px=40.0, max_area_px=1e6)
    assert n == 2 and out[mask].min() > 0 and len(np.unique(out[labels <= 2][labels[labels <= 2] > 0])) == 1
    # the image border counts as background: padding the image with background changes nothing
    pad = 7
    big, n_big, touching_big = seg.rejoin_pieces(np.pad(labels, pad), 3, {1, 2}, np.pad(mask, pad),
                                                 max_radius_px=40.0, max_area_px=1e6)
    assert n_big == n and touching_big == touching
    np.testing.assert_array_equal(big[pad:-pad, pad:-pad], out)


def test_merge_fragments_works_in_the_regions_box_with_the_image_border_as_before():
    labels = np.zeros((120, 160), np.int32)
    labels[2:32, 2:32] = 1             # two fragments 10 px apart by the image corner: joined
    labels[2:32, 42:72] = 2
    options = dict(px_per_mm=1.0, max_area_mm2=1e5, max_radius_px=60.0, max_fragment_mm2=2000.0,
                   max_gap_mm=20.0)
    out, n = seg.merge_fragments(labels, 2, **options)
    joined = out[2:32, 2:72]
    assert n == 1 and len(np.unique(joined[joined > 0])) == 1 and (joined[5:25, 35] > 0).all()
    # a far region stretches the working box over the whole image: the pair is joined alike
    # (the closing near the image border sees the same border)
    far = labels.copy()
    far[100:118, 130:158] = 3
    out_far, n_far = seg.merge_fragments(far, 3, **options)
    assert n_far == 2
    np.testing.assert_array_equal(out_far[:90] > 0, out[:90] > 0)
    assert len(np.unique(out_far[:90][out_far[:90] > 0])) == 1


def test_background_score_reads_only_the_channels_it_scores():
    rng = np.random.default_rng(3)
    rgb = cv2.GaussianBlur(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), (0, 0), 2)
    lab = seg._smoothed_lab(rgb, 1.0)
    for use_lightness in (False, True):
        score, spread = seg._background_score(lab, iterations=2, texture_weight=0.0,
                                              use_lightness=use_lightness, return_spread=True)
        assert score.shape == (48, 64) and score.dtype == np.float32
        # the per-channel enlargement of the surface is the 3-channel one, channel by channel
        small = rng.normal(size=(6, 8, 3)).astype(np.float32)
        whole = cv2.resize(small, (64, 48), interpolation=cv2.INTER_LINEAR)
        for c in range(3):
            np.testing.assert_array_equal(
                cv2.resize(np.ascontiguousarray(small[..., c]), (64, 48), interpolation=cv2.INTER_LINEAR),
                whole[..., c])


def test_auto_background_on_the_border_strips_equals_the_whole_mask():
    rng = np.random.default_rng(4)
    green = np.zeros((60, 80, 3), np.uint8)
    green[...] = (40, 140, 50)
    sock = green.copy()
    sock[5:55, 5:75] = rng.integers(0, 255, (50, 70, 3), dtype=np.uint8)
    for rgb in (green, sock, np.full((60, 80, 3), 128, np.uint8)):
        whole = seg._border_values(seg.green_cloth_mask(rgb)).mean() > 0.5
        assert (seg._auto_background(rgb) == "green") == whole
    assert seg._auto_background(green) == "green"
    assert seg._auto_background(np.full((60, 80, 3), 128, np.uint8)) == "uniform"
