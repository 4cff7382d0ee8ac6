"""Property-based robustness of the spline planner (issue #18): random slices and fields through seeding,
fitting, the fallback and ordering never raise anything but an InputError, and every fiber road keeps r_min.

The slices are what real parts gave and broke: holes, walls and ribs a fraction of a road wide, slivers,
many small regions, needle-sharp corners, 2 mm and 1 m extents; the fields are constant, spin fast, vanish
(undefined direction) or carry NaN. Examples are derandomized (the same on every run and machine) and few
(each plans a layer, seconds), so the module stays under about a minute on two shared cores.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import MultiPolygon, Point, Polygon, box

from cam.fitting import FitOptions
from cam.metrics import min_turning_radius
from cam.pipeline import (FALLBACK_REASONS, Inputs, LayerPlan, Plan, PlanOptions, apply_short_strand_policy,
                          fallback_warnings, record_plastic_regions, run_splines)
from cam.process import load_process
from cam.strands import FIBER
from geometry.errors import InputError
from geometry.field import OrientationField
from geometry.slicing import Layer

W = 0.9  # mm, the default profile's road width
R_MIN = 3.0  # mm, its fiber's minimum turning radius
#: The report's radius check: r_min·(1 − FitOptions.radius_tolerance), the shortfall a sampled radius may have.
R_OK = R_MIN * (1.0 - FitOptions().radius_tolerance)

#: Each example plans a layer (up to seconds): three per kind of slice keep the module at ~20 s on an idle
#: 2-core machine (the budget is 60 s; several times 20 s when the cores are shared with other jobs).
SETTINGS = settings(max_examples=3, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _rect(w: float, h: float, angle: float = 0.0):
    return affinity.rotate(box(0, 0, w, h), angle, origin=(0, 0))


#: The kinds of slice :func:`slices` draws.
SLICE_KINDS = ("holes", "rib", "sliver", "many", "needles", "strip", "tiny")


@st.composite
def slices(draw, kinds=SLICE_KINDS):
    """A slice (Polygon/MultiPolygon, mm) of one of the kinds that broke real parts."""
    kind = draw(st.sampled_from(kinds))
    angle = draw(st.floats(0, 180))
    if kind == "holes":  # a plate with round and square holes, some close to each other and the edge
        size = draw(st.floats(15, 40))
        plate = box(0, 0, size, 0.6 * size)
        for _ in range(draw(st.integers(1, 4))):
            cx, cy = draw(st.floats(0.15, 0.85)) * size, draw(st.floats(0.15, 0.85)) * 0.6 * size
            r = draw(st.floats(0.5, 0.2 * size))
            hole = Point(cx, cy).buffer(r) if draw(st.booleans()) else box(cx - r, cy - r, cx + r, cy + r)
            plate = plate.difference(hole)
        geom = plate
    elif kind == "rib":  # a block with a wall a fraction of a road (to a few roads) wide standing off it
        t = draw(st.floats(0.1, 3.0)) * W
        length = draw(st.floats(5, 30))
        geom = box(0, 0, 12, 12).union(box(12, 6 - t / 2, 12 + length, 6 + t / 2))
    elif kind == "sliver":  # a needle triangle
        length, base = draw(st.floats(5, 60)), draw(st.floats(0.05, 2.0)) * W
        geom = Polygon([(0, 0), (length, base / 2), (0, base)])
    elif kind == "many":  # many small islands, some below a road
        n = draw(st.integers(4, 12))
        size = draw(st.floats(0.3, 4.0))
        geom = MultiPolygon([box(i * (size + 1.5), j * (size + 1.5), i * (size + 1.5) + size, j * (size + 1.5) + size)
                             for i in range(n // 3 + 1) for j in range(3)][:n])
    elif kind == "needles":  # a star with needle-sharp spikes
        n, r0 = draw(st.integers(3, 9)), draw(st.floats(3, 15))
        r1 = r0 * draw(st.floats(1.5, 4.0))
        a = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
        r = np.where(np.arange(2 * n) % 2 == 0, r1, r0)
        geom = Polygon(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    elif kind == "strip":  # a 1 m long strip: huge extent, small area
        geom = box(0, 0, 1000.0, draw(st.floats(0.3, 2.0)) * W)
    else:  # 2 mm across
        geom = box(0, 0, 2.0, draw(st.floats(0.5, 2.0)))
    geom = affinity.rotate(geom, angle, origin=(0, 0))
    geom = shapely.make_valid(geom)
    geom = shapely.union_all([g for g in shapely.get_parts(geom) if g.geom_type == "Polygon" and g.area > 0.05])
    return kind, geom


@st.composite
def fields(draw, geom):
    """A field over the slice's bounds: constant, fast spinning, vanishing (undefined), or NaN."""
    kind = draw(st.sampled_from(["constant", "spin", "vanishing", "nan_masked", "nan", "contour"]))
    x0, y0, x1, y1 = geom.bounds
    x = np.linspace(x0 - 1, x1 + 1, 24)
    y = np.linspace(y0 - 1, y1 + 1, 24)
    X, Y = np.meshgrid(x, y)
    if kind == "constant":
        return kind, OrientationField.uniform(draw(st.floats(-np.pi / 2, np.pi / 2)))
    if kind == "spin":  # a full turn every few mm: no road can follow it within r_min
        period = draw(st.floats(1.0, 8.0))
        return kind, OrientationField.from_grid(x, y, 2 * np.pi * (X + Y) / period)
    if kind == "vanishing":  # doubled components zero: the direction is undefined everywhere
        return kind, OrientationField(x, y, np.zeros_like(X), np.zeros_like(X))
    if kind == "nan_masked":  # NaN where the density is low (allowed: filled from the nearest dense cell)
        density = (np.hypot(X - X.mean(), Y - Y.mean()) < 0.3 * max(x1 - x0, y1 - y0)).astype(float)
        if not density.any():
            density[0, 0] = 1.0
        theta = np.where(density > 0, 0.3, np.nan)
        return kind, OrientationField.from_grid(x, y, theta, density=density)
    if kind == "nan":  # NaN in the data itself: an input error, never an internal one
        theta = np.full(X.shape, 0.2)
        theta[draw(st.integers(0, 23)), draw(st.integers(0, 23))] = np.nan
        return kind, OrientationField.from_grid(x, y, theta)
    from geometry.field import contour_field

    return kind, contour_field(geom, corner_radius=R_MIN)


