"""Slice a :class:`~geometry.parts.Part` into planar layers.

Sections are taken at mid-layer height and come back as shapely
(Multi)Polygons with holes in the part's own XY. Meshes are sliced as they
come, as slicers do: every layer of every shell in one vectorised pass over
the triangles (:func:`mesh_sections`), section chains joined through the mesh
edges they cross, open chains (holes in the mesh) closed across gaps up to
:attr:`SliceOptions.max_gap`, each shell's loops nested by the even-odd rule
and the shells' sections united per layer (overlapping solids counted once).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from geometry.errors import InputError
from geometry.parts import Part, iter_polygons, orient_polygons


@dataclass
class Layer:
    """One planar layer.

    Attributes:
        index: 0-based layer number, bottom first.
        z: section height, mm above the part's lowest point (mid-layer).
        height: layer thickness, mm.
        polygon: the slice, shapely Polygon or MultiPolygon with holes, mm.
        dropped_slivers: regions dropped as slivers (area below tolerance).
        gap_closed: the widest gap, mm, bridged to close an open section chain
            (0 for a watertight mesh).
        open_dropped: open section chains that could not be closed within
            :attr:`SliceOptions.max_gap` and were left out.
    """

    index: int
    z: float
    height: float
    polygon: Polygon | MultiPolygon
    dropped_slivers: int = 0
    gap_closed: float = 0.0
    open_dropped: int = 0

    @property
    def z_top(self) -> float:
        """Top of the layer, mm above the part's lowest point (the nozzle height)."""
        return self.z + self.height / 2

    @property
    def regions(self) -> list[Polygon]:
        return iter_polygons(self.polygon)

    @property
    def holes(self) -> int:
        return sum(len(p.interiors) for p in self.regions)

    def summary(self) -> dict:
        """JSON-friendly description (areas in mm², lengths in mm)."""
        return {
            "index": self.index,
            "z": round(self.z, 6),
            "height": round(self.height, 6),
            "area": round(float(self.polygon.area), 6),
            "regions": len(self.regions),
            "holes": self.holes,
            "dropped_slivers": self.dropped_slivers,
        } | ({"gap_closed_mm": round(self.gap_closed, 6)} if self.gap_closed else {}) \
          | ({"open_chains_dropped": self.open_dropped} if self.open_dropped else {})


@dataclass
class SliceOptions:
    """How to cut layers.

    Attributes:
        layer_height: mm, > 0.
        first_layer_height: mm, > 0; ``None`` means ``layer_height``.
        sliver_area: regions (and holes) smaller than this, mm², are dropped
            and counted in :attr:`Layer.dropped_slivers`.
        max_gap: mm; the ends of open section chains (a mesh with holes) closer
            than this are joined by a straight road edge. Larger closes bigger
            holes (PrusaSlicer's default is also 2 mm) but may bridge two
            unrelated open edges; 0 slices only what is closed.
    """

    layer_height: float = 0.25
    first_layer_height: float | None = None
    sliver_area: float = 0.05
    max_gap: float = 2.0

    def heights(self) -> tuple[float, float]:
        first = self.layer_height if self.first_layer_height is None else self.first_layer_height
        return float(first), float(self.layer_height)


def layer_heights(part_height: float, options: SliceOptions, source: str | None = None) -> list[tuple[float, float]]:
    """(mid-z, height) of every layer for a part ``part_height`` mm tall.

    Layers stack from z = 0; the last layer is kept when at least half of it
    lies inside the part, so the printed height is within half a layer of the
    part's.
    """
    first, h = options.heights()
    for name, value in (("layer height", h), ("first layer height", first)):
        if not np.isfinite(value) or value <= 0:
            raise InputError(source, f"{name} must be positive, got {value:g} mm")
    if first > part_height + 1e-9 or (h > part_height + 1e-9):
        raise InputError(source, f"layer height {max(first, h):g} mm is larger than the part ({part_height:g} mm tall)")
    out = [(first / 2, first)]
    bottom = first
    while bottom + h / 2 < part_height - 1e-9:
        out.append((bottom + h / 2, h))
        bottom += h
    return out


def clean_section(geom, sliver_area: float) -> tuple[Polygon | MultiPolygon, int]:
    """Valid, oriented polygons with slivers removed; returns (polygon, slivers dropped)."""
    geom = shapely.make_valid(geom)
    kept, dropped = [], 0
    for poly in iter_polygons(geom):
        if poly.area < sliver_area:
            dropped += 1
            continue
        holes = []
        for ring in poly.interiors:
            if Polygon(ring).area < sliver_area:
                dropped += 1
            else:
                holes.append(ring)
        kept.append(Polygon(poly.exterior, holes))
    if not kept:
        return Polygon(), dropped
    return orient_polygons(MultiPolygon(kept) if len(kept) > 1 else kept[0]), dropped


