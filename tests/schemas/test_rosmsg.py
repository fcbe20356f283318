"""CDR codec round trips and refusals of bad bytes."""

import numpy as np
import pytest

from schemas import rosmsg


@pytest.fixture
def rgb():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_image_round_trip_is_exact(rgb, encoding):
    data = rosmsg.encode_image(rgb, stamp_ns=1_500_000_123, frame_id="top", encoding=encoding)
    frame = rosmsg.decode_image(data)
    np.testing.assert_array_equal(frame.rgb, rgb)
    assert frame.stamp_ns == 1_500_000_123
    assert frame.frame_id == "top"
    assert frame.source_encoding == encoding


def test_mono_image_is_replicated_to_rgb(rgb):
    frame = rosmsg.decode_image(rosmsg.encode_image(rgb, encoding="mono8"))
    assert frame.rgb.shape == rgb.shape
    np.testing.assert_array_equal(frame.rgb[..., 0], frame.rgb[..., 2])


def test_compressed_png_round_trip_is_exact(rgb):
    frame = rosmsg.decode_compressed_image(rosmsg.encode_compressed_image(rgb, fmt="png"))
    np.testing.assert_array_equal(frame.rgb, rgb)


def test_compressed_bytes_are_carried_unchanged(rgb):
    import cv2

    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    data = rosmsg.encode_compressed_bytes(png.tobytes(), stamp_ns=7, frame_id="phone", fmt="png")
    frame = rosmsg.decode_compressed_image(data)
    np.testing.assert_array_equal(frame.rgb, rgb)
    assert (frame.stamp_ns, frame.frame_id) == (7, "phone")
    assert data == rosmsg.encode_compressed_image(rgb, stamp_ns=7, frame_id="phone", fmt="png")
    with pytest.raises(ValueError, match="non-empty"):
        rosmsg.encode_compressed_bytes(b"")
    with pytest.raises(ValueError, match="fmt"):
        rosmsg.encode_compressed_bytes(png.tobytes(), fmt="gif")


def test_camera_info_round_trip():
    k = np.array([[800.0, 0, 640], [0, 800.0, 480], [0, 0, 1]])
    info = rosmsg.decode_camera_info(rosmsg.encode_camera_info(width_px=1280, height_px=960, k=k))
    assert (info.width_px, info.height_px) == (1280, 960)
    np.testing.assert_allclose(info.k, k)
    assert info.fx_px == 800.0


@pytest.mark.parametrize("cut", [0, 3, 20, 100])
def test_truncated_image_is_a_bad_message(rgb, cut):
    data = rosmsg.encode_image(rgb)
    with pytest.raises(rosmsg.BadMessage) as info:
        rosmsg.decode_image(data[:cut])
    assert info.value.code.startswith("E_")


def test_random_bytes_are_a_bad_message():
    data = np.random.default_rng(1).integers(0, 256, 500, dtype=np.uint8).tobytes()
    with pytest.raises(rosmsg.BadMessage):
        rosmsg.decode_image(data)


def test_unsupported_encoding_is_refused():
    ts = rosmsg.typestore()
    Image = ts.types[rosmsg.IMAGE_TYPE]
    msg = Image(header=rosmsg._header(0, "x"), height=2, width=2, encoding="32FC1", is_bigendian=0,
                step=8, data=np.zeros(16, np.uint8))
    with pytest.raises(rosmsg.BadMessage) as info:
        rosmsg.decode_image(bytes(ts.serialize_cdr(msg, rosmsg.IMAGE_TYPE)))
    assert info.value.code == "E_ENCODING"


@pytest.mark.parametrize("height,width,step,nbytes", [(0, 4, 12, 0), (4, 4, 12, 10), (4, 4, 6, 24),
                                                      (9000, 1, 3, 27000)])
def test_sizes_that_do_not_match_the_data_are_refused(height, width, step, nbytes):
    ts = rosmsg.typestore()
    Image = ts.types[rosmsg.IMAGE_TYPE]
    msg = Image(header=rosmsg._header(0, "x"), height=height, width=width, encoding="rgb8",
                is_bigendian=0, step=step, data=np.zeros(nbytes, np.uint8))
    with pytest.raises(rosmsg.BadMessage) as info:
        rosmsg.decode_image(bytes(ts.serialize_cdr(msg, rosmsg.IMAGE_TYPE)))
    assert info.value.code == "E_SIZE"


def test_corrupt_jpeg_is_refused(rgb):
    ts = rosmsg.typestore()
    Compressed = ts.types[rosmsg.COMPRESSED_IMAGE_TYPE]
    msg = Compressed(header=rosmsg._header(0, "x"), format="jpeg", data=np.arange(50, dtype=np.uint8))
    with pytest.raises(rosmsg.BadMessage) as info:
        rosmsg.decode_compressed_image(bytes(ts.serialize_cdr(msg, rosmsg.COMPRESSED_IMAGE_TYPE)))
    assert info.value.code == "E_DECODE"
