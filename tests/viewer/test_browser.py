"""The exported page and the live server's page, rendered in headless Chromium.

Each check looks for the grippers' and the object's colours where the top view puts them;
the same checker must report an empty scene as missing, so a blank page cannot pass.
"""

from __future__ import annotations

import numpy as np

from wbqp.viewer import ROOT, Viewer, export_html, row_from_record

from .browser import chromium, scene_problems, screenshot
from .conftest import PARAMETERS


def test_exported_html_renders_robot_and_object(record_file, tmp_path):
    chromium()
    page = export_html(record_file, tmp_path / "run.html")
    image = screenshot(page.resolve().as_uri(), tmp_path / "run.png")
    assert scene_problems(image) == []


def test_checker_reports_an_empty_scene(tmp_path):
    chromium()
    viewer = Viewer(parameters=PARAMETERS, live=False)
    viewer.vis[ROOT].delete()  # break the scene: nothing of the run is left
    page = tmp_path / "empty.html"
    page.write_text(viewer.static_html(), encoding="utf-8")
    problems = scene_problems(screenshot(page.as_uri(), tmp_path / "empty.png"))
    assert any("missing gripper A" in p for p in problems)
    assert any("missing object" in p for p in problems)
    blank = np.full((600, 800, 3), 255, np.uint8)
    assert scene_problems(blank) == ["blank page"]


def test_live_server_page_renders_the_scene(record, tmp_path):
    chromium()
    with Viewer(parameters=PARAMETERS, live=True, threaded=False, quiet=True) as viewer:
        last = len(record) - 1
        viewer.show(record["q"][last], row_from_record(record, last))
        assert viewer.url is not None and viewer.url.startswith("http://127.0.0.1:")
        image = screenshot(viewer.url, tmp_path / "live.png")
    assert scene_problems(image) == []
