"""Tests for geometry.family_file: lossless JSON, exact SVG paths, SVG read-back, clean errors."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geometry.bezier import Spline
from geometry.errors import InputError
from geometry.families import Family, FamilySet, KnotLink
from geometry.family_file import (_parse_path, families_to_svg, familyset_to_dict, read_families, read_svg,
                                  write_families, write_svg)

NS = {"s": "http://www.w3.org/2000/svg"}


def sample_set() -> FamilySet:
    a = Spline([[0, 0], [10, 0], [20, 0], [30, 5]], [0, 0, 0, 0.5], [3, 3, 3, 3], [3, 3, 3, 3], fixed_tangent=[0])
    b = Spline([[0, 10], [10, 0.5], [20, 0.2], [25, -10]], [-0.7, 0.1, 0.2, -1], [2, 2, 2, 2], [2, 2, 2, 2],
               fixed_knot=[3])
    c = Spline.circle((5, 20), 4)
    fs = FamilySet([Family(a, 1.0, (0, 1, 2), id="A", tags={"layer": 3, "configuration": "A"}),
                    Family(b, 1.0, (-1, 0), id="B", tags={"layer": 3, "configuration": "A"}),
                    Family.closed_family(c, 0.8, 2, 1, id="C")],
                   [KnotLink(("A", 1), ("B", 1)), KnotLink(("A", 2), ("B", 2))],
                   tags={"layer": 3, "z": 0.3, "note": "ünïcode ok"})
    return fs.synchronize()


def assert_same(fs1: FamilySet, fs2: FamilySet):
    assert familyset_to_dict(fs1) == familyset_to_dict(fs2)
    for f, g in zip(fs1.families, fs2.families):
        for name in ("knots", "angles", "d_plus", "d_minus", "fixed_tangent", "fixed_knot"):
            a, b = getattr(f.root, name), getattr(g.root, name)
            assert np.array_equal(a, b), name
            if a.dtype == float:  # bit-exact, including the sign of zero
                assert np.array_equal(np.signbit(a), np.signbit(b))


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def family_sets(draw):
    fams = []
    for i in range(draw(st.integers(1, 3))):
        closed = draw(st.booleans())
        n = draw(st.integers(2, 5))
        knots = draw(st.lists(st.tuples(finite, finite), min_size=n, max_size=n))
        vals = [draw(st.lists(finite, min_size=n, max_size=n)) for _ in range(3)]
        ft = draw(st.lists(st.integers(0, n - 1), max_size=n, unique=True))
        fk = draw(st.lists(st.integers(0, n - 1), max_size=n, unique=True))
        root = Spline(knots, *vals, closed=closed, fixed_tangent=ft, fixed_knot=fk)
        spacing = draw(st.floats(min_value=1e-3, max_value=10.0))
        offsets = draw(st.lists(st.integers(-5, 5), min_size=1, max_size=4, unique=True))
        tags = {"layer": draw(st.integers(0, 500)), "configuration": draw(st.text(max_size=5))}
        fams.append(Family(root, spacing, tuple(offsets), id=f"fam{i}", tags=tags))
    links = []
    if len(fams) > 1:
        links.append(KnotLink(("fam0", 0), ("fam1", fams[1].root.n_knots - 1), draw(st.booleans())))
    return FamilySet(fams, links, {"layer": 1})


# ----------------------------------------------------------------------- JSON
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(family_sets())
def test_json_round_trip_is_exact(tmp_path, fs):
    p = write_families(tmp_path / "set.families.json", fs)
    back = read_families(p)
    assert_same(fs, back)
    # Writing the read-back set gives the same bytes.
    p2 = write_families(tmp_path / "again.json", back)
    assert p.read_text() == p2.read_text()


def test_json_holds_everything_the_fitter_needs(tmp_path):
    fs = sample_set()
    data = json.loads(write_families(tmp_path / "s.json", fs).read_text())
    assert data["format"] == "fiberslice-families" and data["version"] == 1
    assert data["units"] == {"length": "mm", "angle": "rad"}
    fa = data["families"][0]
    assert set(fa) == {"id", "closed", "spacing", "offsets", "tags", "knots", "angles", "d_plus", "d_minus",
                       "fixed_tangent", "fixed_knot"}
    assert fa["fixed_tangent"] == [0] and data["families"][1]["fixed_knot"] == [3]
    assert data["links"][0] == {"a": ["A", 1], "b": ["B", 1], "reversed": False}
    back = read_families(tmp_path / "s.json")
    assert back.shared_segments() == fs.shared_segments()
    assert back.variables().size == fs.variables().size


def _mutate(tmp_path, edit):
    fs = sample_set()
    data = familyset_to_dict(fs)
    edit(data)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("edit,reason", [
    (lambda d: d.update(format="something-else"), "not a family file"),
    (lambda d: d.update(version=2), "unsupported family file version 2"),
    (lambda d: d["families"][0].pop("knots"), "missing 'knots'"),
    (lambda d: d["families"][0]["angles"].pop(), "'angles' has 3 values for 4 knots"),
    (lambda d: d["families"][0].update(spacing=0), "'spacing' must be > 0"),
    (lambda d: d["families"][0].update(offsets=[]), "'offsets' must be a non-empty list"),
    (lambda d: d["families"][0].update(fixed_knot=[7]), "knot index 7"),
    (lambda d: d["families"][0]["knots"].__setitem__(0, [1, "x"]), "[x, y] pairs"),
    (lambda d: d["families"][1].update(id="A"), "family id 'A' is used twice"),
    (lambda d: d["links"].append({"a": ["A", 0], "b": ["Q", 0]}), "unknown family 'Q'"),
    (lambda d: d["links"].append({"a": ["A", 1], "b": ["B", 1], "reversed": True}), "contradictory"),
    (lambda d: d["families"][0].update(colour="red"), "unknown key 'colour'"),
    (lambda d: d.update(units={"length": "inch", "angle": "rad"}), "'units'"),
])
def test_bad_family_files_raise_one_line_input_errors(tmp_path, edit, reason):
    p = _mutate(tmp_path, edit)
    with pytest.raises(InputError) as err:
        read_families(p)
    assert reason in str(err.value)
    assert err.value.path == str(p)
    assert "\n" not in str(err.value)


def test_unreadable_and_non_json_files(tmp_path):
    with pytest.raises(InputError, match="cannot read file"):
        read_families(tmp_path / "missing.json")
    p = tmp_path / "broken.json"
    p.write_text('{"format": "fiberslice-families", ')
    with pytest.raises(InputError, match="not valid JSON"):
        read_families(p)
    p.write_text(json.dumps(familyset_to_dict(sample_set())).replace("3.0", "NaN", 1))
    with pytest.raises(InputError, match="NaN is not allowed"):
        read_families(p)


# ------------------------------------------------------------------------ SVG
def _paths(svg_text: str) -> dict[str, ET.Element]:
    root = ET.fromstring(svg_text)
    return {p.get("id"): p for p in root.iterfind(".//s:path", NS)}


def test_svg_paths_hold_exact_control_points():
    fs = sample_set()
    paths = _paths(families_to_svg(fs))
    for f in fs.families:
        expect = {"root": [f.root]}
        expect.update({f"o{k}": f.offset_pieces(k) for k in f.offsets if k != 0})
        for label, pieces in expect.items():
            subpaths = _parse_path(paths[f"{f.id}.{label}"].get("d"))
            assert len(subpaths) == len(pieces)
            for (cp, closed), spline in zip(subpaths, pieces):
                cp[..., 1] = -cp[..., 1]
                assert closed == spline.closed
                assert np.array_equal(cp, spline.control_points())


def test_svg_trims_flipped_offsets():
    fs = FamilySet([Family.closed_family(Spline.circle(radius=1.5), 1.0, n_inward=3, id="small")])
    paths = _paths(families_to_svg(fs))
    assert "small.o1" in paths
    assert "small.o2" not in paths and "small.o3" not in paths


def test_svg_read_back_unchanged_is_identity(tmp_path):
    fs = sample_set()
    p = write_svg(tmp_path / "s.svg", fs)
    assert_same(read_svg(p), fs)
    assert_same(read_svg(p, template=fs), fs)


def _replace_root(svg_text: str, fid: str, spline: Spline, relative: bool = False) -> str:
    tree = ET.ElementTree(ET.fromstring(svg_text))
    for el in tree.getroot().iterfind(".//s:path", NS):
        if el.get("id") == f"{fid}.root":
            cp = spline.control_points().copy()
            cp[..., 1] = -cp[..., 1]
            if relative:  # what a vector editor typically writes, rounded
                parts = [f"m {cp[0, 0, 0]:.8g},{cp[0, 0, 1]:.8g}"]
                for seg in cp:
                    rel = seg[1:] - seg[0]
                    parts.append("c " + " ".join(f"{x:.8g},{y:.8g}" for x, y in rel))
                d = " ".join(parts) + (" z" if spline.closed else "")
            else:
                d = " ".join([f"M {float(cp[0, 0, 0])!r},{float(cp[0, 0, 1])!r}"]
                             + ["C " + " ".join(f"{float(x)!r},{float(y)!r}" for x, y in seg[1:]) for seg in cp])
                d += " Z" if spline.closed else ""
            el.set("d", d)
    return ET.tostring(tree.getroot(), encoding="unicode")


def test_svg_moving_a_shared_knot_moves_both_families(tmp_path):
    fs = sample_set()
    svg = families_to_svg(fs)
    edited = fs.family("A").root.copy()
    edited.knots[1] += [0.5, 0.75]  # dragged in the editor: handles travel with the knot
    p = tmp_path / "edited.svg"
    p.write_text(_replace_root(svg, "A", edited))
    back = read_svg(p)
    target = fs.family("A").root.knots[1] + [0.5, 0.75]
    assert np.allclose(back.family("A").root.knots[1], target)
    assert np.array_equal(back.family("B").root.knots[1], back.family("A").root.knots[1])
    assert np.allclose(back.family("A").root.angles, fs.family("A").root.angles)
    # Untouched knots keep their exact values; the shared segment stays identical.
    assert np.array_equal(back.family("A").root.knots[[0, 2, 3]], fs.family("A").root.knots[[0, 2, 3]])
    assert np.array_equal(back.family("A").root.control_points()[1], back.family("B").root.control_points()[1])
    assert np.allclose(back.family("A").offset(1).knots[1], target + back.family("A").root.normals()[1])


def test_svg_relative_commands_transform_and_rotated_tangent(tmp_path):
    fs = sample_set()
    edited = fs.family("C").root.copy()
    edited.angles[2] += 0.2  # rotate a tangent handle pair
    edited.d_plus[2] *= 1.3  # and stretch one side
    svg = _replace_root(families_to_svg(fs), "C", edited, relative=True)
    # Editors add transforms after moves; these compose to the identity.
    tree = ET.fromstring(svg)
    group = next(g for g in tree.iterfind(".//s:g", NS) if g.get("id") == "family-C")
    group.set("transform", "translate(5,-2) scale(2) translate(-2.5,1) scale(0.5)")
    next(q for q in group if q.get("id") == "C.root").set("transform", "matrix(1,0,0,1,0,0)")
    svg = ET.tostring(tree, encoding="unicode")
    p = tmp_path / "rel.svg"
    p.write_text(svg)
    back = read_svg(p).family("C").root
    assert back.closed
    assert back.angles[2] == pytest.approx(edited.angles[2], abs=1e-6)
    assert back.d_plus[2] == pytest.approx(edited.d_plus[2], abs=1e-5)
    assert np.allclose(back.control_points(), edited.control_points(), atol=1e-5)


def test_svg_projects_a_kinked_handle_back_to_c1(tmp_path):
    fs = sample_set()
    cp = fs.family("B").root.control_points()
    cp[0, 2] += [0.0, 0.3]  # one handle of knot 1 moved off the tangent line
    kinked = Spline.from_control_points(cp, project=True)
    svg = families_to_svg(fs)
    tree = ET.fromstring(svg)
    for el in tree.iterfind(".//s:path", NS):
        if el.get("id") == "B.root":
            c = cp.copy()
            c[..., 1] = -c[..., 1]
            el.set("d", f"M {float(c[0, 0, 0])!r},{float(c[0, 0, 1])!r} "
                   + " ".join("C " + " ".join(f"{float(x)!r},{float(y)!r}" for x, y in seg[1:]) for seg in c))
    p = tmp_path / "kink.svg"
    p.write_text(ET.tostring(tree, encoding="unicode"))
    back = read_svg(p)
    b = back.family("B").root
    assert b.angles[1] == pytest.approx(kinked.angles[1])
    # Still C1 everywhere, and the shared partner follows the new tangent.
    assert back.family("A").root.angles[1] == b.angles[1]


@pytest.mark.parametrize("mutate,reason", [
    (lambda s: s.split(1, 0.5), "root path has 4 segments, the family 3"),
    (lambda s: s.with_params(s.params() + np.r_[np.zeros(6), [1.0, 1.0], np.zeros(12)]), "knot 3 is fixed"),
])
def test_svg_structural_edits_are_rejected(tmp_path, mutate, reason):
    fs = sample_set()
    edited = mutate(fs.family("B").root.copy())
    p = tmp_path / "bad.svg"
    p.write_text(_replace_root(families_to_svg(fs), "B", edited))
    with pytest.raises(InputError, match=re.escape(reason)):
        read_svg(p)


def test_svg_bad_inputs(tmp_path):
    p = tmp_path / "x.svg"
    p.write_text("<svg")
    with pytest.raises(InputError, match="not valid XML"):
        read_svg(p)
    p.write_text('<svg xmlns="http://www.w3.org/2000/svg"><path d="M 0,0 C 1,1 2,2 3,3"/></svg>')
    with pytest.raises(InputError, match="no embedded family data"):
        read_svg(p)
    tree = ET.fromstring(families_to_svg(sample_set()))
    next(g for g in tree.iterfind(".//s:g", NS) if g.get("id") == "family-A").set("transform", "rotate(30)")
    svg = ET.tostring(tree, encoding="unicode")
    p.write_text(svg)
    with pytest.raises(InputError, match="unsupported transform"):
        read_svg(p)
