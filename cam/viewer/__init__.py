"""The interactive toolpath report: one self-contained HTML page per plan (issue 24).

``fiberslice plan`` writes ``<part>.report.html`` beside the report; ``fiberslice view`` makes one from
an existing ``report.json`` or from any G-code with ``;LAYER:`` / ``;TYPE:`` comments.

The page is ``page.html`` (package data: its own small canvas JS, no library, no network) with the
data inlined as one JSON object. Geometry is compact: every polyline is quantised to
``1/SCALE`` mm integers, delta- and zigzag-encoded as LEB128 varints and base64'd (about 1.4
characters per coordinate); identical polylines, slice outlines and field grids are stored once and
referenced by the layers that share them (``same_as`` / ``reused_from`` layers print the same roads).
The page decodes and draws only the layer shown.

Data (``view`` object, :data:`VIEW_VERSION`); lengths mm unless a unit says otherwise:

- ``scale``: integer units per mm; ``origin``: [x, y] mm subtracted before quantising;
  ``bounds``: [xmin, ymin, xmax, ymax] mm of everything drawn.
- ``paths``: {``n``, ``xy``, ``align``}: ``n`` polylines in ``xy`` (base64 varints): per polyline
  its vertex count, a flag (1: closed, 2: has alignment bytes), then zigzag deltas (the first from
  ``origin``); ``align``: for each flagged polyline one byte per segment, |t·v| × 250.
- ``roles``: road role names (fiber first when there is fiber); ``fiber_roles``: their indices that
  carry fiber; ``sources``: the strands' ``source`` labels.
- ``roadsets``: lists of roads, :data:`ROAD_FIELDS` integers per road, flattened.
- ``outlines``: per distinct slice, the path ids of its rings; ``fields``: line-field grids
  {``x0``, ``y0``, ``step``, ``nx``, ``ny``, ``theta``: base64 bytes, θ mod π × 250/π, 255 outside}.
- ``layers``: per layer {``i`` index, ``z``, ``roads`` roadset, ``outline``, ``field`` (-1: none)}.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np

VIEW_VERSION = 1
#: quantisation: units per mm (5 µm, far below a road width and the G-code's 1 µm rounding is not needed)
SCALE = 200
#: per road, in order: path id, role, width (µm), source label, length (0.01 mm), alignment (×10⁴, -1: none),
#: minimum turning radius (0.01 mm, -1: straight), flags (1 closed, 2 continues into the next layer),
#: start vertex of a closed path, fiber cut position (0.01 mm of arc length from the start, -1: none)
ROAD_FIELDS = ("path", "role", "width_um", "source", "length", "alignment", "min_radius", "flags", "start", "cut")
FIBER_ROLE, GAP_FILL_ROLE, PLASTIC_ROLE = "Fiber", "Gap fill", "Plastic"
#: the page's role names after the first three, by ``Strand.printed_role`` (walls, floors, roofs: cam.regions)
STRUCTURE_ROLES = {"external_perimeter": "Outer wall", "perimeter": "Wall", "floor": "Floor", "roof": "Roof"}
#: simplification of the drawn polylines, mm: invisible at any zoom the page offers (≤ 1/4 of a pixel at 200 px/mm)
DRAW_TOLERANCE = 0.002
OUTLINE_TOLERANCE = 0.01
FIELD_CELLS = 70  # line-field samples along the longer side


# --------------------------------------------------------------------------- encoding


def varints(values) -> bytes:
    """LEB128 varints of non-negative integers (numpy, vectorised)."""
    u = np.asarray(values, dtype=np.uint64).ravel()
    if not len(u):
        return b""
    nbytes = np.ones(len(u), dtype=np.int64)
    for k in range(1, 10):
        nbytes += u >= np.uint64(1 << (7 * k)) if 7 * k < 64 else 0
    starts = np.cumsum(nbytes) - nbytes
    out = np.zeros(int(nbytes.sum()), dtype=np.uint8)
    for k in range(int(nbytes.max())):
        m = nbytes > k
        byte = (u[m] >> np.uint64(7 * k)) & np.uint64(0x7F)
        out[starts[m] + k] = byte.astype(np.uint8) | ((nbytes[m] > k + 1).astype(np.uint8) << 7)
    return out.tobytes()


def zigzag(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.int64)
    return ((v << 1) ^ (v >> 63)).astype(np.uint64)


def decode_varints(data: bytes) -> list[int]:
    """Inverse of :func:`varints` (for tests and the G-code reader's checks)."""
    out, cur, shift = [], 0, 0
    for b in data:
        cur |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            out.append(cur)
            cur, shift = 0, 0
    return out


def unzigzag(u: int) -> int:
    return (u >> 1) ^ -(u & 1)


class PathTable:
    """Distinct quantised polylines, each stored once; :meth:`add` returns the id."""

    def __init__(self, origin, scale: int = SCALE):
        self.origin = np.asarray(origin, dtype=float)
        self.scale = scale
        self.ids: dict[bytes, int] = {}
        self.chunks: list[np.ndarray] = []  # per path: its count, flag and zigzagged deltas, encoded at the end
        self.align: list[bytes] = []
        self.last = np.zeros(2, dtype=np.int64)

    def quantise(self, points) -> np.ndarray:
        q = np.rint((np.asarray(points, dtype=float).reshape(-1, 2) - self.origin) * self.scale).astype(np.int64)
        if len(q) > 1:  # consecutive duplicates carry nothing to draw
            keep = np.r_[True, np.any(q[1:] != q[:-1], axis=1)]
            q = q[keep]
        return q

    def add(self, q: np.ndarray, closed: bool = False, align: bytes | None = None) -> int:
        key = q.tobytes() + (b"c" if closed else b"o") + (align or b"")
        got = self.ids.get(key)
        if got is not None:
            return got
        flag = (1 if closed else 0) | (2 if align is not None else 0)
        deltas = np.diff(np.vstack([np.zeros((1, 2), np.int64), q]), axis=0)
        self.chunks.append(np.r_[np.array([len(q), flag], dtype=np.uint64), zigzag(deltas.ravel())])
        if align is not None:
            self.align.append(align)
        self.ids[key] = len(self.ids)
        return self.ids[key]

    def to_dict(self) -> dict:
        # varints are byte strings value by value: one call over every path is their concatenation
        xy = varints(np.concatenate(self.chunks)) if self.chunks else b""
        return {"n": len(self.ids), "xy": _b64(xy), "align": _b64(b"".join(self.align))}


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _q(x: float | None, unit: float) -> int:
    if x is None or not math.isfinite(x):
        return -1
    return int(round(x / unit))


def _segment_alignment(q: np.ndarray, closed: bool, scale: int, origin, field) -> bytes:
    """|t·v| per drawn segment, one byte each (× 250), at the segment midpoints."""
    p = q / scale + origin
    if closed:
        p = np.vstack([p, p[:1]])
    if len(p) < 2:
        return b""
    t = np.diff(p, axis=0)
    n = np.linalg.norm(t, axis=1)
    t = t / np.where(n > 0, n, 1.0)[:, None]
    v = field.direction(0.5 * (p[1:] + p[:-1]))
    a = np.abs(np.sum(t * v, axis=1))
    return np.rint(np.clip(np.nan_to_num(a, nan=0.0), 0, 1) * 250).astype(np.uint8).tobytes()


def _canonical_closed(q: np.ndarray) -> tuple[np.ndarray, int]:
    """A closed ring started at its lowest vertex (lexicographic), and where the printed start is in it."""
    k = int(np.lexsort((q[:, 1], q[:, 0]))[0])
    return np.roll(q, -k, axis=0), (-k) % len(q)


# --------------------------------------------------------------------------- from a plan


def _rings(polygon):
    from geometry.parts import iter_polygons

    for poly in iter_polygons(polygon):
        for ring in (poly.exterior, *poly.interiors):
            yield np.asarray(ring.coords)[:-1]


def _field_grid(field, polygon, bounds) -> dict:
    import shapely

    xmin, ymin, xmax, ymax = bounds
    step = max(xmax - xmin, ymax - ymin) / FIELD_CELLS or 1.0
    gx = np.arange(xmin + step / 2, xmax, step)
    gy = np.arange(ymin + step / 2, ymax, step)
    if not len(gx) or not len(gy):
        return {"x0": xmin, "y0": ymin, "step": step, "nx": 0, "ny": 0, "theta": ""}
    X, Y = np.meshgrid(gx, gy)
    inside = shapely.contains_xy(polygon, X.ravel(), Y.ravel())
    code = np.full(X.size, 255, dtype=np.uint8)
    if inside.any():
        th = np.mod(field.theta(np.column_stack([X.ravel()[inside], Y.ravel()[inside]])), math.pi)
        code[inside] = np.rint(th / math.pi * 250).astype(np.uint8) % 250
    return {"x0": round(float(gx[0]), 4), "y0": round(float(gy[0]), 4), "step": round(float(step), 5),
            "nx": len(gx), "ny": len(gy), "theta": _b64(code.tobytes())}


def view_from_plan(plan, process, progress=None) -> dict:
    """The viewer's data of a planned :class:`cam.pipeline.Plan` (strands, slices, field)."""
    from cam.gcode import simplify_polyline, simplify_polylines
    from cam.metrics import alignment_per_strand
    from cam.metrics.radii import _min_turning_radii

    pb = plan.inputs.part.bounds
    layers = plan.layers
    polys = [lp.layer.polygon for lp in layers if not lp.layer.polygon.is_empty]
    pts = [s.points for lp in layers for s in lp.strands if len(s.points)]
    lo = np.min([np.asarray(p.bounds[:2]) for p in polys] + [p.min(axis=0) for p in pts] + [pb[0, :2]], axis=0)
    hi = np.max([np.asarray(p.bounds[2:]) for p in polys] + [p.max(axis=0) for p in pts] + [pb[1, :2]], axis=0)
    bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    origin = np.floor(lo * 100) / 100
    table = PathTable(origin)
    w = process.process.road_width
    dead = process.fiber.dead_length
    roles = [FIBER_ROLE, GAP_FILL_ROLE, PLASTIC_ROLE] + [r for k, r in STRUCTURE_ROLES.items()
                                                         if any(s.printed_role == k for lp in layers for s in lp.strands)]
    sources: dict[str, int] = {}
    outlines, outline_of = [], {}
    fields, field_ids, field_of = [], {}, {}
    roadsets, roadset_ids = [], {}
    memo: dict = {}
    out_layers = []
    field = plan.inputs.field
    for n, (lp, first) in enumerate(zip(layers, plan.slice_as)):
        layer = lp.layer
        if first not in outline_of:
            rings = []
            for ring in _rings(layer.polygon):
                ring = simplify_polyline(np.vstack([ring, ring[:1]]), OUTLINE_TOLERANCE)[:-1]
                q = table.quantise(ring)
                if len(q) >= 3:
                    rings.append(table.add(q, closed=True))
            outline_of[first] = len(outlines) if rings else -1
            if rings:
                outlines.append(rings)
        fz = None if field is None else field.for_z(layer.z)
        fid = -1
        if fz is not None and not layer.polygon.is_empty:
            key = (id(fz), first)
            if key not in field_of:
                grid = _field_grid(fz, layer.polygon, bounds)
                gkey = json.dumps(grid, sort_keys=True)
                if gkey not in field_ids:
                    field_ids[gkey] = len(fields)
                    fields.append(grid)
                field_of[key] = field_ids[gkey]
            fid = field_of[key]
        fill = {id(s) for s in lp.gap_fill}
        fkey = id(fz)
        # layers that reuse a plan print the same polylines, in Strand objects that are often new
        # (dataclasses.replace keeps the points array): key on the array and what the record reads
        def skey(s):
            return (id(s.points), s.kind, s.closed, s.continues_to_next_layer, s.width, s.source, id(s) in fill, fkey,
                    s.role)

        new = [s for s in lp.strands if skey(s) not in memo]
        todo = [s for s in new if id(s) not in fill]
        per_align = {}
        if fz is not None and todo:
            per_align = dict(zip((id(s) for s in todo), alignment_per_strand(todo, fz)))
        # the new roads' drawn polylines and radii in one call each (the same arrays as one at a time)
        drawn = dict(zip(map(id, new), simplify_polylines([s.path() for s in new], DRAW_TOLERANCE)))
        radius = dict(zip(map(id, new), _min_turning_radii(new).tolist()))
        recs = []
        for s in lp.strands:
            got = memo.get(skey(s))  # the plan holds every array, so ids stay unique while this runs
            if got is None:
                got = memo[skey(s)] = _road_record(s, drawn[id(s)], radius[id(s)], id(s) in fill,
                                                   per_align.get(id(s)), fz, table, sources, memo, w, dead, roles)
            if got:
                recs += got
        rs_key = tuple(recs)
        if rs_key not in roadset_ids:
            roadset_ids[rs_key] = len(roadsets)
            roadsets.append(recs)
        out_layers.append({"i": layer.index, "z": round(float(layer.z), 4), "roads": roadset_ids[rs_key],
                           "outline": outline_of[first], "field": fid})
        if progress is not None and (n + 1 == len(layers) or (n + 1) % 50 == 0):
            progress(f"view layer {n + 1}/{len(layers)}: {len(table.ids)} distinct polylines")
    return {"version": VIEW_VERSION, "source": "plan", "scale": table.scale,
            "origin": [float(origin[0]), float(origin[1])], "bounds": [round(b, 4) for b in bounds],
            "road_width": w, "dead_length": dead, "roles": roles, "fiber_roles": [0],
            "sources": list(sources), "paths": table.to_dict(), "outlines": outlines, "fields": fields,
            "roadsets": roadsets, "layers": out_layers, "road_fields": list(ROAD_FIELDS)}


def _road_record(s, drawn: np.ndarray, min_radius: float, gap_fill: bool, align_f, fz, table: PathTable, sources: dict,
                 memo: dict, w: float, dead: float, roles=None) -> list[int]:
    """One road's :data:`ROAD_FIELDS` integers (its polyline added to ``table``); [] for an empty strand.
    ``drawn``: its path simplified to :data:`DRAW_TOLERANCE`, mm; ``min_radius``: its smallest turning
    radius, mm (:func:`cam.metrics.turning_radii`)."""
    from cam.strands import FIBER

    closed = bool(s.closed and len(drawn) > 3)
    q = table.quantise(drawn[:-1] if closed else drawn)
    if not len(q):
        return []
    if len(q) == 1:  # a road shorter than the quantum: drawn as a dot, still counted
        q = np.vstack([q, q])
    start = 0
    closed = closed and len(q) >= 3
    if closed:
        q, start = _canonical_closed(q)
    fiber = s.kind == FIBER
    align = None
    if fiber and fz is not None:
        akey = (q.tobytes(), closed, id(fz))
        align = memo.get(akey)
        if align is None:
            align = memo[akey] = _segment_alignment(q, closed, table.scale, table.origin, fz)
    pid = table.add(q, closed, align)
    rkey = ("r", pid)
    if rkey not in memo:
        memo[rkey] = min_radius
    role = 0 if fiber else (1 if gap_fill else 2)
    if not fiber and not gap_fill and s.printed_role in STRUCTURE_ROLES and roles is not None:
        role = roles.index(STRUCTURE_ROLES[s.printed_role])
    src = sources.setdefault(s.source or "", len(sources))
    length = s.length
    cut = _q(max(0.0, length - dead), 0.01) if fiber and not s.continues_to_next_layer else -1
    flags = (1 if closed else 0) | (2 if s.continues_to_next_layer else 0)
    a = None if gap_fill or align_f is None else float(align_f)
    return [pid, role, _q(s.road_width(w), 0.001), src, _q(length, 0.01), _q(a, 1e-4), _q(memo[rkey], 0.01),
            flags, start, cut]


def slim_report(report: dict) -> dict:
    """The report as the page embeds it: without ``view`` (embedded beside it), the G-code's per-layer
    accounting, and the planners' per-layer diagnostics (fit and ordering internals) the page does not show."""
    out = {k: v for k, v in report.items() if k != "view"}
    if isinstance(out.get("gcode"), dict):
        out["gcode"] = {k: v for k, v in out["gcode"].items() if k != "per_layer"}
    layers = []
    for L in out.get("layers") or []:
        keep = {k: v for k, v in L.items() if not isinstance(v, (dict, list)) or k == "timings_s"}
        planner = L.get("planner")
        if isinstance(planner, dict):
            keep["planner"] = {k: planner[k] for k in ("name", "configuration", "phase_shift") if k in planner}
        by_reason = L.get("cut_ends_by_reason")
        if isinstance(by_reason, dict) and any(by_reason.values()):  # the cut ledger, where fiber is printed
            keep["cut_ends_by_reason"] = by_reason
            joining = ((planner or {}).get("order") or {}).get("joining") or {}
            keep["cut_ledger"] = [[e["x"], e["y"], e["reason"]] for e in joining.get("cut_ledger", [])]
        layers.append(keep)
    out["layers"] = layers
    return out


# --------------------------------------------------------------------------- from G-code

_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")
#: ``;TYPE:`` names that carry fiber
FIBER_TYPES = (FIBER_ROLE,)
#: in a fiberslice G-code (its first line says so), the roles behind the viewers' names (cam.gcode.GCODE_TYPES)
OUR_TYPES = {"Solid infill": FIBER_ROLE, "Internal infill": PLASTIC_ROLE, "Gap fill": GAP_FILL_ROLE,
             "External perimeter": "Outer wall", "Perimeter": "Wall", "Bottom solid infill": "Floor",
             "Top solid infill": "Roof"}


def _arc_points(p0, p1, centre, ccw: bool, step: float = 0.2) -> np.ndarray:
    r = float(np.linalg.norm(p0 - centre))
    a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
    a1 = math.atan2(p1[1] - centre[1], p1[0] - centre[0])
    sweep = a1 - a0
    if ccw and sweep <= 0:
        sweep += 2 * math.pi
    elif not ccw and sweep >= 0:
        sweep -= 2 * math.pi
    n = max(2, int(abs(sweep) * max(r, 1e-6) / step) + 1)
    a = a0 + sweep * np.linspace(0, 1, n)[1:]
    pts = centre + r * np.column_stack([np.cos(a), np.sin(a)])
    pts[-1] = p1
    return pts


def read_gcode(path: str | Path) -> dict:
    """Layers of extruding roads and their ``;TYPE:`` roles from a G-code file.

    Returns {"layers": [{"index", "z", "roads": [{"points", "role", "width"}], "travel_mm"}],
    "header": {key: value} of ``; summary.*`` / ``; stats.*`` lines, "types": [...]}. A road is a run
    of extruding moves with one role and width; a travel (or a move without extrusion) ends it.

    Raises:
        InputError: no ``;LAYER:`` comment, or no extruding move.
    """
    from geometry.errors import InputError

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    layers: list[dict] = []
    header: dict = {}
    types: list[str] = []
    pos = np.zeros(3)
    e = 0.0
    abs_xyz, abs_e = True, True
    role, width = "", None
    cur_layer = None
    ours = False
    road: list | None = None
    road_meta = None

    def close_road():
        nonlocal road
        if road is not None and len(road) >= 2 and cur_layer is not None:
            cur_layer["roads"].append({"points": np.array(road), "role": road_meta[0], "width": road_meta[1]})
        road = None

    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.startswith(";"):
            c = line[1:].strip()
            if c.startswith("generated by fiberslice"):
                ours = True
            elif c.startswith("LAYER:"):
                close_road()
                try:
                    idx = int(c[6:].strip())
                except ValueError:
                    idx = len(layers)
                cur_layer = {"index": idx, "z": None, "roads": [], "travel_mm": 0.0}
                layers.append(cur_layer)
            elif c.startswith("TYPE:"):
                close_road()
                role = c[5:].strip()
                role = OUR_TYPES.get(role, role) if ours else role
                if role not in types:
                    types.append(role)
            elif c.startswith("WIDTH:"):
                try:
                    width = float(c[6:])
                except ValueError:
                    pass
            elif c.startswith("Z:") and cur_layer is not None:
                try:
                    cur_layer["z"] = float(c[2:])
                except ValueError:
                    pass
            elif c.startswith(("summary.", "stats.")) and "=" in c:
                k, v = c.split("=", 1)
                try:
                    header[k.strip()] = json.loads(v.strip())
                except ValueError:
                    header[k.strip()] = v.strip()
            continue
        code = line.split(";", 1)[0].strip().upper()
        if not code:
            continue
        head = code.split()[0]
        words = {k.upper(): float(v) for k, v in _WORD.findall(code[len(head):])}
        if head == "G90":
            abs_xyz = True
        elif head == "G91":
            abs_xyz = False
        elif head == "M82":
            abs_e = True
        elif head == "M83":
            abs_e = False
        elif head == "G92":
            if "E" in words:
                e = words["E"]
            for k, ax in enumerate("XYZ"):
                if ax in words:
                    pos[k] = words[ax]
        elif head in ("G0", "G1", "G2", "G3", "G00", "G01", "G02", "G03"):
            new = pos.copy()
            for k, ax in enumerate("XYZ"):
                if ax in words:
                    new[k] = words[ax] if abs_xyz else pos[k] + words[ax]
            de = 0.0
            if "E" in words:
                de = words["E"] - e if abs_e else words["E"]
                e = words["E"] if abs_e else e + words["E"]
            moved_xy = bool(np.any(np.abs(new[:2] - pos[:2]) > 1e-9))
            if moved_xy and de > 1e-9 and head not in ("G0", "G00"):
                meta = (role, width)
                if road is None or road_meta != meta or np.any(np.abs(np.array(road[-1]) - pos[:2]) > 1e-6):
                    close_road()
                    road, road_meta = [pos[:2].copy()], meta
                if head in ("G2", "G3", "G02", "G03") and ("I" in words or "J" in words):
                    centre = pos[:2] + np.array([words.get("I", 0.0), words.get("J", 0.0)])
                    road.extend(_arc_points(pos[:2], new[:2], centre, head in ("G3", "G03")))
                else:
                    road.append(new[:2].copy())
                if cur_layer is not None and cur_layer["z"] is None:
                    cur_layer["z"] = float(new[2])
            elif moved_xy:
                close_road()
                if cur_layer is not None:
                    cur_layer["travel_mm"] += float(np.linalg.norm(new[:2] - pos[:2]))
            pos = new
    close_road()
    if not layers:
        raise InputError(path, "not a G-code file with ;LAYER: comments (nothing to show)")
    if not any(L["roads"] for L in layers):
        raise InputError(path, "no extruding move after a ;LAYER: comment (nothing to show)")
    return {"layers": layers, "header": header, "types": types}


def view_from_gcode(path: str | Path, progress=None) -> tuple[dict, dict]:
    """(report-like dict, viewer data) of a G-code file: its moves, ``;TYPE:`` roles and ``;LAYER:`` layers."""
    got = read_gcode(path)
    layers = got["layers"]
    pts = [r["points"] for L in layers for r in L["roads"]]
    lo = np.min([p.min(axis=0) for p in pts], axis=0)
    hi = np.max([p.max(axis=0) for p in pts], axis=0)
    origin = np.floor(lo * 100) / 100
    table = PathTable(origin)
    roles: list[str] = [t for t in FIBER_TYPES if t in got["types"]]
    roles += [t for t in got["types"] if t not in roles]
    if not roles or "" in [r["role"] for p in layers for r in p["roads"]]:
        roles.append("")
    widths = [r["width"] for L in layers for r in L["roads"] if r["width"]]
    w = float(np.median(widths)) if widths else 0.45
    roadsets, roadset_ids, out_layers, rep_layers = [], {}, [], []
    for n, L in enumerate(layers):
        recs = []
        fiber_mm = extruded = 0.0
        fiber_roads = 0
        for r in L["roads"]:
            q = table.quantise(r["points"])
            if len(q) < 2:
                continue
            pid = table.add(q)
            length = float(np.linalg.norm(np.diff(r["points"], axis=0), axis=1).sum())
            role = roles.index(r["role"])
            extruded += length
            if r["role"] in FIBER_TYPES:
                fiber_mm += length
                fiber_roads += 1
            recs += [pid, role, _q(r["width"] or w, 0.001), 0, _q(length, 0.01), -1, -1, 0, 0, -1]
        key = tuple(recs)
        if key not in roadset_ids:
            roadset_ids[key] = len(roadsets)
            roadsets.append(recs)
        out_layers.append({"i": L["index"], "z": round(L["z"] or 0.0, 4), "roads": roadset_ids[key],
                           "outline": -1, "field": -1})
        rep_layers.append({"index": L["index"], "z": L["z"], "roads": len(recs) // len(ROAD_FIELDS),
                           "fiber_strands": fiber_roads, "fiber_mm": round(fiber_mm, 3),
                           "extruded_mm": round(extruded, 3), "travel_mm": round(L["travel_mm"], 3)})
        if progress is not None and (n + 1 == len(layers) or (n + 1) % 100 == 0):
            progress(f"view layer {n + 1}/{len(layers)}")
    summary = {k[len("summary."):]: v for k, v in got["header"].items() if k.startswith("summary.")}
    report = {"fiberslice_report": None, "source_gcode": Path(path).name, "layers": rep_layers,
              "totals": {"layers": len(layers), "roads": sum(L["roads"] for L in rep_layers),
                         "extruded_mm": round(sum(L["extruded_mm"] for L in rep_layers), 3),
                         "travel_mm": round(sum(L["travel_mm"] for L in rep_layers), 3)}
              | ({"fiber_strands": sum(L["fiber_strands"] for L in rep_layers)} if FIBER_TYPES[0] in roles else {}),
              "gcode_summary": summary, "gcode_stats": {k[6:]: v for k, v in got["header"].items()
                                                        if k.startswith("stats.")},
              "warnings": []}
    view = {"version": VIEW_VERSION, "source": "gcode", "scale": table.scale,
            "origin": [float(origin[0]), float(origin[1])],
            "bounds": [round(float(v), 4) for v in (lo[0], lo[1], hi[0], hi[1])], "road_width": w,
            "roles": roles, "fiber_roles": [i for i, r in enumerate(roles) if r in FIBER_TYPES],
            "sources": [""], "paths": table.to_dict(), "outlines": [], "fields": [], "roadsets": roadsets,
            "layers": out_layers, "road_fields": list(ROAD_FIELDS)}
    return report, view


# --------------------------------------------------------------------------- the page


def render_html(report: dict, view: dict, title: str) -> str:
    """The self-contained page: the template with the report (without its ``view``) and the view inlined."""
    template = resources.files("cam.viewer").joinpath("page.html").read_text(encoding="utf-8")
    data = {"report": slim_report(report), "view": view, "title": title}
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False, sort_keys=True)
    blob = blob.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return (template.replace("__FIBERSLICE_TITLE__", html.escape(title))
            .replace("__FIBERSLICE_DATA__", blob))


