"""Slice a :class:`~geometry.parts.Part` into planar layers.

Sections are taken at mid-layer height with trimesh's multiplane section, and
come back as shapely (Multi)Polygons with holes in the part's own XY.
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
    """

    index: int
    z: float
    height: float
    polygon: Polygon | MultiPolygon
    dropped_slivers: int = 0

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
        }


@dataclass
class SliceOptions:
    """How to cut layers.

    Attributes:
        layer_height: mm, > 0.
        first_layer_height: mm, > 0; ``None`` means ``layer_height``.
        sliver_area: regions (and holes) smaller than this, mm², are dropped
            and counted in :attr:`Layer.dropped_slivers`.
    """

    layer_height: float = 0.25
    first_layer_height: float | None = None
    sliver_area: float = 0.05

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
    z0 = float(part.bounds[0, 2])
    plan = layer_heights(part.height, options, part.source)
    if part.outline is not None:
        poly, dropped = clean_section(part.outline, options.sliver_area)
        return [Layer(i, z, h, poly, dropped) for i, (z, h) in enumerate(plan)]

    zs = np.array([z for z, _ in plan])
    sections = part.mesh.section_multiplane(plane_origin=(0.0, 0.0, z0), plane_normal=(0.0, 0.0, 1.0), heights=zs)
    layers = []
    for i, ((z, h), path) in enumerate(zip(plan, sections)):
        if path is None or len(path.entities) == 0:
            layers.append(Layer(i, z, h, Polygon()))
            continue
        to3d = np.asarray(path.metadata.get("to_3D", np.eye(4)), dtype=float)
        polys = _planar_polygons(path, to3d)
        if not polys:
            layers.append(Layer(i, z, h, Polygon()))
            continue
        poly, dropped = clean_section(MultiPolygon(polys) if len(polys) > 1 else polys[0], options.sliver_area)
        layers.append(Layer(i, z, h, poly, dropped))
    return layers


def _planar_polygons(path, to3d: np.ndarray) -> list[Polygon]:
    """Polygons of a planar section, mapped from the section plane's frame back to part XY."""
    a, b, c, d = to3d[0, 0], to3d[0, 1], to3d[1, 0], to3d[1, 1]
    return [shapely.affinity.affine_transform(p, [a, b, c, d, to3d[0, 3], to3d[1, 3]]) for p in path.polygons_full]


def section_polygon(part: Part, z: float, sliver_area: float = 0.05) -> Polygon | MultiPolygon:
    """The single section of ``part`` at ``z`` mm above its lowest point."""
    if part.outline is not None:
        return clean_section(part.outline, sliver_area)[0]
    z0 = float(part.bounds[0, 2])
    path = part.mesh.section(plane_origin=(0.0, 0.0, z0 + z), plane_normal=(0.0, 0.0, 1.0))
    if path is None:
        return Polygon()
    planar, to3d = path.to_2D()
    polys = _planar_polygons(planar, to3d)
    if not polys:
        return Polygon()
    return clean_section(MultiPolygon(polys) if len(polys) > 1 else polys[0], sliver_area)[0]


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


__all__ = ["Layer", "SliceOptions", "slice_part", "layer_heights", "section_polygon", "identical_slices", "clean_section"]
