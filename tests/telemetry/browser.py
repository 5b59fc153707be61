"""Driving `mirrorfield viewer` in a real headless browser and reading what it shows.

Debian's chromium (deploy/setup.sh installs it with the test extra) driven by playwright renders the Rerun
web viewer with the software rasterizer. The viewer paints everything, text included, on one canvas, so
what a person reads is read back the way a person would: from screenshots, by OCR (Debian's tesseract)
for text, and by colour for the mark a view shows in its title bar when it cannot draw what it was given
(Rerun's error red, e.g. "No transform path ... to the view's target frame"); hovering that mark shows the
viewer's own error text, which OCR reads back for the failure message.
"""

from __future__ import annotations

import contextlib
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np

CHROMIUM = "/usr/bin/chromium"
# No GPU, nothing from outside: the viewer's version check and example list must fail fast, not hang.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
                 # the viewer is 43 MB of wasm: optimising it in the background costs a 2-core machine minutes
                 "--js-flags=--no-wasm-tier-up"]
VIEWPORT = {"width": 1280, "height": 800}  # the layout's titles stay legible; smaller renders faster
ERROR_RED = np.array([236, 0, 79])  # RGB of the mark a Rerun 0.41 view shows in its title bar on an error
TOP_BAR = 32  # px: the viewer's top bar (its latency counter changes every frame)


def missing() -> str | None:
    """What this machine lacks for the browser tests (None when nothing)."""
    try:
        import playwright  # noqa: F401
    except ImportError:
        return "the playwright package"
    for path in (CHROMIUM, shutil.which("tesseract")):
        if not path or not Path(path).exists():
            return "Debian's chromium and tesseract-ocr"
    return None


@contextlib.contextmanager
def viewer(rrd: Path, timeout: float = 60.0):
    """Run `mirrorfield viewer --rrd FILE --port 0`; yields the page URL it prints."""
    argv = [sys.executable, "-m", "services.cli", "viewer", "--rrd", str(rrd), "--port", "0"]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    try:
        deadline = time.monotonic() + timeout
        url = None
        seen = []
        while url is None:
            try:
                line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"mirrorfield viewer printed no URL in {timeout:.0f} s: {seen}") from None
            seen.append(line.strip())
            if " open http" in line:
                url = line.split(" open ", 1)[1].split()[0]
        yield url
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@contextlib.contextmanager
def page():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser.new_page(viewport=VIEWPORT)
        finally:
            browser.close()


def screenshot(pg, timeout: float = 240.0) -> np.ndarray:
    """The page as RGB (software rendering of a busy page can take tens of seconds)."""
    png = pg.screenshot(timeout=timeout * 1e3)
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def ocr(rgb: np.ndarray) -> str:
    """The text tesseract reads in `rgb` (upscaled 2x: the viewer's 12 px font is small for it)."""
    big = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    ok, png = cv2.imencode(".png", big)
    out = subprocess.run(["tesseract", "stdin", "stdout"], input=png.tobytes(), capture_output=True, timeout=120)
    return out.stdout.decode(errors="replace")


def error_marks(rgb: np.ndarray, tolerance: float = 40.0) -> list[tuple[int, int]]:
    """Centres (x, y) of the title-bar error marks: discs of ERROR_RED, 8-22 px across."""
    near = np.linalg.norm(rgb.astype(float) - ERROR_RED, axis=2) < tolerance
    n, _, stats, centroids = cv2.connectedComponentsWithStats(near.astype(np.uint8), connectivity=8)
    marks = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if 8 <= w <= 22 and 8 <= h <= 22 and abs(w - h) <= 4 and area >= 0.4 * w * h:
            marks.append((int(centroids[i][0]), int(centroids[i][1])))
    return marks


def settled(pg, timeout: float, ready, shots: Path | None = None) -> np.ndarray:
    """Screenshots until two in a row (2 s apart) show the same views and `ready(rgb, text)` holds (text:
    what OCR reads); that last one. A view may flag what has not arrived yet while the recording streams
    in, so `ready` can wait for the page to be free of errors. AssertionError with what the page read when
    that never happens within `timeout` s; the last screenshot goes to `shots` (a folder) when given."""
    deadline = time.monotonic() + timeout
    last, text = None, ""
    while True:
        rgb = screenshot(pg)
        if last is not None and np.abs(rgb[TOP_BAR:].astype(int) - last[TOP_BAR:]).mean() < 0.2:
            text = ocr(rgb)
            if ready(rgb, text):
                return rgb
        if time.monotonic() > deadline:
            if shots is not None:
                cv2.imwrite(str(Path(shots) / "viewer.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            raise AssertionError(f"the viewer did not settle on the recording in {timeout:.0f} s "
                                 f"(error marks at {error_marks(rgb)}: {error_texts(pg, error_marks(rgb))}); "
                                 f"the page read:\n{text or ocr(rgb)}")
        last = rgb
        pg.wait_for_timeout(2000)


def error_texts(pg, marks: list[tuple[int, int]]) -> list[str]:
    """The viewer's own text behind each error mark (its tooltip, read by OCR)."""
    texts = []
    for x, y in marks:
        pg.mouse.move(x, y)
        pg.wait_for_timeout(1500)
        rgb = screenshot(pg)
        crop = rgb[max(0, y - 20):y + 250, max(0, x - 300):x + 900]  # the tooltip opens below the mark
        texts.append(" ".join(ocr(crop).split()))
    return texts