def slice_part(part: Part, options: SliceOptions | None = None) -> list[Layer]:
    """Cut ``part`` into layers from its lowest point up.

    Args:
        part: the solid; prismatic parts with an exact outline (TOO results)
            use the outline for every layer, others are sectioned.
        options: layer heights and sliver tolerance.

    Returns:
        The layers, bottom first; empty sections are kept as empty layers so
        layer indices match heights.
    """
    options = options or SliceOptions()
    if not options.max_gap >= 0:
        raise InputError(part.source, f"max gap must be >= 0 mm, got {options.max_gap:g}")
    z0 = float(part.bounds[0, 2])
    plan = layer_heights(part.height, options, part.source)
    if part.outline is not None:
        poly, dropped = clean_section(part.outline, options.sliver_area)
        return [Layer(i, z, h, poly, dropped) for i, (z, h) in enumerate(plan)]

    zs = np.array([z for z, _ in plan])
    sections = mesh_sections(part, z0 + zs, options.max_gap)
    layers = []
    for i, ((z, h), (geom, gap, open_dropped, open_only)) in enumerate(zip(plan, sections)):
        if open_only:
            raise InputError(part.source, f"layer {i} (z = {z:.3f} mm): the section has no closed area, only "
                             f"{open_only} open chain(s) whose ends are more than {options.max_gap:g} mm apart "
                             "(the mesh has a hole wider than the gap-closing tolerance max_gap)")
        poly, dropped = clean_section(geom, options.sliver_area) if geom is not None else (Polygon(), 0)
        layers.append(Layer(i, z, h, poly, dropped, gap, open_dropped))
    return layers


def section_polygon(part: Part, z: float, sliver_area: float = 0.05, max_gap: float = 2.0) -> Polygon | MultiPolygon:
    """The single section of ``part`` at ``z`` mm above its lowest point (empty where nothing closes)."""
    if part.outline is not None:
        return clean_section(part.outline, sliver_area)[0]
    z0 = float(part.bounds[0, 2])
    geom = mesh_sections(part, np.array([z0 + z]), max_gap)[0][0]
    return Polygon() if geom is None else clean_section(geom, sliver_area)[0]


def sections_at(part: Part, zs, sliver_area: float = 0.05, max_gap: float = 2.0) -> list:
    """Sections of ``part`` at absolute heights ``zs`` (mm, the part's own frame, ascending), cleaned as
    :func:`slice_part` cleans a layer: empty Polygons where it has none. A modifier volume (``--fiber-region``)
    is cut at the layers' heights of the part it modifies, so its z is not measured from its own lowest point.

    Raises:
        InputError: a height where the section has only open chains wider apart than ``max_gap``.
    """
    zs = np.asarray(zs, dtype=float)
    if part.outline is not None:
        lo, hi = part.bounds[:, 2]
        poly = clean_section(part.outline, sliver_area)[0]
        return [poly if lo <= z <= hi else Polygon() for z in zs]
    out = []
    for z, (geom, _, _, open_only) in zip(zs, mesh_sections(part, zs, max_gap)):
        if open_only:
            raise InputError(part.source, f"the section at z = {z:.3f} mm has no closed area, only {open_only} open "
                             f"chain(s) whose ends are more than {max_gap:g} mm apart (the mesh has a hole)")
        out.append(clean_section(geom, sliver_area)[0] if geom is not None else Polygon())
    return out


# --------------------------------------------------------------------------- mesh sections


def shell_labels(mesh) -> np.ndarray:
    """(F,) connected-component label of every face: the mesh's shells."""
    from trimesh.graph import connected_component_labels

    return np.asarray(connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces)), dtype=np.intp)


