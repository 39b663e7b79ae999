"""What the report tests share: a quick simulated run and an HTML structure check."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

from tests.shapes import TABLE2_CENTRE_DEG

VOID = frozenset({"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
                  "source", "track", "wbr"})


class PageStructure(HTMLParser):
    """Every tag must be closed in order (no optional end tags), and ``<li>`` inside a list,
    ``<tr>`` inside a table section: a page a parser reads as it was meant."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tables: list[dict[str, list[list[str]]]] = []
        self._section = ""
        self._cell: list[str] | None = None
        self.doctype = ""

    def handle_decl(self, decl: str) -> None:
        self.doctype = decl

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        parent = self.stack[-1] if self.stack else ""
        if tag == "li" and parent not in ("ul", "ol"):
            self.errors.append(f"<li> in <{parent}>")
        if tag == "tr" and parent not in ("thead", "tbody", "tfoot", "table"):
            self.errors.append(f"<tr> in <{parent}>")
        if tag in ("td", "th") and parent != "tr":
            self.errors.append(f"<{tag}> in <{parent}>")
        if tag == "table":
            self.tables.append({"thead": [], "tbody": []})
        if tag in ("thead", "tbody"):
            self._section = tag
        if tag == "tr" and self.tables:
            self.tables[-1].setdefault(self._section, []).append([])
        if tag in ("td", "th"):
            self._cell = []
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag not in VOID:
            self.errors.append(f"<{tag}/> is not a void element")

    def handle_endtag(self, tag: str) -> None:
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else ''}>")
            return
        self.stack.pop()
        if tag in ("td", "th") and self._cell is not None and self.tables:
            self.tables[-1][self._section][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def check_page(text: str) -> PageStructure:
    page = PageStructure()
    page.feed(text)
    page.close()
    if page.stack:
        page.errors.append(f"left open: {page.stack}")
    return page


def simulate_run(folder: Path) -> Path:
    """A 4 km square, 2 drones, two clusters: a simulated run with its report, in seconds."""
    import json

    import numpy as np

    from gcs.cli import main
    from mission.frame import LocalFrame
    from tests.shapes import geojson_polygon

    frame = LocalFrame(lat0_deg=TABLE2_CENTRE_DEG[0], lon0_deg=TABLE2_CENTRE_DEG[1])
    half = 2000.0
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    area = folder / "area.geojson"
    area.write_text(json.dumps(geojson_polygon([frame.point_to_geodetic(x, y)
                                                for x, y in corners])), encoding="utf-8")
    rng = np.random.default_rng(1)
    rows = ["lat,lon"]
    for cx, cy in ((800.0, 600.0), (-900.0, -1100.0)):
        rad = 200.0 * np.sqrt(rng.uniform(0, 1, 300))
        ang = rng.uniform(0, 2 * np.pi, 300)
        for x, y in zip(cx + rad * np.cos(ang), cy + rad * np.sin(ang), strict=True):
            lat, lon = frame.point_to_geodetic(float(x), float(y))
            rows.append(f"{lat:.8f},{lon:.8f}")
    users = folder / "users.csv"
    users.write_text("\n".join(rows) + "\n", encoding="utf-8")
    out = folder / "out"
    code = main(["simulate", "--area", str(area), "--users", str(users), "--drones", "2",
                 "--seed", "3", "--time-limit", "1500", "--out", str(out)])
    assert code == 0
    return out