def _plan_slice(geom, fld, alternate: str = "loops,field") -> Plan:
    """One layer through the spline planner as ``plan`` runs it: seed, fit, fall back, order, then the
    short-strand policy and the plastic-region check."""
    process = load_process(None)
    layer = Layer(0, 0.125, 0.25, geom)
    b = np.array(geom.bounds).reshape(2, 2)
    part = SimpleNamespace(source="hypothesis", kind="mesh", bounds=np.vstack([np.r_[b[0], 0.0], np.r_[b[1], 0.25]]),
                           height=0.25, repaired=[])
    plan = Plan(inputs=Inputs(part=part, field=fld, field_source="hypothesis"), layers=[LayerPlan(layer)], same_as=[0],
                options=PlanOptions(alternate=alternate))
    run_splines(plan, process, plan.options)
    # every road the planner laid as fiber keeps r_min, by the report's metric and tolerance; checked
    # before the short-strand policy, which prints runs shorter than ~30 mm plastic (most of these slices')
    planned = [s for s in plan.layers[0].strands if s.kind == FIBER]
    assert min_turning_radius(planned) >= R_OK
    plan.planned_fiber = len(planned)
    apply_short_strand_policy(plan, process)
    record_plastic_regions(plan, process)
    plan.warnings.extend(fallback_warnings(plan))
    return plan


def _check(plan: Plan) -> None:
    lp = plan.layers[0]
    fiber = [s for s in lp.strands if s.kind == FIBER]
    assert min_turning_radius(fiber) >= R_OK  # what is printed fiber, too
    for e in lp.fallbacks:
        assert e["reason"] in FALLBACK_REASONS and math.isfinite(e["area_mm2"]) and e["area_mm2"] >= 0
    # a region without fiber is reported, so nothing goes plastic silently
    if lp.layer.polygon.area > 0:
        lines = [s.path() for s in fiber if len(s.points) > 1]
        bare = [g for g in lp.layer.regions if not lines or not shapely.MultiLineString(lines).intersects(g)]
        reported = sum(e["reason"] in ("narrow_region", "region_without_fiber") for e in lp.fallbacks)
        assert reported == len(bare)
    json.dumps(plan.report(), allow_nan=False)  # the report is writable


