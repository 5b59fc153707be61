"""`mirrorfield viewer` opened in a real headless browser: the layout arrives and every view draws what it
was given, the 3-D view the world's entities with the robot among them (no "No transform path" error)."""

import os

import cv2
import numpy as np
import pytest

from tests.telemetry import browser, scene_recording

pytestmark = pytest.mark.slow
DATA = os.path.join(os.path.dirname(__file__), "data")


def _need_browser():
    what = browser.missing()
    if what is not None:
        message = f"{what} not installed: run `bash deploy/setup.sh --extras test`"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)


def test_error_marks_finds_the_viewers_own_error_mark_and_nothing_in_a_clean_title_bar():
    """The detector on a title bar the viewer really drew with an error (saved from a recording whose URDF
    frames were not joined to the world), and on the same bar with the mark painted over."""
    bar = cv2.cvtColor(cv2.imread(os.path.join(DATA, "view_error_titlebar.png")), cv2.COLOR_BGR2RGB)
    page = np.full((200, 300, 3), 248, np.uint8)
    page[100:100 + bar.shape[0], 50:50 + bar.shape[1]] = bar
    marks = browser.error_marks(page)
    assert len(marks) == 1 and 50 <= marks[0][0] < 50 + bar.shape[1] and 100 <= marks[0][1] < 100 + bar.shape[0]
    clean = page.copy()
    clean[np.linalg.norm(clean.astype(float) - browser.ERROR_RED, axis=2) < 120] = 248
    assert browser.error_marks(clean) == []
    # The object's red sphere and a red camera image are not error marks.
    page[10:30, 10:30] = (220, 40, 30)
    page[10:60, 200:260] = (236, 0, 0)
    assert browser.error_marks(page) == marks


def test_viewer_shows_the_layout_and_every_view_draws_without_errors(tmp_path):
    _need_browser()
    rrd = scene_recording.write(tmp_path / "scene.rrd")

    def ready(rgb, text):
        # The layout arrived (its view titles, not Rerun's default ones) and no view reports an error.
        layout = all(word in text for word in ("robot and workspace", "left camera", "right camera"))
        return layout and browser.error_marks(rgb) == []

    with browser.viewer(rrd) as url, browser.page() as pg:
        pg.goto(url, timeout=60_000)
        # While the recording streams in, a view may flag what has not arrived yet: wait for the page to
        # settle without errors; an error that stays (e.g. "No transform path") fails with its text.
        browser.settled(pg, 400.0, ready, shots=tmp_path)
