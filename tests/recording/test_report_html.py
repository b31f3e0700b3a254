"""report.html opened in headless Chromium with the network off: no console error, nothing
fetched, the animation advances, the boats are drawn in their colours; and the index page of a
Table I folder. Skipped where no Chromium is installed (.ci/run installs Debian's).

USVFLEET_SCREENSHOTS=1 writes the screenshots to docs/ (docs/visualisation.md shows them).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from _chromium import Chromium, chromium_path
from _support import CONFIGS, REPO

from fleetctl.recording import schemas as sc
from fleetctl.sim.run import run_simulation
from missionfile import load_mission

EXE = chromium_path()
pytestmark = pytest.mark.skipif(EXE is None, reason="no chromium (Debian's `chromium`, installed by .ci/run)")
SHOTS = REPO / "docs" if os.environ.get("USVFLEET_SCREENSHOTS") else None


@pytest.fixture(scope="module")
def exp2_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("page") / "exp2"
    run_simulation(load_mission(CONFIGS / "paper/exp2_path_following.yaml"), out, command="simulate")
    return out / "report.html"


def colour_pixels(png: bytes, hex_: str, tol: float = 3 / 255) -> int:
    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    want = np.array([int(hex_[k : k + 2], 16) / 255 for k in (1, 3, 5)])
    return int((np.abs(img - want) <= tol).all(axis=-1).sum())


def test_report_plays_offline_without_errors_and_shows_the_boats(exp2_page: Path, tmp_path: Path) -> None:
    html = exp2_page.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html), "the page must not load anything from the network"
    with Chromium(EXE) as br:
        br.open(exp2_page.as_uri())
        assert br.evaluate("window.__report.frames") == 717 and br.evaluate("window.__report.boats") == 4
        f0 = br.evaluate("window.__report.frame")
        br.pump(1.5)
        f1 = br.evaluate("window.__report.frame")
        # it plays on load at 2x: 1.5 s of wall time is ≈ 30 frames of 0.1 s
        assert br.evaluate("window.__report.playing") and 15 <= f1 - f0 <= 45, (f0, f1)
        # pause, seek with the slider to t = 40 s and let it draw
        br.evaluate("document.getElementById('play').click()")
        br.evaluate("const s = document.getElementById('slider'); s.value = '400'; s.dispatchEvent(new Event('input'))")
        br.pump(0.3)
        assert br.evaluate("window.__report.frame") == 400 and not br.evaluate("window.__report.playing")
        assert br.evaluate("document.getElementById('clock').textContent").startswith("t = 40.0 s")
        rect = br.evaluate("(() => { const r = document.getElementById('scene').getBoundingClientRect(); "
                           "return {x: r.left, y: r.top, width: r.width, height: r.height}; })()")
        scene = br.screenshot(clip=rect)
        page = br.screenshot((SHOTS or tmp_path) / "report-html.png")
        errors = br.errors()
        fetched = [u for u in br.requests() if not u.startswith(("file://", "data:"))]
    assert errors == [] and fetched == []
    # each boat's filled triangle is drawn in its own colour inside the plot area
    for vid in (1, 2, 3, 4):
        assert colour_pixels(scene, sc.boat_colour_hex(vid)) >= 25, f"boat {vid} not drawn"
    assert colour_pixels(scene, sc.boat_colour_hex(5)) == 0  # no fifth boat
    assert len(page) > 20_000


def test_table_folder_has_an_index_page(tmp_path: Path) -> None:
    from fleetctl.cli import main

    out = tmp_path / "t1"
    assert main(["montecarlo", str(CONFIGS / "paper/table1_montecarlo.yaml"), "--runs", "4", "--sigmas", "0.025,0.2", "--out", str(out)]) == 0
    index = out / "index.html"
    text = index.read_text()
    assert "data:image/png;base64," in text and text.count("<tr>") == 3  # header and one row per σd
    with Chromium(EXE) as br:
        br.open(index.as_uri(), ready="document.images.length === 1 && document.images[0].complete")
        assert br.evaluate("document.images[0].naturalWidth") > 300
        assert br.errors() == []
