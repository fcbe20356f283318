"""The live view in a real browser: the daemon's Rerun web viewer opened in headless Chromium.

Starts ``sockd daemon`` with Rerun in ``serve`` mode, feeds it sock-world frames (``sim.world``) with
``sockd replay``, opens the viewer URL in Debian's Chromium through Playwright, waits for the
viewer, then asserts from the page:

- the entities the viewer holds (``window._handle.save_recording()``, read back with
  ``rerun.chunk.RrdReader``) include the camera image and its overlays;
- the daemon's blueprint lays it out (``save_blueprint()``: the camera and timing views);
- the camera view is drawn: the screenshot shows the frames' background colour over a large area
  (Rerun's own UI has none of it).

The URL opened is the one the daemon prints. The screenshot is saved in
``test-results/liveview.png``. Skipped only where Chromium or Playwright is missing
(``make browser-deps`` installs it).
"""

from __future__ import annotations

import base64
import re
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from schemas import bag, rosmsg
from schemas.camera import TOP_HEIGHT_M
from tests.proc_helpers import REPO, free_port, sock_world_frames, sockd, stop

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.network]

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader",
                  "--use-angle=swiftshader"]
RESULTS = REPO / "test-results"
CAMERA = "top"
N_FRAMES = 6
FRAME_SEED = 5
PX_PER_MM = 1.0  # the socks' scale in the frames; the camera info gives the daemon the same
#: entities the live view must show (daemon/node/viz.py documents the layout) ...
EXPECTED_ENTITIES = {f"/cameras/{CAMERA}/image{suffix}" for suffix in
                     ("", "/contours", "/model", "/landmarks", "/grasps")} | {f"/cameras/{CAMERA}/classification"}
#: ... and at least one entity under each of these
EXPECTED_PREFIXES = (f"/cameras/{CAMERA}/image/masks", f"/timings/{CAMERA}/")
#: (name, origin) of views in the daemon's blueprint (daemon.node.viz.blueprint)
EXPECTED_VIEWS = {(f"camera {CAMERA}", f"cameras/{CAMERA}/image"), ("stage timings (ms)", "timings")}
VIEWER_LOAD_TIMEOUT_S = 120  # the 43 MB wasm under the software rasteriser: 10-45 s here
ENTITY_TIMEOUT_S = 90
#: saving the page's recording stalls the viewer for seconds once it holds many frames: poll slowly
ENTITY_POLL_S = 4
DRAW_TIMEOUT_S = 120  # the viewer can lag the stream by 40 s on a loaded machine
#: a pixel this close (max over channels) to the frames' background colour counts as camera image
BACKGROUND_TOLERANCE = 20
#: drawn, the 640x480 frame covers 10-45 % of the 1280x800 page (layout-dependent); not drawn, < 1 %
MIN_BACKGROUND_FRACTION = 0.05


