"""report.html in headless Chromium: loads with no console message, error or failed load, and
each layer set shows on the map. Screenshots land in tests/artifacts/report-browser/ (kept,
git-ignored; the paths are printed). Skipped when Debian's chromium is not installed (.ci/run
installs it)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.browser import Chromium, chromium_path
from tests.report_pages import simulate_run

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(chromium_path() is None,
                                 reason="no chromium (apt-get install chromium)")]

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts" / "report-browser"

SET_LAYERS = """(names => {
  const labels = Array.from(document.querySelectorAll('.leaflet-control-layers-overlays label'));
  for (const label of labels) {
    const input = label.querySelector('input');
    const want = names.some(n => label.textContent.trim().startsWith(n));
    if (input.checked !== want) input.click();
  }
  return labels.filter(l => l.querySelector('input').checked).map(l => l.textContent.trim());
})(%s)"""

MAP_BOX = """(() => { const r = document.querySelector('.folium-map').getBoundingClientRect();
  return [r.left, r.top, r.right, r.bottom].map(Math.round); })()"""

# name: (layers shown, {colour: fewest pixels of it on the map})
LAYER_SETS = {
    "nothing": ((), {}),
    "area": (("operating area", "sub-areas"), {}),
    "tracks": (("tracks", "search arcs"), {(0x1F, 0x77, 0xB4): 40}),
    "found": (("clusters found", "final deployment"), {(0x00, 0xA0, 0x00): 40,
                                                        (0xD0, 0x00, 0x00): 40}),
    "everything": (("operating area", "sub-areas", "tracks", "search arcs", "clusters found",
                    "final deployment", "lat/lon grid"), {(0x00, 0xA0, 0x00): 40}),
}
COLOUR_TOLERANCE = 40
MARKERS = ((0x00, 0xA0, 0x00), (0xD0, 0x00, 0x00))


def _count(image, colour) -> int:
    import numpy as np

    px = np.asarray(image.convert("RGB"), dtype=int)
    return int((np.abs(px - np.array(colour)).max(axis=2) <= COLOUR_TOLERANCE).sum())


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    out = simulate_run(tmp_path_factory.mktemp("browser"))
    if ARTIFACTS.exists():
        shutil.rmtree(ARTIFACTS)
    ARTIFACTS.mkdir(parents=True)
    shots = {}
    with Chromium(chromium_path(), tmp_path_factory.mktemp("profile"), width=1280,
                  height=1000) as browser:
        browser.open((out / "report.html").as_uri(), settle_s=1.5)
        problems = browser.problems()
        box = browser.evaluate(MAP_BOX)
        shown = {}
        for name, (layers, _) in LAYER_SETS.items():
            shown[name] = browser.evaluate(SET_LAYERS % json.dumps(list(layers)))
            browser.settle(0.3)
            shots[name] = browser.screenshot(ARTIFACTS / f"report-{name}.png")
            print(f"screenshot: {shots[name]}")
        problems += browser.problems()[len(problems):]
    return {"out": out, "problems": problems, "box": box, "shots": shots, "shown": shown}


def test_the_page_loads_without_a_console_message_or_error(page):
    assert page["problems"] == []


def test_the_map_fills_its_box(page):
    left, top, right, bottom = page["box"]
    assert right - left > 600 and bottom - top > 500


def test_each_layer_set_shows_on_the_map(page):
    import numpy as np
    from PIL import Image

    left, top, right, bottom = page["box"]
    crops = {name: Image.open(path).crop((left, top, right, bottom))
             for name, path in page["shots"].items()}
    for name, (layers, colours) in LAYER_SETS.items():
        assert len(page["shown"][name]) == len(layers), (name, page["shown"][name])
        for colour, fewest in colours.items():
            assert _count(crops[name], colour) >= fewest, (name, colour)
        if name != "nothing":  # something drawn that the empty map lacks
            changed = np.asarray(crops[name].convert("L"), dtype=int) \
                != np.asarray(crops["nothing"].convert("L"), dtype=int)
            assert changed.sum() > 1000, name
    for colour in MARKERS:  # the markers are gone with their layers
        assert _count(crops["nothing"], colour) == 0
        assert _count(crops["area"], colour) == 0
