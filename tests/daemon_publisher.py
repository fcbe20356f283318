"""A camera stand-in for the two-process tests: publishes CDR frames to a daemon over Zenoh.

Usage: python tests/daemon_publisher.py ENDPOINT N_GOOD [--bad]
Publishes camera info, then (with --bad) one malformed frame of each kind before each good frame;
good frame i carries stamp_ns = i + 1. Waits until the daemon subscribes before sending.
"""

import sys
import time
from pathlib import Path

# this checkout's packages; not the script's own folder (its tests/<package> folders would
# shadow the packages of the same name)
sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from schemas import net, rosmsg  # noqa: E402
from schemas.net import image_publisher  # noqa: E402
from tests.daemon_fakes import scene  # noqa: E402
from tests.proc_helpers import wait_matching  # noqa: E402

WIDTH, HEIGHT = 320, 240
K = np.array([[600.0, 0.0, (WIDTH - 1) / 2], [0.0, 600.0, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])


def malformed() -> list[tuple[str, bytes]]:
    ts = rosmsg.typestore()
    Image = ts.types[rosmsg.IMAGE_TYPE]
    header = rosmsg._header(0, "x")

    def image(h, w, enc, n):
        msg = Image(header=header, height=h, width=w, encoding=enc, is_bigendian=0, step=w * 3,
                    data=np.zeros(n, np.uint8))
        return bytes(ts.serialize_cdr(msg, rosmsg.IMAGE_TYPE))

    good = rosmsg.encode_image(scene(width=WIDTH, height=HEIGHT))
    rng = np.random.default_rng(0)
    return [("image", good[: len(good) // 3]),                       # truncated
            ("image", rng.integers(0, 256, 3000, np.uint8).tobytes()),  # random bytes
            ("image", image(4, 4, "yuv422", 48)),                    # unsupported encoding
            ("image", image(10, 10, "rgb8", 50)),                    # size does not match the data
            ("image", image(0, 0, "rgb8", 0)),                       # zero size
            ("image", image(100_000, 2, "rgb8", 6)),                 # huge
            ("compressed", b"\x00\x01\x00\x00" + b"\x07" * 40)]      # garbage compressed


def main(endpoint: str, n_good: int, bad: bool) -> None:
    conf = net.zenoh_config(connect=[endpoint])
    with zenoh.open(conf) as session:
        raw = image_publisher(session, net.camera_image_key("top"))
        comp = image_publisher(session, net.camera_compressed_key("top"))
        wait_matching(raw)
        session.put(net.camera_info_key("top"), rosmsg.encode_camera_info(width_px=WIDTH, height_px=HEIGHT, k=K))
        img = scene(width=WIDTH, height=HEIGHT)
        for i in range(n_good):
            if bad:
                for kind, data in malformed():
                    (raw if kind == "image" else comp).put(data)
                    time.sleep(0.05)  # one at a time: each is decoded (latest frame wins otherwise)
            raw.put(rosmsg.encode_image(img, stamp_ns=i + 1))
            time.sleep(0.2)
        raw.undeclare()
        comp.undeclare()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), "--bad" in sys.argv[3:])
