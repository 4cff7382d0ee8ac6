"""The realistic-part corpus (fixtures/real, tools/make_real_parts.py): every part loads and slices,
its sections match the CAD, and each broken mesh slices like its clean twin."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from geometry.parts import iter_polygons, load_part
from geometry.slicing import SliceOptions, section_polygon, slice_part

REAL = Path(__file__).resolve().parents[1] / "fixtures" / "real"
EXPECTED = json.loads((REAL / "expected.json").read_text())["parts"]
# The STLs are tessellated at a 0.05 mm chord: on the smallest radii (2.5 mm bores) a polygon loses
# up to ~1 % of a part's area against the CAD circle; 1.5 % still catches a lost hole or rib.
AREA_TOL = 0.015


@pytest.fixture(scope="module")
def parts():
    return {name: load_part(REAL / name) for name in EXPECTED}


def test_corpus_is_complete_and_small():
    files = sorted(p.name for p in REAL.iterdir() if p.suffix in (".stl", ".step"))
    assert files == sorted(EXPECTED) and len(files) >= 12
    assert all((REAL / f).stat().st_size < 150_000 for f in files)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_sections_match_the_cad(name, parts):
    part = parts[name]
    for s in EXPECTED[name]["sections"]:
        poly = section_polygon(part, s["z_mm"])
        regions = iter_polygons(poly)
        assert poly.area == pytest.approx(s["area_mm2"], rel=AREA_TOL), s
        assert len(regions) == s["regions"], s
        assert sum(len(r.interiors) for r in regions) == s["holes"], s


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_layer_slices(name, parts):
    part = parts[name]
    layers = slice_part(part, SliceOptions(layer_height=1.0))
    size = EXPECTED[name]["size_mm"]
    assert part.height == pytest.approx(size[2], abs=0.01)
    assert all(not l.polygon.is_empty for l in layers)
    # nothing outside the part's footprint, nothing left open
    assert all(l.open_dropped == 0 for l in layers)


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if "twin" in EXPECTED[n]))
def test_broken_mesh_slices_like_its_clean_twin(name, parts):
    broken, clean = parts[name], parts[EXPECTED[name]["twin"]]
    assert broken.repaired, "the defects must be noticed and reported"
    a = slice_part(broken, SliceOptions(layer_height=1.0))
    b = slice_part(clean, SliceOptions(layer_height=1.0))
    assert len(a) == len(b)
    for la, lb in zip(a, b):
        assert la.polygon.area == pytest.approx(lb.polygon.area, rel=0.01)
        assert la.polygon.symmetric_difference(lb.polygon).area < 0.01 * lb.polygon.area
        assert la.holes == lb.holes and len(la.regions) == len(lb.regions)


def test_open_mesh_closes_its_gaps_and_says_so(parts):
    part = parts["belt_idler_open.stl"]
    assert any("open edge" in r for r in part.repaired)
    layers = slice_part(part, SliceOptions(layer_height=1.0))
    gaps = [l.gap_closed for l in layers]
    assert max(gaps) > 0 and max(gaps) <= SliceOptions().max_gap
    # with gap closing off, the layers crossing a deleted triangle lose the open bore wall: the bore
    # fills in and the area is wrong, which is what closing protects
    bare = slice_part(part, SliceOptions(layer_height=1.0, max_gap=0.0))
    hit = [i for i, l in enumerate(bare) if l.open_dropped]
    assert hit and all(abs(bare[i].polygon.area / layers[i].polygon.area - 1) > 0.05 for i in hit)


def test_assembly_is_the_union_of_its_three_solids(parts):
    part = parts["assembly3.step"]
    assert any("3 solids" in r for r in part.repaired)
    z6 = next(s for s in EXPECTED["assembly3.step"]["sections"] if s["z_mm"] == 6.0)
    # boss disc + block strip - their overlap: counted once, not summed
    assert section_polygon(part, 6.0).area == pytest.approx(z6["area_mm2"], rel=1e-3)


def test_two_overlapping_shells_are_united(parts):
    part = parts["tnut_two_shells.stl"]
    assert any("2 shells" in r for r in part.repaired)
    poly = section_polygon(part, 3.0)
    assert poly.area == pytest.approx(440.0, rel=1e-9) and poly.geom_type == "Polygon"
