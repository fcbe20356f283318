"""ROS 2 CDR codec for the camera messages sockd reads and writes.

These are the bytes zenoh-bridge-ros2dds forwards from a ROS 2 robot, so the daemon, the
simulator, ``sockd record`` and ``sockd replay`` all use this one module. Decoding uses rosbags'
typestore (pixels come back as a numpy view of the CDR buffer, no copy).

Every decode error is a :class:`BadMessage` with a machine-readable ``code`` so the daemon can
count and report it, and the next frame is processed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"

#: encodings the daemon accepts, with their channel count
IMAGE_ENCODINGS: dict[str, int] = {"rgb8": 3, "bgr8": 3, "mono8": 1}
COMPRESSED_FORMATS = ("jpeg", "png")
#: largest side accepted from the wire; anything larger is a bad input, not an allocation
MAX_IMAGE_SIDE_PX = 8192


class BadMessage(ValueError):
    """A message that cannot be decoded; ``code`` names the reason (``E_...``)."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics of a camera, from ``sensor_msgs/msg/CameraInfo``.

    ``k`` is the 3x3 intrinsic matrix (pixels), ``d`` the distortion coefficients.
    """

    width_px: int
    height_px: int
    k: np.ndarray  # (3, 3) float64
    d: np.ndarray  # (n,) float64
    distortion_model: str
    frame_id: str
    stamp_ns: int

    @property
    def fx_px(self) -> float:
        return float(self.k[0, 0])

    @property
    def fy_px(self) -> float:
        return float(self.k[1, 1])

    @property
    def cx_px(self) -> float:
        return float(self.k[0, 2])

    @property
    def cy_px(self) -> float:
        return float(self.k[1, 2])


@dataclass(frozen=True)
class ImageFrame:
    """A decoded camera image, always RGB ``(H, W, 3) uint8`` (mono is replicated)."""

    rgb: np.ndarray
    stamp_ns: int
    frame_id: str
    source_encoding: str


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Humble typestore (built once; rosbags builds it in a few ms)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _header(stamp_ns: int, frame_id: str):
    ts = typestore()
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    return Header(stamp=Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)),
                  frame_id=frame_id)


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _deserialize(data: bytes | bytearray | memoryview, typename: str):
    if len(data) < 4:
        raise BadMessage("E_TRUNCATED", f"{typename}: {len(data)} bytes is too short for CDR")
    try:
        return typestore().deserialize_cdr(bytes(data) if isinstance(data, memoryview) else data, typename)
    except Exception as exc:  # rosbags raises assorted errors (struct.error, IndexError, ...)
        raise BadMessage("E_BAD_CDR", f"{typename}: cannot decode CDR ({type(exc).__name__}: {exc})") from exc


# --------------------------------------------------------------------------------------------
# Image


def encode_image(rgb: np.ndarray, *, stamp_ns: int = 0, frame_id: str = "camera",
                 encoding: str = "rgb8") -> bytes:
    """Serialise an RGB image as a ``sensor_msgs/msg/Image`` in CDR.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 array, or (H, W) uint8 for ``mono8``
    encoding : one of ``rgb8``, ``bgr8``, ``mono8``; the pixels are converted to it.
    """
    if encoding not in IMAGE_ENCODINGS:
        raise ValueError(f"encoding must be one of {sorted(IMAGE_ENCODINGS)}, got {encoding!r}")
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {rgb.dtype}")
    if encoding == "mono8":
        if rgb.ndim == 3:
            rgb = (rgb.astype(np.uint16) @ np.array([77, 150, 29], np.uint16) >> 8).astype(np.uint8)
        pixels = rgb
    else:
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"{encoding} needs an (H, W, 3) image, got shape {rgb.shape}")
        pixels = rgb[..., ::-1] if encoding == "bgr8" else rgb
    pixels = np.ascontiguousarray(pixels)
    height, width = pixels.shape[:2]
    ts = typestore()
    Image = ts.types[IMAGE_TYPE]
    msg = Image(header=_header(stamp_ns, frame_id), height=height, width=width, encoding=encoding,
                is_bigendian=0, step=width * IMAGE_ENCODINGS[encoding],
                data=pixels.reshape(-1))
    return bytes(ts.serialize_cdr(msg, IMAGE_TYPE))


def decode_image(data: bytes | bytearray | memoryview) -> ImageFrame:
    """Decode a CDR ``sensor_msgs/msg/Image`` into an RGB frame.

    Raises :class:`BadMessage` on truncated or random bytes, unsupported encodings, zero or huge
    dimensions and sizes that do not match the data.
    """
    msg = _deserialize(data, IMAGE_TYPE)
    encoding = str(msg.encoding).lower()
    if encoding not in IMAGE_ENCODINGS:
        raise BadMessage("E_ENCODING", f"unsupported image encoding {msg.encoding!r}; "
                         f"sockd accepts {', '.join(IMAGE_ENCODINGS)}")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise BadMessage("E_SIZE", f"image has zero size ({width}x{height})")
    if height > MAX_IMAGE_SIDE_PX or width > MAX_IMAGE_SIDE_PX:
        raise BadMessage("E_SIZE", f"image {width}x{height} exceeds {MAX_IMAGE_SIDE_PX} px per side")
    channels = IMAGE_ENCODINGS[encoding]
    if step < width * channels:
        raise BadMessage("E_SIZE", f"step {step} is less than width*channels = {width * channels}")
    buf = np.asarray(msg.data, dtype=np.uint8)
    if buf.size != step * height:
        raise BadMessage("E_SIZE", f"data has {buf.size} bytes, header says {step}*{height} = {step * height}")
    rows = buf.reshape(height, step)[:, : width * channels]
    if channels == 1:
        rgb = np.repeat(rows.reshape(height, width, 1), 3, axis=2)
    else:
        pixels = rows.reshape(height, width, 3)
        rgb = pixels[..., ::-1] if encoding == "bgr8" else pixels
    return ImageFrame(rgb=rgb, stamp_ns=_stamp_ns(msg.header), frame_id=str(msg.header.frame_id),
                      source_encoding=encoding)


# --------------------------------------------------------------------------------------------
# CompressedImage


def encode_compressed_image(rgb: np.ndarray, *, stamp_ns: int = 0, frame_id: str = "camera",
                            fmt: str = "jpeg", quality: int = 90) -> bytes:
    """Serialise an RGB image as a ``sensor_msgs/msg/CompressedImage`` (jpeg or png) in CDR."""
    import cv2

    if fmt not in COMPRESSED_FORMATS:
        raise ValueError(f"fmt must be one of {COMPRESSED_FORMATS}, got {fmt!r}")
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"needs an (H, W, 3) uint8 image, got {rgb.dtype} {rgb.shape}")
    ext = ".jpg" if fmt == "jpeg" else ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    ok, encoded = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise ValueError("OpenCV could not encode the image")
    return encode_compressed_bytes(encoded.reshape(-1), stamp_ns=stamp_ns, frame_id=frame_id, fmt=fmt)


def encode_compressed_bytes(data: bytes | np.ndarray, *, stamp_ns: int = 0, frame_id: str = "camera",
                            fmt: str = "jpeg") -> bytes:
    """Serialise already compressed image bytes (a camera's or a phone's JPEG file, unchanged) as a
    ``sensor_msgs/msg/CompressedImage`` in CDR."""
    if fmt not in COMPRESSED_FORMATS:
        raise ValueError(f"fmt must be one of {COMPRESSED_FORMATS}, got {fmt!r}")
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray)) else np.asarray(data)
    if buf.dtype != np.uint8 or buf.ndim != 1 or buf.size == 0:
        raise ValueError(f"needs non-empty 1-D uint8 bytes, got {buf.dtype} {buf.shape}")
    ts = typestore()
    Compressed = ts.types[COMPRESSED_IMAGE_TYPE]
    msg = Compressed(header=_header(stamp_ns, frame_id), format=fmt, data=buf)
    return bytes(ts.serialize_cdr(msg, COMPRESSED_IMAGE_TYPE))


def decode_compressed_image(data: bytes | bytearray | memoryview) -> ImageFrame:
    """Decode a CDR ``sensor_msgs/msg/CompressedImage`` (jpeg or png) into an RGB frame."""
    import cv2

    msg = _deserialize(data, COMPRESSED_IMAGE_TYPE)
    # ROS formats look like "jpeg", "png", or "rgb8; jpeg compressed bgr8"
    fmt = str(msg.format).lower()
    if not any(f in fmt for f in COMPRESSED_FORMATS + ("jpg",)):
        raise BadMessage("E_ENCODING", f"unsupported compressed format {msg.format!r}; "
                         f"sockd accepts {', '.join(COMPRESSED_FORMATS)}")
    buf = np.asarray(msg.data, dtype=np.uint8)
    if buf.size == 0:
        raise BadMessage("E_SIZE", "compressed image has no data")
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if bgr is None:
        raise BadMessage("E_DECODE", f"{fmt} data could not be decoded ({buf.size} bytes)")
    if max(bgr.shape[:2]) > MAX_IMAGE_SIDE_PX:
        raise BadMessage("E_SIZE", f"image {bgr.shape[1]}x{bgr.shape[0]} exceeds {MAX_IMAGE_SIDE_PX} px per side")
    return ImageFrame(rgb=bgr[..., ::-1], stamp_ns=_stamp_ns(msg.header),
                      frame_id=str(msg.header.frame_id), source_encoding=fmt)


# --------------------------------------------------------------------------------------------
# CameraInfo


def encode_camera_info(*, width_px: int, height_px: int, k: np.ndarray, d: np.ndarray | None = None,
                       stamp_ns: int = 0, frame_id: str = "camera",
                       distortion_model: str = "plumb_bob") -> bytes:
    """Serialise pinhole intrinsics as a ``sensor_msgs/msg/CameraInfo`` in CDR."""
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"k must be 3x3, got shape {k.shape}")
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"camera size must be positive, got {width_px}x{height_px}")
    d = np.zeros(5) if d is None else np.asarray(d, dtype=np.float64).reshape(-1)
    p = np.zeros((3, 4))
    p[:, :3] = k
    ts = typestore()
    Info = ts.types[CAMERA_INFO_TYPE]
    Roi = ts.types["sensor_msgs/msg/RegionOfInterest"]
    msg = Info(header=_header(stamp_ns, frame_id), height=int(height_px), width=int(width_px),
               distortion_model=distortion_model, d=d, k=k.reshape(-1), r=np.eye(3).reshape(-1),
               p=p.reshape(-1), binning_x=0, binning_y=0,
               roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    return bytes(ts.serialize_cdr(msg, CAMERA_INFO_TYPE))


def decode_camera_info(data: bytes | bytearray | memoryview) -> CameraInfo:
    """Decode a CDR ``sensor_msgs/msg/CameraInfo``; refuses zero sizes and singular intrinsics."""
    msg = _deserialize(data, CAMERA_INFO_TYPE)
    k = np.asarray(msg.k, dtype=np.float64)
    if k.size != 9:
        raise BadMessage("E_BAD_CDR", f"camera_info k has {k.size} values, needs 9")
    k = k.reshape(3, 3)
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise BadMessage("E_SIZE", f"camera_info has zero size ({msg.width}x{msg.height})")
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise BadMessage("E_CAMERA_INFO", f"camera_info focal lengths must be positive, got "
                         f"fx={k[0, 0]}, fy={k[1, 1]}")
    return CameraInfo(width_px=int(msg.width), height_px=int(msg.height), k=k,
                      d=np.asarray(msg.d, dtype=np.float64).copy(),
                      distortion_model=str(msg.distortion_model), frame_id=str(msg.header.frame_id),
                      stamp_ns=_stamp_ns(msg.header))