@pytest.mark.parametrize("slice_kind", SLICE_KINDS)
@SETTINGS
@given(data=st.data())
def test_random_slices_plan_without_internal_error_and_keep_r_min(slice_kind, data):
    kind, geom = data.draw(slices(kinds=(slice_kind,)))
    if geom.is_empty:
        return
    fkind, fld = None, None
    try:
        fkind, fld = data.draw(fields(geom))
        event(f"{kind} slice, {fkind} field")
        plan = _plan_slice(geom, fld)
    except InputError:
        event("InputError")
        return  # bad input said as such (a NaN field, a slice seeding refuses): the one allowed exception
    event("fiber planned" if plan.planned_fiber else "no fiber planned")
    _check(plan)


@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(kind_geom=slices(), alternate=st.sampled_from(["branches", "field", "loops"]))
def test_every_configuration_alone_falls_back_rather_than_failing(kind_geom, alternate):
    """Each configuration alone on the slice's contour field: no second configuration to fall back on,
    so what cannot print fiber must be dropped to plastic, never end the plan."""
    from geometry.field import contour_field

    _kind, geom = kind_geom
    if geom.is_empty:
        return
    try:
        plan = _plan_slice(geom, contour_field(geom, corner_radius=R_MIN), alternate=alternate)
    except InputError:
        return
    _check(plan)


def test_a_region_narrower_than_a_road_is_reported_plastic_and_the_rest_gets_fiber():
    """A block with a 0.3 w rib beside it: the rib is a region of its own (a gap splits them), prints
    plastic with a fallback naming it and its place, and the block still gets fiber (40 × 16 mm: its
    rings are longer than the shortest fiber run, so they carry fiber)."""
    geom = MultiPolygon([box(0, 0, 40, 16), box(42, 0, 42 + 20, 0.3 * W)])
    plan = _plan_slice(geom, OrientationField.uniform(0.0))
    lp = plan.layers[0]
    assert any(s.kind == FIBER for s in lp.strands)
    narrow = [e for e in lp.fallbacks if e["reason"] == "narrow_region"]
    assert len(narrow) == 1 and narrow[0]["area_mm2"] == pytest.approx(20 * 0.3 * W, rel=1e-6)
    (x0, y0), (x1, y1) = narrow[0]["bbox_mm"]
    assert x0 == pytest.approx(42) and x1 == pytest.approx(62)
    assert not any(e["reason"] == "region_without_fiber" for e in lp.fallbacks)
    assert any("narrower than a road" in w and "layer 0" in w for w in plan.warnings)


def test_an_infeasible_family_is_dropped_not_fatal(monkeypatch):
    """Fits that cannot keep r_min on every configuration of the slice: the offending families are dropped
    (plastic, reported with their place) and the plan goes on; before, InputError ended it (exit 2)."""
    import cam.fitting.layers as fitting  # fit_layers looks fit_families up here

    real = fitting.fit_families

    def fail_first(fs, field, options=None, boundary=None, **kw):
        fitted, rep = real(fs, field, options, boundary, **kw)
        if rep.families:  # the first family breaks r_min, as the 225 mm block's 'p0t0' did
            rep.families[0].feasible = False
            rep.constraint_satisfied = False
            rep.message = f"family {rep.families[0].id!r} cannot keep a turning radius of 3 mm"
        return fitted, rep

    monkeypatch.setattr(fitting, "fit_families", fail_first)
    geom = box(0, 0, 40, 16).difference(Point(20, 8).buffer(3))
    plan = _plan_slice(geom, OrientationField.uniform(0.0))
    lp = plan.layers[0]
    dropped = [e for e in lp.fallbacks if e["reason"] == "family_infeasible"]
    assert len(dropped) == 1 and dropped[0]["area_mm2"] > 0 and dropped[0]["bbox_mm"] is not None
    assert lp.info["fit"]["dropped_families"] == [dropped[0]["family"]]
    assert any("cannot keep the minimum turning radius printed plastic" in w for w in plan.warnings)