def mesh_sections(part: Part, zs: np.ndarray, max_gap: float = 2.0) -> list[tuple]:
    """Sections of ``part.mesh`` at absolute heights ``zs`` (mm, ascending), all in one pass.

    Returns, per height, ``(geometry or None, widest gap closed mm, open chains dropped,
    open chains when nothing closed)``; the geometry is the union of the shells' sections,
    cavity shells (inward-facing while another shell faces out) taken out.
    """
    mesh = part.mesh
    zs = np.asarray(zs, dtype=float)
    labels = getattr(part, "shells", None)
    if labels is None or len(labels) != len(mesh.faces):
        labels = shell_labels(mesh)
    labels = np.asarray(labels, dtype=np.intp)
    verts = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.intp)
    n_shells = int(labels.max()) + 1 if len(labels) else 0
    tri = verts[faces]
    vol = np.bincount(labels, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0,
                      minlength=n_shells)
    # A mesh whose every normal is flipped is a solid all the same.
    solid = vol > 0 if np.any(vol > 0) else np.ones(n_shells, dtype=bool)
    rings, ring_layer, ring_shell, gaps, dropped = _section_rings(verts, faces, labels, zs, max_gap)
    polys = _even_odd(rings, ring_layer * n_shells + ring_shell)
    per_layer: list[list] = [[] for _ in zs]
    for key, poly in polys:
        per_layer[key // n_shells].append((bool(solid[key % n_shells]), key % n_shells, poly))
    out = []
    for k, entries in enumerate(per_layer):
        if not entries:
            out.append((None, float(gaps[k]), int(dropped[k]), int(dropped[k])))
            continue
        solids = [p for is_solid, _, p in entries if is_solid]
        voids = [p for is_solid, _, p in entries if not is_solid]
        if len({sh for _, sh, _ in entries}) == 1 and not voids:
            geom = solids[0] if len(solids) == 1 else MultiPolygon(solids)
        else:
            geom = shapely.union_all([shapely.make_valid(p) for p in solids]) if solids else Polygon()
            if voids:
                geom = geom.difference(shapely.union_all([shapely.make_valid(p) for p in voids]))
        out.append((geom, float(gaps[k]), int(dropped[k]), 0))
    return out


def _section_rings(verts: np.ndarray, faces: np.ndarray, labels: np.ndarray, zs: np.ndarray, max_gap: float):
    """Closed section loops of every shell at every height: (rings (LinearRing array), layer of each,
    shell of each, widest gap closed per layer, open chains dropped per layer).

    A vertex on the plane counts as above it, so a triangle crossing plane k has exactly two edges
    crossing it. The section point of an edge is named by (edge, layer) and computed once, so chains
    join by integer identity, never by comparing coordinates; each segment runs from the edge the
    triangle's boundary crosses downwards to the one it crosses upwards, which for consistently wound
    shells gives every point one successor, and loops are ordered by pointer jumping, not walked.
    """
    n_layers = len(zs)
    empty = (np.empty(0, dtype=object), np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp),
             np.zeros(n_layers), np.zeros(n_layers, dtype=int))
    fz = verts[faces, 2]
    lo = np.searchsorted(zs, fz.min(axis=1), side="right")
    count = np.searchsorted(zs, fz.max(axis=1), side="right") - lo
    tri = np.repeat(np.arange(len(faces)), count)
    if len(tri) == 0:
        return empty
    k = lo[tri] + np.arange(len(tri)) - (np.cumsum(count) - count)[tri]
    # unique edges per shell, each as (shell, low vertex, high vertex) so both faces name it alike
    fe = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]], axis=2)
    fe = np.concatenate([np.broadcast_to(labels[:, None, None], (len(faces), 3, 1)), fe], axis=2).reshape(-1, 3)
    nv = len(verts)
    if (int(labels.max()) + 1) * nv * nv < 2**62:  # one int64 per edge sorts ~10x faster than rows
        code, face_edge = np.unique((fe[:, 0] * nv + fe[:, 1]) * nv + fe[:, 2], return_inverse=True)
        edges = np.stack([code // (nv * nv), code // nv % nv, code % nv], axis=1)
    else:
        edges, face_edge = np.unique(fe, axis=0, return_inverse=True)
    face_edge = face_edge.reshape(-1, 3)
    above = fz[tri] >= zs[k][:, None]
    nxt_above = np.roll(above, -1, axis=1)  # edge j runs from vertex j to vertex j + 1
    down = np.argmax(above & ~nxt_above, axis=1)
    up = np.argmax(~above & nxt_above, axis=1)
    rows = tri[:, None]
    keys = face_edge[rows, np.stack([down, up], axis=1)] * n_layers + k[:, None]
    node_key, seg = np.unique(keys.ravel(), return_inverse=True)
    seg = seg.reshape(-1, 2)
    node_edge, node_layer = node_key // n_layers, node_key % n_layers
    va, vb = verts[edges[node_edge, 1]], verts[edges[node_edge, 2]]
    t = (zs[node_layer] - va[:, 2]) / (vb[:, 2] - va[:, 2])
    xy = va[:, :2] + t[:, None] * (vb[:, :2] - va[:, :2])
    node_shell = edges[node_edge, 0]
    # A point with more than one successor or predecessor (open, non-manifold or inconsistently
    # wound edges) becomes one chain end per segment; the gap closer rejoins ends that coincide.
    n = len(node_key)
    outdeg = np.bincount(seg[:, 0], minlength=n)
    indeg = np.bincount(seg[:, 1], minlength=n)
    bad = (outdeg > 1) | (indeg > 1)
    if bad.any():
        hit = bad[seg]
        old = seg[hit]
        seg = seg.copy()
        seg[hit] = n + np.arange(len(old))
        xy = np.vstack([xy, xy[old]])
        node_layer = np.concatenate([node_layer, node_layer[old]])
        node_shell = np.concatenate([node_shell, node_shell[old]])
        n = len(xy)
    succ = np.full(n, -1, dtype=np.intp)
    pred = np.full(n, -1, dtype=np.intp)
    succ[seg[:, 0]] = seg[:, 1]
    pred[seg[:, 1]] = seg[:, 0]
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    _, comp = connected_components(coo_matrix((np.ones(len(seg)), (seg[:, 0], seg[:, 1])), shape=(n, n)),
                                   directed=False)
    used = (succ != -1) | (pred != -1)
    n_comp = int(comp.max()) + 1
    has_head = np.zeros(n_comp, dtype=bool)
    has_head[comp[used & (pred == -1)]] = True
    # a cycle is cut before its smallest node, which then starts it
    root = np.full(n_comp, n, dtype=np.intp)
    np.minimum.at(root, comp[used], np.flatnonzero(used))
    cut = succ.copy()
    cut[pred[root[~has_head & (root < n)]]] = -1
    # list ranking: steps from every node to the end of its chain
    steps = (cut != -1).astype(np.int64)
    jump = np.where(cut == -1, np.arange(n), cut)
    while True:
        further = jump[jump]
        if np.array_equal(further, jump):
            break
        steps = steps + steps[jump]
        jump = further
    nodes = np.flatnonzero(used)
    order = nodes[np.lexsort((-steps[nodes], comp[nodes]))]
    c = comp[order]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    ends = np.r_[starts[1:], len(order)]
    closed = ~has_head[c[starts]]
    ring_coords, ring_idx, ring_layer, ring_shell = [], [], [], []
    ci = np.repeat(np.arange(len(starts)), ends - starts)
    lengths = (ends - starts)[closed]
    ok = lengths >= 3
    cl_starts = starts[closed][ok]
    keep_nodes = np.isin(ci, np.flatnonzero(closed)[ok])
    ring_coords.append(xy[order[keep_nodes]])
    ring_idx.append(np.repeat(np.arange(len(cl_starts)), lengths[ok]))
    ring_layer.append(node_layer[order[cl_starts]])
    ring_shell.append(node_shell[order[cl_starts]])
    gaps = np.zeros(n_layers)
    dropped = np.zeros(n_layers, dtype=int)
    open_starts = np.flatnonzero(~closed)
    if len(open_starts):
        groups: dict[tuple[int, int], list] = {}
        for i in open_starts.tolist():
            first = order[starts[i]]
            groups.setdefault((int(node_layer[first]), int(node_shell[first])), []).append(xy[order[starts[i]:ends[i]]])
        base = len(cl_starts)
        for (layer, shell), chains in sorted(groups.items()):
            loops, gap, n_open = _close_gaps(chains, max_gap)
            gaps[layer] = max(gaps[layer], gap)
            dropped[layer] += n_open
            for loop in loops:
                if len(loop) < 3:
                    continue
                ring_coords.append(loop)
                ring_idx.append(np.full(len(loop), base))
                ring_layer.append(np.array([layer]))
                ring_shell.append(np.array([shell]))
                base += 1
    coords = np.vstack(ring_coords)
    if len(coords) == 0:
        return (np.empty(0, dtype=object), np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp), gaps, dropped)
    rings = shapely.linearrings(coords, indices=np.concatenate(ring_idx))
    return rings, np.concatenate(ring_layer), np.concatenate(ring_shell), gaps, dropped


def _close_gaps(chains: list[np.ndarray], max_gap: float) -> tuple[list[np.ndarray], float, int]:
    """Join open chains end to end, nearest ends first, across gaps up to ``max_gap`` mm.

    Returns (closed loops, widest gap bridged in them, chains left open and dropped).
    """
    from scipy.spatial import cKDTree

    m = len(chains)
    ends = np.array([[c[0], c[-1]] for c in chains]).reshape(-1, 2)  # end 2i starts chain i, 2i+1 ends it
    pairs = cKDTree(ends).query_pairs(max_gap, output_type="ndarray") if max_gap > 0 else np.empty((0, 2), int)
    mate = np.full(2 * m, -1)
    gap = np.zeros(2 * m)
    if len(pairs):
        dist = np.hypot(*(ends[pairs[:, 0]] - ends[pairs[:, 1]]).T)
        for p in np.lexsort((pairs[:, 1], pairs[:, 0], dist)).tolist():
            i, j = pairs[p]
            if mate[i] == -1 and mate[j] == -1:
                mate[i], mate[j] = j, i
                gap[i] = gap[j] = dist[p]
    # Chains and joins form paths and cycles; a cycle is a closed loop, a path stays open.
    loops, widest, seen, in_loops = [], 0.0, np.zeros(m, dtype=bool), 0
    for c in range(m):
        if seen[c]:
            continue
        parts, ids, end, closed = [chains[c]], [c], 2 * c + 1, False
        while mate[end] != -1:
            nxt = mate[end]
            if nxt // 2 == c:
                closed = True
                break
            parts.append(chains[nxt // 2] if nxt % 2 == 0 else chains[nxt // 2][::-1])
            ids.append(nxt // 2)
            end = nxt ^ 1  # enter the chain at nxt, leave at its other end
        if closed:
            seen[ids] = True
            in_loops += len(ids)
            loops.append(np.vstack(parts))
            widest = max(widest, float(max(gap[2 * i] for i in ids)), float(max(gap[2 * i + 1] for i in ids)))
        else:
            seen[c] = True
    return loops, widest, m - in_loops


def _even_odd(rings: np.ndarray, group: np.ndarray) -> list[tuple[int, Polygon]]:
    """Polygons of closed loops, loops nested by the even-odd rule within each group (layer and
    shell): a loop inside an odd number of others of its group is a hole of the smallest around it.
    Returns (group, polygon) pairs."""
    if len(rings) == 0:
        return []
    polys = shapely.polygons(rings)
    areas = shapely.area(polys)
    # Candidate pairs only within a group (one STRtree over all layers would pair every layer's
    # rings with every other's: the footprints coincide), pruned by bounding box.
    order = np.argsort(group, kind="stable")
    cut = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1], True])
    pi, pj = [], []
    for g0, g1 in zip(cut[:-1], cut[1:]):
        if g1 - g0 > 1:
            members = order[g0:g1]
            pi.append(np.repeat(members, len(members)))
            pj.append(np.tile(members, len(members)))
    if not pi:
        return [(int(group[i]), polys[i]) for i in range(len(polys))]
    inside, container = np.concatenate(pi), np.concatenate(pj)
    box = shapely.bounds(polys)
    first = shapely.get_coordinates(shapely.get_point(rings, 0))
    px, py = first[inside, 0], first[inside, 1]
    cand = (inside != container) & (box[container, 0] <= px) & (px <= box[container, 2]) \
        & (box[container, 1] <= py) & (py <= box[container, 3])
    inside, container = inside[cand], container[cand]
    hit = shapely.contains_xy(polys[container], px[cand], py[cand])
    inside, container = inside[hit], container[hit]
    depth = np.bincount(inside, minlength=len(polys))
    parent = np.full(len(polys), -1)
    # the smallest container, written last, is the direct parent
    order = np.argsort(-areas[container], kind="stable")
    parent[inside[order]] = container[order]
    holes: dict[int, list] = {}
    for i in np.flatnonzero(depth % 2 == 1).tolist():
        holes.setdefault(int(parent[i]), []).append(rings[i])
    return [(int(group[i]), Polygon(rings[i], holes.get(i, []))) for i in np.flatnonzero(depth % 2 == 0).tolist()]


def identical_slices(layers: list[Layer], tolerance: float = 1e-6) -> list[int]:
    """For each layer, the index of the first layer with the same slice (within ``tolerance`` mm).

    Lets later stages seed and fit a repeated slice once.
    """
    first: list[int] = []
    keys: dict[tuple, list[int]] = {}
    for layer in layers:
        key = tuple(np.round(layer.polygon.bounds, 4)) + (round(layer.polygon.area, 4),) if not layer.polygon.is_empty else ("empty",)
        match = layer.index
        for j in keys.get(key, []):
            other = layers[j].polygon
            if layer.polygon.is_empty and other.is_empty:
                match = j
                break
            if not layer.polygon.is_empty and not other.is_empty and layer.polygon.symmetric_difference(other).area <= tolerance * max(1.0, layer.polygon.length):
                match = j
                break
        keys.setdefault(key, []).append(layer.index)
        first.append(match)
    return first


__all__ = ["Layer", "SliceOptions", "slice_part", "layer_heights", "section_polygon", "identical_slices", "clean_section",
           "mesh_sections", "shell_labels"]
