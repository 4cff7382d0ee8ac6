"""The interactive toolpath report (cam.viewer): data, page, `view` command, and the page in a real browser."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from cam.viewer import ROAD_FIELDS, decode_varints, unzigzag, varints, zigzag
from conftest import FIXTURES, ROOT, run_cli

MBB = FIXTURES / "mbb" / "too.npz"
ARTIFACTS = ROOT / "tests" / "artifacts"  # gitignored: the browser test's screenshot
MAX_PAGE_BYTES = 5_000_000  # the target for the default part


def page_data(html_path: Path) -> dict:
    """The JSON the page embeds (report, view, title)."""
    text = Path(html_path).read_text(encoding="utf-8")
    m = re.search(r'<script id="fs-data" type="application/json">(.*?)</script>', text, re.S)
    assert m, "no embedded data"
    return json.loads(m.group(1))


def roads_per_layer(view: dict) -> list[int]:
    return [len(view["roadsets"][L["roads"]]) // len(ROAD_FIELDS) for L in view["layers"]]


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    """The default part planned once, with every output: the page the issue sizes."""
    out = tmp_path_factory.mktemp("plan")
    res = run_cli("plan", MBB, "--out-dir", out)
    assert res.returncode == 0, res.stderr
    return out


def test_varints_round_trip():
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.integers(-2**40, 2**40, 500), [0, -1, 1, 63, -64, 64, 127, 128, -129]])
    data = varints(zigzag(v))
    assert [unzigzag(u) for u in decode_varints(data)] == v.tolist()
    assert len(varints(zigzag([0, 1, -1, 63, -64]))) == 5  # small deltas take one byte


def test_plan_writes_a_self_contained_page_within_size(planned):
    html = planned / "too.report.html"
    report = json.loads((planned / "too.report.json").read_text())
    text = html.read_text(encoding="utf-8")
    assert html.stat().st_size <= MAX_PAGE_BYTES
    # nothing fetched: no external script, stylesheet, image or font
    assert not re.search(r'<(script|link|img|iframe)[^>]+(src|href)=', text, re.I)
    assert "url(http" not in text and "@import" not in text
    # the report stays what it was, plus the viewer's data under a new key
    assert report["fiberslice_report"] == 1 and {"layers", "totals", "warnings", "gcode"} <= set(report)
    data = page_data(html)
    assert data["view"] == report["view"] and "view" not in data["report"]
    assert data["report"]["totals"] == report["totals"]


def test_page_holds_every_road_and_shares_reused_layers(planned):
    report = json.loads((planned / "too.report.json").read_text())
    view = report["view"]
    assert len(view["layers"]) == len(report["layers"])
    want = [L["strands"] + L["gap_fill_roads"] for L in report["layers"]]
    assert roads_per_layer(view) == want
    # fiber roads are those the report counts; cuts are marked on exactly the fiber strands that end in one
    fi = ROAD_FIELDS.index("role"), ROAD_FIELDS.index("cut")
    for L, rep in zip(view["layers"], report["layers"]):
        recs = np.array(view["roadsets"][L["roads"]]).reshape(-1, len(ROAD_FIELDS))
        fiber = np.isin(recs[:, fi[0]], view["fiber_roles"])
        assert fiber.sum() == rep["fiber_strands"]
        assert (recs[fiber, fi[1]] >= 0).sum() == rep["cuts"]
    # layers with one slice share one outline and one field grid; reused plans share polylines
    assert len(view["outlines"]) == report["totals"]["distinct_slices"] == 1
    assert len(view["fields"]) == 1
    total = sum(want)
    assert view["paths"]["n"] < total  # reused layers' polylines stored once


def test_the_default_alternation_chose_a_pattern_that_staggers_the_mbbs_seams(planned):
    """``--alternate auto`` (the default) on the MBB, this suite's one default plan: the pattern it chose
    staggers seams by its rule (at most half a layer's fiber seams on those below), the report measures what
    auto measured, and it lays more fiber than the fixed pair's configurations' mean."""
    report = json.loads((planned / "too.report.json").read_text())
    alt = report["alternation"]
    chosen = ",".join(alt["chosen"])
    assert alt["patterns"][chosen]["staggers"] and alt["patterns"][chosen]["keeps_alignment"]
    assert report["totals"]["stacked_seams"] <= alt["weights"]["max_stacked_seams"] + 0.05
    assert report["totals"]["stacked_seams"] == pytest.approx(alt["patterns"][chosen]["stacked_seams"], abs=0.05)
    fixed = (alt["scores"]["loops"]["fiber_share"] + alt["scores"]["field"]["fiber_share"]) / 2
    assert report["totals"]["fiber_share"] >= fixed - 0.01


def test_view_command_from_report_and_from_gcode(planned, tmp_path):
    report = json.loads((planned / "too.report.json").read_text())
    out = tmp_path / "again.html"
    res = run_cli("view", planned / "too.report.json", "-o", out)
    assert res.returncode == 0, res.stderr
    assert page_data(out)["view"] == report["view"] and "wrote" in res.stderr
    # from the G-code alone: its layers and ;TYPE: roads (one road per ;TYPE: comment in our files)
    gout = tmp_path / "g.html"
    res = run_cli("-q", "view", planned / "too.gcode", "-o", gout)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    data = page_data(gout)
    gcode = (planned / "too.gcode").read_text()
    per_layer = [chunk.count(";TYPE:") for chunk in gcode.split(";LAYER:")[1:]]
    assert roads_per_layer(data["view"]) == per_layer
    assert sum(per_layer) == report["gcode"]["strands"]
    assert set(data["view"]["roles"]) == {"Fiber", "Gap fill", "Plastic"}
    fiber_roads = [L["fiber_strands"] for L in data["report"]["layers"]]
    assert fiber_roads == [L["fiber_strands"] for L in report["layers"]]


def test_view_reads_other_slicers_gcode(tmp_path):
    g = tmp_path / "cura.gcode"
    g.write_text(";FLAVOR:Marlin\nG90\nM83\n;LAYER:0\n;TYPE:WALL-OUTER\nG0 X0 Y0 Z0.2\nG1 X10 Y0 E1\nG1 X10 Y10 E1\n"
                 ";TYPE:FILL\nG1 X0 Y10 E1\nG0 X5 Y5\nG1 X6 Y6 E0.2\n;LAYER:1\n;TYPE:SKIN\nG0 Z0.4\nG2 X10 Y0 I5 J0 E2\n")
    res = run_cli("-q", "view", g)
    assert res.returncode == 0, res.stderr
    data = page_data(tmp_path / "cura.html")
    assert roads_per_layer(data["view"]) == [3, 1]
    assert data["view"]["roles"] == ["WALL-OUTER", "FILL", "SKIN"] and data["view"]["fiber_roles"] == []


def test_view_bad_input_one_line_exit_2_nothing_written(tmp_path):
    not_report = tmp_path / "other.json"
    not_report.write_text('{"hello": 1}\n')
    broken = tmp_path / "broken.json"
    broken.write_text('{"fiberslice_report": 1, "layers": [')
    old = tmp_path / "old.report.json"
    old.write_text('{"fiberslice_report": 1, "layers": [], "gcode": {"file": "gone.gcode"}}\n')
    no_layers = tmp_path / "plain.gcode"
    no_layers.write_text("G1 X1 Y1 E1\n")
    binary = tmp_path / "blob.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    cases = [
        ([tmp_path / "nope.json"], "nope.json: no such file"),
        ([tmp_path], "not a file"),
        ([not_report], "not a fiberslice report"),
        ([broken], "not a valid JSON report"),
        ([old], "holds no toolpath geometry"),
        ([no_layers], ";LAYER:"),
        ([binary], "neither a report"),
        ([no_layers, "-o", no_layers], "overwrite"),
    ]
    for args, message in cases:
        before = sorted(p.name for p in tmp_path.rglob("*"))
        res = run_cli("view", *args)
        lines = [line for line in res.stderr.splitlines() if line.startswith("fiberslice: error:")]
        assert res.returncode == 2 and len(lines) == 1 and message in lines[0], (args, res.stderr)
        assert "Traceback" not in res.stderr
        assert sorted(p.name for p in tmp_path.rglob("*")) == before, args


# --------------------------------------------------------------------------- in a real browser


def find_chromium() -> str | None:
    """A headless-capable Chromium/Chrome: $FIBERSLICE_CHROMIUM, or one on PATH."""
    env = os.environ.get("FIBERSLICE_CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


CHROMIUM = find_chromium()
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="no chromium/chrome binary on PATH (Debian: apt-get "
                                   "install chromium; .ci/run installs it) - the page was not opened in a browser")


def headless(url: str, tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
           f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,1000", "--virtual-time-budget=15000",
           *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)


class _Cells(HTMLParser):
    """The page's state after it ran: the status JSON and the summary table's cells by data-key."""

    def __init__(self):
        super().__init__()
        self.status, self.summary, self._in, self._key, self._cell = "", {}, None, None, 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id") == "fs-status":
            self._in = "status"
        elif a.get("id") == "summary":
            self._in = "summary"
        elif self._in == "summary" and tag == "tr":
            self._key, self._cell = a.get("data-key"), 0
        elif self._in == "summary" and tag == "td":
            self._cell += 1

    def handle_endtag(self, tag):
        if (self._in == "status" and tag == "pre") or (self._in == "summary" and tag == "table"):
            self._in = None

    def handle_data(self, data):
        if self._in == "status":
            self.status += data
        elif self._in == "summary" and self._key and self._cell == 2:
            self.summary[self._key] = self.summary.get(self._key, "") + data


@needs_browser
def test_page_in_headless_chromium_steps_to_layer_3(planned, tmp_path):
    report = json.loads((planned / "too.report.json").read_text())
    url = (planned / "too.report.html").resolve().as_uri() + "#layer=0&steps=3"  # opens layer 0, presses → three times
    t0 = time.perf_counter()
    res = headless(url, tmp_path, "--dump-dom")
    wall = time.perf_counter() - t0
    assert res.returncode == 0, res.stderr[-2000:]
    cells = _Cells()
    cells.feed(res.stdout)
    status = json.loads(cells.status)
    assert status["errors"] == [] and status["ready"]
    layer = report["layers"][3]
    assert status["layer"] == 3 and status["roads_drawn"] == layer["strands"] + layer["gap_fill_roads"]
    # the summary shows the report's numbers
    totals = report["totals"]
    assert cells.summary and all(float(cells.summary[k]) == pytest.approx(totals[k]) for k in cells.summary
                                 if k in totals)
    assert {"alignment", "strands", "fiber_strands", "cuts", "void"} <= set(cells.summary)
    # the cut ledger's counts by reason, as the report gives them (two ends per open fiber strand)
    ledger = {k.split("ends: ")[1].replace(" ", "_"): int(v) for k, v in cells.summary.items() if "ends: " in k}
    assert ledger == {k: v for k, v in totals["cut_ends_by_reason"].items() if v}
    assert sum(ledger.values()) <= 2 * totals["fiber_strands"]
    assert status["first_draw_ms"] <= 2000, status
    print(f"\nheadless chromium: first layer drawn {status['first_draw_ms']} ms after navigation "
          f"(script {status['script_ms']} ms); whole run with browser start {wall:.1f} s")
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "viewer-layer3.png"
    res = headless((planned / "too.report.html").resolve().as_uri() + "#layer=3", tmp_path, f"--screenshot={shot}")
    assert res.returncode == 0 and shot.stat().st_size > 10_000, res.stderr[-2000:]
    print(f"screenshot: {shot}")