def test_nlopt_roundoff_is_a_stop_not_an_error(monkeypatch):
    """NLopt's RoundoffLimited derives from Exception only; it escaped the fitter as an internal error
    (issue #18, ``--alternate branches``). A run that stops on it keeps its best point."""
    import nlopt

    import cam.fitting.solvers as fitting  # fit_families and the nlopt it runs
    from cam.seeding import fit_root
    from geometry.families import Family, FamilySet

    real_opt = nlopt.opt

    class Roundoff:
        def __init__(self, *a):
            self._opt = real_opt(*a)

        def __getattr__(self, name):
            return getattr(self._opt, name)

        def optimize(self, x):
            raise nlopt.RoundoffLimited()

    monkeypatch.setattr(fitting.nlopt, "opt", Roundoff)
    t = np.linspace(0, np.pi, 40)
    root, _ = fit_root(np.column_stack([20 + 10 * np.cos(t), 10 * np.sin(t)]))
    fs = FamilySet([Family(root, W, (-1, 0, 1), id="a")])
    _fitted, rep = fitting.fit_families(fs, OrientationField.uniform(0.0), FitOptions(min_radius=R_MIN))
    assert rep.f_after >= rep.f_before - 1e-9  # the start is kept when nothing better was found


def test_cli_plans_a_part_with_a_thin_layer_exit_0_and_reports_the_fallback(tmp_path):
    """A part whose top layer is a fin thinner than a road: `fiberslice plan` writes G-code (exit 0), the
    report lists the fallback on that layer, and the CLI prints one warning line for it."""
    import trimesh

    # 0.8 mm of 14 x 8 mm block (two layers of one slice: its rings are long enough to carry fiber), then
    # a 0.27 mm fin (the top layer)
    base = trimesh.creation.box(extents=(14, 8, 0.8))
    base.apply_translation((7, 4, 0.4))
    fin = trimesh.creation.box(extents=(10, 0.3 * W, 0.5))
    fin.apply_translation((7, 4, 1.05))
    part = tmp_path / "thin_top.stl"
    trimesh.util.concatenate([base, fin]).export(part)
    res = subprocess.run([sys.executable, "-m", "cam.cli", "plan", str(part), "--field", "contour",
                          "--layer-height", "0.5", "--out-dir", str(tmp_path)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "thin_top.gcode").stat().st_size > 0
    report = json.loads((tmp_path / "thin_top.report.json").read_text())
    top = report["layers"][-1]
    assert top["area"] < 0.5 * 10 * W and any(e["reason"] == "narrow_region" for e in top["fallbacks"])
    assert not any(e["reason"] == "narrow_region" for lay in report["layers"][:-1] for e in lay["fallbacks"])
    assert report["fallbacks"]["narrow_region"]["layers"] == [top["index"]]
    lines = [ln for ln in res.stderr.splitlines() if "narrower than a road" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: 1 layer:")
    # progress: each stage reports every distinct layer as it finishes, with a count and elapsed seconds
    for stage, what in (("seed", "slices"), ("fit", "fits"), ("order", "sets"), ("gap fill", "layers")):
        counts = re.findall(rf"\] {stage} layer \d+/3 \((\d+)/(\d+) {what}, [\d.]+ s\)", res.stderr)
        assert counts and [int(k) for k, _ in counts] == list(range(1, int(counts[0][1]) + 1)), (stage, res.stderr)


def test_fit_layers_announces_every_fit_from_worker_processes():
    """With jobs > 1 the fits run in worker processes; each one is still announced to the caller as it
    finishes (the plan's per-layer fit progress), once per distinct layer, reused layers not again."""
    from cam.fitting import fit_layers
    from cam.seeding import fit_root
    from geometry.families import Family, FamilySet

    sets = []
    for i, bend in enumerate((2.0, 4.0, 2.0)):  # the third repeats the first: fitted once
        t = np.linspace(0, 1, 30)
        root, _ = fit_root(np.column_stack([30 * t, bend * np.sin(np.pi * t) + 5]))
        # slices far apart in shape: no warm-start chain joins them, so they are two worker tasks
        sets.append((FamilySet([Family(root, W, (0, 1), id="a")]), box(-2, 0, 32, 14 if i % 2 == 0 else 40)))
    seen = []
    out = fit_layers(sets, OrientationField.uniform(0.0), FitOptions(min_radius=R_MIN), jobs=2,
                     on_layer=lambda i, rep: seen.append((i, rep.f_after)))
    assert sorted(i for i, _ in seen) == [0, 1]
    assert {i: f for i, f in seen} == {0: out[0][1].f_after, 1: out[1][1].f_after}