def _wait_port(port: int, *, timeout_s: float, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        if proc.poll() is not None:
            pytest.fail(f"sockd daemon exited ({proc.returncode}) before serving the viewer")
        assert time.monotonic() < deadline, f"nothing listens on port {port} after {timeout_s} s"
        time.sleep(0.2)


def _background_rgb(frames) -> np.ndarray:
    """The frames' background colour: their median pixel (the socks cover well under half)."""
    return np.median(np.concatenate([f.reshape(-1, 3) for f in frames]), axis=0)


def _robot_bag(path: Path, frames) -> None:
    """Sock-world frames as a ROS 2 camera would record them (Image + CameraInfo)."""
    h, w = frames[0].shape[:2]
    fx = PX_PER_MM * 1000.0 * TOP_HEIGHT_M  # px/mm on the table = fx / camera height in mm
    k = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
    t0 = 1_700_000_000_000_000_000
    msgs = [("/camera/camera_info", rosmsg.CAMERA_INFO_TYPE, t0,
             rosmsg.encode_camera_info(width_px=w, height_px=h, k=k, stamp_ns=t0))]
    for i, rgb in enumerate(frames):
        stamp = t0 + (i + 1) * 500_000_000
        msgs.append(("/camera/image_raw", rosmsg.IMAGE_TYPE, stamp, rosmsg.encode_image(rgb, stamp_ns=stamp)))
    bag.write_bag(path, msgs)


@pytest.fixture
def live_view(tmp_path):
    """Start the daemon in Rerun serve mode and feed it; yields (viewer URL, source, stop_feed(),
    background RGB).

    ``stop_feed`` stops the frames, so that a software-rendered viewer that lags behind the live
    stream catches up and draws the last frame.
    """
    grpc_port, web_port = free_port(), free_port()
    frames, frames_source = sock_world_frames(N_FRAMES, px_per_mm=PX_PER_MM, seed=FRAME_SEED)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = tmp_path / "config.toml"
    config.write_text(f'[network]\nlisten = ["{endpoint}"]\n'
                      f'[rerun]\nmode = "serve"\ngrpc_port = {grpc_port}\nweb_port = {web_port}\n'
                      'max_rate_hz = 5.0\n[inventory]\nenabled = false\n')
    _robot_bag(tmp_path / "socks", frames)
    log_path = tmp_path / "daemon.log"
    feed = []
    with log_path.open("w") as log_file:
        daemon = sockd("daemon", "--config", str(config), stdout=log_file, stderr=log_file)
    try:
        url = _printed_viewer_url(log_path, timeout_s=60, proc=daemon)
        _wait_port(web_port, timeout_s=30, proc=daemon)
        feed.append(sockd("replay", str(tmp_path / "socks"), "--loop", "--rate", "1", "--connect", endpoint))
        yield url, f"sockd daemon, frames from {frames_source}", lambda: [stop(p) for p in feed], \
            _background_rgb(frames)
    finally:
        for proc in [*feed, daemon]:
            if proc.poll() is None:
                stop(proc)


def _printed_viewer_url(log_path: Path, *, timeout_s: float, proc: subprocess.Popen) -> str:
    """The web-viewer URL the daemon prints at start."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = re.search(r"http://127\.0\.0\.1:\d+/\?url=\S+", log_path.read_text())
        if found:
            return found.group(0)
        if proc.poll() is not None:
            pytest.fail(f"sockd daemon exited ({proc.returncode}):\n{log_path.read_text()[-3000:]}")
        assert time.monotonic() < deadline, f"the daemon printed no viewer URL:\n{log_path.read_text()[-3000:]}"
        time.sleep(0.2)


def _page_rrd(page, what: str, path: Path):
    """The page viewer's recording (``what="save_recording"``) or blueprint (``"save_blueprint"``),
    written to ``path`` and opened with ``rerun.chunk.RrdReader``."""
    from rerun.chunk import RrdReader

    data = page.evaluate("""(what) => {
        const b = window._handle[what]();
        let s = '';
        for (let i = 0; i < b.length; i += 8192) s += String.fromCharCode.apply(null, b.subarray(i, i + 8192));
        return btoa(s);
    }""", what)
    path.write_bytes(base64.b64decode(data))
    return RrdReader(path)


def _page_entities(page, path: Path) -> set[str]:
    """Entity paths of the recording the page's viewer holds (none before data arrives)."""
    from playwright.sync_api import Error as PlaywrightError

    try:
        reader = _page_rrd(page, "save_recording", path)
    except PlaywrightError as exc:
        if "No active recording" in str(exc):
            return set()
        raise
    return {chunk.entity_path for chunk in reader.stream()}


def _has_all_entities(entities: set[str]) -> bool:
    return EXPECTED_ENTITIES <= entities and all(any(e.startswith(p) for e in entities)
                                                 for p in EXPECTED_PREFIXES)


def _blueprint_views(page, path: Path) -> set[tuple[str, str]]:
    """(display name, space origin) of each view in the blueprint the page's viewer uses."""
    reader = _page_rrd(page, "save_blueprint", path)
    views = set()
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:space_origin" not in batch.schema.names:
                continue
            names = (batch.column("ViewBlueprint:display_name").to_pylist()
                     if "ViewBlueprint:display_name" in batch.schema.names else [None] * batch.num_rows)
            for name, origin in zip(names, batch.column("ViewBlueprint:space_origin").to_pylist()):
                views.add(((name or [""])[0], (origin or [""])[0]))
    return views


def _background_fraction(png: bytes, background_rgb: np.ndarray) -> float:
    """Fraction of screenshot pixels close to the frames' background colour."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    diff = np.abs(bgr[..., ::-1].astype(np.float64) - background_rgb).max(axis=2)
    return float((diff < BACKGROUND_TOLERANCE).mean())


def test_live_view_draws_the_camera_and_overlays_in_chromium(live_view, tmp_path):
    if not CHROMIUM.exists():
        pytest.skip(f"Chromium is not installed at {CHROMIUM}; `make browser-deps` installs it "
                    "(apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("python playwright is not installed (it is pinned in requirements.lock)")
    url, source, stop_feed, background_rgb = live_view
    RESULTS.mkdir(exist_ok=True)
    t0 = time.monotonic()
    phases_s = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            errors = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(url)
            page.wait_for_function("window._handle !== undefined", timeout=VIEWER_LOAD_TIMEOUT_S * 1000)
            phases_s["viewer_loaded"] = time.monotonic() - t0
            deadline = time.monotonic() + ENTITY_TIMEOUT_S
            entities: set[str] = set()
            while not _has_all_entities(entities):
                assert not page.evaluate("window._handle.has_panicked()"), \
                    page.evaluate("window._handle.panic_message()")
                assert time.monotonic() < deadline, (
                    f"after {ENTITY_TIMEOUT_S} s the viewer ({source}) holds {sorted(entities)}; "
                    f"expected {sorted(EXPECTED_ENTITIES)} and entities under {EXPECTED_PREFIXES}")
                time.sleep(ENTITY_POLL_S)
                entities = _page_entities(page, tmp_path / "page.rrd")
            phases_s["entities_present"] = time.monotonic() - t0
            views = _blueprint_views(page, tmp_path / "blueprint.rbl")
            assert EXPECTED_VIEWS <= views, f"the viewer's blueprint has views {views}; expected {EXPECTED_VIEWS}"
            stop_feed()
            deadline = time.monotonic() + DRAW_TIMEOUT_S
            while True:  # the viewer decodes the JPEG frames asynchronously: wait until one shows
                time.sleep(2)
                png = page.screenshot()
                fraction = _background_fraction(png, background_rgb)
                if fraction > MIN_BACKGROUND_FRACTION or time.monotonic() > deadline:
                    break
            phases_s["image_drawn"] = time.monotonic() - t0
            (RESULTS / "liveview.png").write_bytes(png)
            assert not page.evaluate("window._handle.has_panicked()")
        finally:
            browser.close()
    assert fraction > MIN_BACKGROUND_FRACTION, (
        f"the camera view is not drawn: only {fraction:.1%} of the screenshot shows the frames' "
        f"background colour ({source}); see {RESULTS / 'liveview.png'}")
    assert not errors, errors
    print(f"live view from {source}: entities {sorted(entities)}; background colour covers {fraction:.0%}; "
          + ", ".join(f"{k} after {v:.1f} s" for k, v in phases_s.items()))