def load_view_input(path: str | Path, progress=None) -> tuple[dict, dict]:
    """(report, view) from a ``report.json`` (its ``view`` key, or the G-code it names when the report
    predates it) or a G-code file.

    Raises:
        InputError: missing file, not a report or G-code, or a report without data or G-code to show.
    """
    from geometry.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file" if not path.exists() else "not a file")
    with open(path, "rb") as fh:
        head = fh.read(4096).lstrip()
    if head.startswith(b"{"):
        try:
            report = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise InputError(path, f"not a valid JSON report: {exc}") from None
        if not isinstance(report, dict) or "fiberslice_report" not in report or not isinstance(report.get("layers"), list):
            raise InputError(path, "not a fiberslice report (no fiberslice_report / layers keys)")
        view = report.get("view")
        if isinstance(view, dict) and view.get("version") == VIEW_VERSION:
            return report, view
        gname = (report.get("gcode") or {}).get("file")
        gpath = path.parent / gname if gname else None
        if gpath is None or not gpath.is_file():
            raise InputError(path, "the report holds no toolpath geometry (planned before `view` existed) and its "
                             f"G-code {gname or '(none named)'} is not beside it; rerun plan or view the G-code")
        if progress is not None:
            progress(f"{path.name} holds no geometry; reading the roads from {gpath}")
        _, view = view_from_gcode(gpath, progress)
        # the G-code's coordinates are placed on the bed and its roads counted per type; the report's metrics stay
        return report, view
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(path, "neither a report (.json) nor a G-code text file") from None
    return view_from_gcode(path, progress)
