"""Tests for geometry.medial_axis: skeleton shape, radii, pruning rule, topology, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box

from geometry.errors import InputError
from geometry.medial_axis import END, JUNCTION, MedialAxisConfig, medial_axis

RES = 0.5


def _all_points(ma):
    return np.concatenate([b.points for b in ma.branches]), np.concatenate([b.radius for b in ma.branches])


def _assert_inside_with_true_radius(ma, polygon):
    """Every skeleton point is inside and its radius is its distance to the boundary; and the
    point is medial: its disc, grown by the resolution, touches the boundary in two places
    well apart (light smoothing may move a point that much off the exact axis at a kink)."""
    pts, rad = _all_points(ma)
    assert shapely.contains_xy(polygon, pts[:, 0], pts[:, 1]).all()
    dist = shapely.distance(shapely.points(pts), polygon.boundary)
    np.testing.assert_allclose(rad, dist, atol=RES)
    dense = shapely.get_coordinates(shapely.segmentize(polygon.boundary, RES / 5))
    interior = np.concatenate([b.points[1:-1] for b in ma.branches if len(b.points) > 2])[::3]
    r_int = shapely.distance(shapely.points(interior), polygon.boundary)
    near = cKDTree(dense).query_ball_point(interior, r_int + RES)
    for idx, r in zip(near, r_int):
        contacts = dense[idx]
        spread = np.linalg.norm(contacts[:, None] - contacts[None, :], axis=2).max()
        assert spread > 0.8 * r, "skeleton point is not medial"


def _assert_graph_consistent(ma):
    g = ma.graph
    for b in ma.branches:
        np.testing.assert_allclose(b.points, np.array([g.nodes[n]["xy"] for n in b.nodes]))
        np.testing.assert_allclose(b.radius, [g.nodes[n]["radius"] for n in b.nodes])
        for u, v in zip(b.nodes[:-1], b.nodes[1:]):
            assert g.edges[u, v]["branch"] == b.index
        assert b.length == pytest.approx(np.linalg.norm(np.diff(b.points, axis=0), axis=1).sum())
        assert (g.nodes[b.start_node]["kind"], g.nodes[b.end_node]["kind"]) == (b.start_kind, b.end_kind)
    for n, kind in g.nodes(data="kind"):
        deg = g.degree(n)
        assert kind == (END if deg == 1 else JUNCTION if deg >= 3 else kind)
        if deg == 2:
            assert kind in ("chain", "anchor")


def test_rectangle_skeleton_is_its_centre_line():
    rect = box(0, 0, 100, 10)
    ma = medial_axis(rect, resolution=RES)
    assert len(ma.branches) == 1 and ma.junctions() == [] and len(ma.ends()) == 2
    b = ma.branches[0]
    mid = (b.points[:, 0] > 10) & (b.points[:, 0] < 90)
    assert mid.sum() > 100
    assert np.abs(b.points[mid, 1] - 5.0).max() < 0.1
    assert np.abs(b.radius[mid] - 5.0).max() < 0.1
    # corner branches pruned: the line stops where the end discs touch the short sides
    assert sorted([b.points[0, 0], b.points[-1, 0]]) == pytest.approx([5.0, 95.0], abs=1.0)
    _assert_inside_with_true_radius(ma, rect)
    _assert_graph_consistent(ma)


def test_without_pruning_the_rectangle_keeps_its_corner_branches():
    ma = medial_axis(box(0, 0, 100, 10), resolution=RES, prune_ratio=0.0)
    assert len(ma.branches) == 5 and len(ma.junctions()) == 2 and len(ma.ends()) == 4
    corners = np.array([[0, 0], [0, 10], [100, 0], [100, 10]])
    tips = np.array([ma.xy(n) for n in ma.ends()])
    # tips run into the corners, stopping where the radius falls below resolution / 2
    assert np.linalg.norm(tips[:, None] - corners[None], axis=2).min(axis=1).max() < 1.0


def test_annulus_gives_one_cycle_at_mid_radius():
    ring = Point(0, 0).buffer(20, quad_segs=32).difference(Point(0, 0).buffer(10, quad_segs=32))
    ma = medial_axis(ring, resolution=RES)
    assert len(ma.cycles) == 1 and ma.ends() == []
    c = ma.cycles[0]
    rho = np.linalg.norm(c.points, axis=1)
    assert np.abs(rho - 15.0).max() < 0.15
    assert np.abs(c.radius - 5.0).max() < 0.15
    assert c.area == pytest.approx(np.pi * 15.0 ** 2, rel=0.02)
    assert c.length == pytest.approx(2 * np.pi * 15.0, rel=0.01)
    assert Polygon(c.points).exterior.is_ccw
    _assert_inside_with_true_radius(ma, ring)
    _assert_graph_consistent(ma)


@pytest.mark.parametrize("angles_deg", [(0, 180, 270), (90, 210, 330)], ids=["T", "Y"])
def test_three_member_junction(angles_deg):
    half_width, arm = 3.0, 30.0
    dirs = np.array([[np.cos(np.radians(a)), np.sin(np.radians(a))] for a in angles_deg])
    shape = shapely.union_all([LineString([(0, 0), tuple(arm * d)]).buffer(half_width, cap_style="flat")
                               for d in dirs])
    ma = medial_axis(shape, resolution=RES)
    assert len(ma.junctions()) == 1 and len(ma.branches) == 3 and len(ma.ends()) == 3
    j = ma.junctions()[0]
    assert ma.graph.degree(j) == 3
    assert np.linalg.norm(ma.xy(j)) < half_width
    assert sorted(ma.branches_at(j)) == [0, 1, 2]
    tips = np.array([ma.xy(n) for n in ma.ends()])
    for d in dirs:  # one tip per member, near its far end
        along = tips @ d
        k = int(np.argmax(along))
        assert along[k] == pytest.approx(arm - half_width, abs=1.0)
        assert abs(d[0] * tips[k, 1] - d[1] * tips[k, 0]) < 0.2
    for b in ma.branches:  # half-width along the member, away from the junction and the end
        far = np.linalg.norm(b.points - ma.xy(j), axis=1)
        sel = (far > 2 * half_width) & (far < arm - 3 * half_width)
        assert np.abs(b.radius[sel] - half_width).max() < 0.1
    _assert_inside_with_true_radius(ma, shape)
    _assert_graph_consistent(ma)


def test_l_shape_is_one_bent_branch():
    ell = box(0, 0, 60, 10).union(box(0, 0, 10, 40))
    ma = medial_axis(ell, resolution=RES)
    assert len(ma.branches) == 1 and ma.cycles == []
    b = ma.branches[0]
    ends = sorted([tuple(b.points[0]), tuple(b.points[-1])])
    np.testing.assert_allclose(ends, [(5.0, 35.0), (55.0, 5.0)], atol=1.0)
    # it turns through the corner square, between the inner corner (10, 10) and (5, 5)
    closest = b.points[np.argmin(np.linalg.norm(b.points - [10, 10], axis=1))]
    assert 5.0 <= closest[0] <= 10.0 and 5.0 <= closest[1] <= 10.0
    _assert_inside_with_true_radius(ma, ell)


def test_plate_with_hole_and_truss_cycles_enclose_their_holes():
    plate = box(0, 0, 100, 50).difference(Point(50, 25).buffer(10))
    ma = medial_axis(plate, resolution=RES)
    assert len(ma.cycles) == 1 and ma.ends() == []
    assert Polygon(ma.cycles[0].points).contains(Point(50, 25))

    holes = [Polygon([(x + 6, 6), (x + 34, 6), (x + 20, 34)]) for x in (0, 40, 80)]
    holes += [Polygon([(x + 26, 34), (x + 54, 34), (x + 40, 6)]) for x in (0, 40)]
    truss = box(0, 0, 120, 40).difference(shapely.union_all(holes))
    ma = medial_axis(truss, resolution=RES)
    assert len(ma.cycles) == len(holes)
    for c in ma.cycles:
        loop = Polygon(c.points)
        assert sum(loop.contains(h.centroid) for h in holes) == 1
    assert all(ma.graph.degree(j) == 3 for j in ma.junctions())
    _assert_inside_with_true_radius(ma, truss)
    _assert_graph_consistent(ma)


def test_noisy_circle_with_thousands_of_vertices():
    rng = np.random.default_rng(1)
    a = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    rho = 30.0 + rng.uniform(-0.3, 0.3, a.size)
    noisy = Polygon(np.column_stack([rho * np.cos(a), rho * np.sin(a)]))
    ma = medial_axis(noisy, resolution=RES)
    assert 1 <= len(ma.branches) <= 2 and ma.cycles == []
    pts, rad = _all_points(ma)
    # every hair from the noise is gone: what is left is near the centre, with the big radius
    assert np.linalg.norm(pts, axis=1).max() < 15.0
    assert rad.min() > 15.0
    dist = shapely.distance(shapely.points(pts), noisy.boundary)
    np.testing.assert_allclose(rad, dist, atol=RES)
    assert shapely.contains_xy(noisy, pts[:, 0], pts[:, 1]).all()


def test_square_keeps_a_diagonal():
    ma = medial_axis(box(0, 0, 10, 10), resolution=RES)
    assert len(ma.branches) == 1
    b = ma.branches[0]
    d = b.points[-1] - b.points[0]
    assert abs(abs(d[0]) - abs(d[1])) < 0.5 and np.linalg.norm(d) > 10.0


def test_multipolygon_parts_and_determinism():
    two = MultiPolygon([box(0, 0, 50, 8), box(0, 20, 8, 60)])
    ma1, ma2 = medial_axis(two, resolution=RES), medial_axis(two, resolution=RES)
    assert [b.part for b in ma1.branches] == [0, 1]
    assert len(ma1.branches) == len(ma2.branches)
    for b1, b2 in zip(ma1.branches, ma2.branches):
        assert b1.nodes == b2.nodes
        np.testing.assert_array_equal(b1.points, b2.points)
        np.testing.assert_array_equal(b1.radius, b2.radius)
    assert np.abs(ma1.branches[0].points[:, 1] - 4.0).max() < 0.1
    assert np.abs(ma1.branches[1].points[:, 0] - 4.0).max() < 0.1


def test_config_object_and_overrides_agree():
    cfg = MedialAxisConfig(resolution=0.4, prune_ratio=1.0)
    a = medial_axis(box(0, 0, 40, 6), cfg)
    b = medial_axis(box(0, 0, 40, 6), resolution=0.4, prune_ratio=1.0)
    np.testing.assert_array_equal(a.branches[0].points, b.branches[0].points)
    assert a.config == b.config == cfg


def test_empty_and_bad_input():
    assert medial_axis(Polygon()).branches == []
    with pytest.raises(InputError):
        medial_axis(LineString([(0, 0), (1, 1)]))
    with pytest.raises(InputError):
        medial_axis(box(0, 0, 1, 1), resolution=0.0)
    with pytest.raises(InputError):
        medial_axis(box(0, 0, 1, 1), no_such_option=1)


def test_geometry_module_does_not_import_matplotlib_at_import_time():
    """No module of the package imports matplotlib at the top (only plot_medial_axis does, when called)."""
    import ast
    import pkgutil
    from pathlib import Path

    import geometry.medial_axis as package

    checked = 0
    for info in pkgutil.iter_modules(package.__path__):
        tree = ast.parse((Path(package.__path__[0]) / f"{info.name}.py").read_text(encoding="utf-8"))
        top_level = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        names = [a.name for n in top_level for a in n.names] + [n.module or "" for n in top_level
                                                              if isinstance(n, ast.ImportFrom)]
        assert not any(name.split(".")[0] == "matplotlib" for name in names), info.name
        checked += 1
    assert checked >= 5


def test_plot_helper_draws(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from geometry.medial_axis import plot_medial_axis

    ma = medial_axis(box(0, 0, 30, 6), resolution=RES)
    fig, ax = plt.subplots()
    plot_medial_axis(ax, ma, show_radius=True)
    assert len(ax.lines) >= 2  # boundary ring + branch
    fig.savefig(tmp_path / "ma.png")
    plt.close(fig)


def test_extended_branch_reaches_the_short_sides():
    rect = box(0, 0, 100, 10)
    ma = medial_axis(rect, resolution=RES)
    pts, rad = ma.extended_branch(0, clearance=0.45)
    assert sorted([pts[0, 0], pts[-1, 0]]) == pytest.approx([0.45, 99.55], abs=0.01)
    assert np.abs(pts[:, 1] - 5.0).max() < 0.1
    np.testing.assert_allclose(rad, shapely.distance(shapely.points(pts), rect.boundary))
    assert shapely.contains_xy(rect, pts[:, 0], pts[:, 1]).all()
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert seg.max() <= RES + 1e-9 and seg.min() > 0
    # junction ends stay put: a T's arms extend only at their free ends
    tee = box(-30, -3, 30, 3).union(box(-3, -30, 3, 0))
    ma = medial_axis(tee, resolution=RES)
    for b in ma.branches:
        ext, _ = ma.extended_branch(b.index)
        j_end = b.points[0] if b.start_kind == JUNCTION else b.points[-1]
        assert min(np.linalg.norm(ext[0] - j_end), np.linalg.norm(ext[-1] - j_end)) < 1e-9
        assert len(ext) > len(b.points)


def test_junction_groups_merge_split_truss_nodes():
    # two diagonals landing on a chord: two degree-3 junctions a short branch apart, one node
    node = shapely.union_all([box(0, 0, 60, 6),
                              LineString([(30, 3), (10, 30)]).buffer(3, cap_style="flat"),
                              LineString([(30, 3), (50, 30)]).buffer(3, cap_style="flat")])
    ma = medial_axis(node, resolution=RES)
    assert len(ma.junctions()) == 2 and len(ma.ends()) == 4 and len(ma.branches) == 5
    assert all(ma.graph.degree(j) == 3 for j in ma.junctions())
    assert ma.junction_groups() == [ma.junctions()]
    assert ma.junction_groups(gap_ratio=0.5) == [[j] for j in ma.junctions()]
