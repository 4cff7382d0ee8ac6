"""The spline planner's fallbacks: what of a layer is printed another way and why (:class:`_Fallback`), and the
plastic regions recorded as fallbacks (:func:`record_plastic_regions`).
"""

from __future__ import annotations

import math

from cam.pipeline.model import Plan


def _where(geom) -> dict:
    """Area (mm²) and bounding box ([[xmin, ymin], [xmax, ymax]] mm) of a fallback's place, for the report."""
    if geom is None or geom.is_empty:
        return {"area_mm2": 0.0, "bbox_mm": None}
    x0, y0, x1, y1 = geom.bounds
    return {"area_mm2": round(float(geom.area), 3),
            "bbox_mm": [[round(float(x0), 3), round(float(y0), 3)], [round(float(x1), 3), round(float(y1), 3)]]}



def _family_footprint(fam, polygon, road_width: float, n_per_segment: int = 16):
    """The slice area a family's kept roads cover (their centre lines, within their spans, widened to a road)."""
    import numpy as np
    import shapely

    from cam.ordering import offset_pieces

    S = fam.root.n_segments
    lines = []
    for k, pieces in offset_pieces(fam).items():
        off = fam.offset(k)
        for u0, u1 in pieces:
            m = max(2, int(math.ceil((u1 - u0) * n_per_segment)) + 1)
            u = np.linspace(u0, u1, m)
            pts = off.evaluate(np.mod(u, S) if fam.closed else np.clip(u, 0.0, S))
            lines.append(shapely.LineString(pts))
    if not lines:
        return None
    return shapely.union_all([ln.buffer(0.5 * road_width) for ln in lines]).intersection(polygon)



def _without_families(fs, drop: set):
    """The set without the families ``drop`` (ids) and the knot links that reach them."""
    from geometry.families import FamilySet

    return FamilySet([f for f in fs.families if f.id not in drop],
                     [lk for lk in fs.links if lk.a[0] not in drop and lk.b[0] not in drop], dict(fs.tags))



class _Fallback:
    """The one fallback rule of the spline planner (issue #18): a layer whose (slice, configuration,
    phase) key cannot print fiber prints the next key of its slice that can, and what none can print
    is left to plastic; the plan never fails for it.

    A key is unusable when its configuration seeded no family or its fit breaks r_min. Its candidates,
    in order: the same configuration unshifted (a phase-shifted key; the shift tightens bends); another
    configuration of the slice, the same phase first (the alternation's stagger), then in
    ``CONFIGURATIONS`` order; last its own fit without the families that break r_min, their area left to
    the plastic gap fill (a configuration with no family at all leaves the whole slice to it). Every step
    is recorded for the layers it changes (``entries``, the report's ``fallbacks``) with where and why.
    """

    def __init__(self, plan: Plan, configurations: tuple):
        self.plan = plan
        self.order = {c: i for i, c in enumerate(configurations)}
        self.entries: list[list[dict]] = [[] for _ in plan.layers]

    def alternative(self, key: tuple, usable) -> tuple | None:
        """The usable key of ``key``'s slice that its layers print instead (None: there is none)."""
        s, c, ph = key
        return min((k for k in usable if k[0] == s and k != key),
                   key=lambda k: (k[2] != ph, self.order.get(k[1], len(self.order)), k[2]), default=None)

    def record(self, layers_of_key: list[int], reason: str, geom, message: str, **extra) -> None:
        for i in layers_of_key:
            self.entries[i].append({"reason": reason, "message": message} | _where(geom) | extra)

    def layers_of(self, key: tuple, configs: list[str], phases: list[int]) -> list[int]:
        return [i for i in range(len(configs)) if (self.plan.same_as[i], configs[i], phases[i]) == key]

    def seeded(self, seeds: dict, configs: list[str], phases: list[int]) -> list[str]:
        """Layers whose configuration seeded no family print another configuration seeded for their slice.
        E.g. the ``field`` configuration on a contour field can find no streamline worth a road; a slice
        with no family in any configuration keeps its key (no fiber; its regions are reported plastic)."""
        out = list(configs)
        keys = sorted({(self.plan.same_as[i], configs[i], phases[i]) for i in range(len(configs))})
        for key in keys:
            s, c, ph = key
            if seeds[s][0][c].families:
                continue
            usable = [(s, c2, ph) for c2, fs in seeds[s][0].items() if fs.families]
            alt = self.alternative(key, usable)
            if alt is None:
                continue
            polygon = self.plan.layers[s].layer.polygon
            members = self.layers_of(key, configs, phases)
            self.record(members, "configuration_empty", polygon,
                        f"seeding found no family in configuration {c!r}; printed as {alt[1]}",
                        configuration=c, printed_as=alt[1])
            for i in members:
                out[i] = alt[1]
        return out

    def fitted(self, fits: dict, refit, configs: list[str], phases: list[int], road_width: float):
        """Resolve every fitted key whose fit breaks r_min, in place of the plan's layers' keys.

        ``fits``: key -> (fitted set, FitReport) of every key printed; ``refit(keys)``: fits (same form)
        of unshifted keys not fitted yet. Returns ``(resolved, configs, phases)``: resolved maps every
        key a layer prints to (fitted set, report, unshifted, dropped family ids).
        """
        resolved = {k: (fs, rep, False, []) for k, (fs, rep) in fits.items() if rep.constraint_satisfied}
        usable = set(resolved)  # what a layer may print instead: feasible fits, and those unshifting rescues
        bad = sorted(k for k, (_, rep) in fits.items() if not rep.constraint_satisfied)
        need = sorted({(s, c, 0) for s, c, ph in bad if ph} - set(fits))
        more = dict(zip(need, refit(need))) if need else {}
        unshifted = {k: (fits | more)[(k[0], k[1], 0)] for k in bad if k[2]}
        configs, phases = list(configs), list(phases)
        # shifted keys first: one their unshifted fit rescues is usable for the keys that follow
        for key in sorted(bad, key=lambda k: (k[2] == 0, k)):
            s, c, ph = key
            members = self.layers_of(key, configs, phases)
            polygon = self.plan.layers[s].layer.polygon
            if ph and unshifted[key][1].constraint_satisfied:
                resolved[key] = (*unshifted[key], True, [])
                usable.add(key)
                self.record(members, "phase_unshifted", polygon, f"configuration {c!r}: the half-spacing phase "
                            "shift breaks the minimum turning radius after fitting; printed unshifted",
                            configuration=c)
                continue
            alt = self.alternative(key, usable)
            if alt is not None:
                fs0, rep0 = fits[key]
                self.record(members, "configuration_infeasible", polygon,
                            f"configuration {c!r}{' shifted' if ph else ''}: {rep0.message}; printed as {alt[1]}"
                            f"{' shifted' if alt[2] else ''}", configuration=c, printed_as=alt[1])
                for i in members:
                    configs[i], phases[i] = alt[1], alt[2]
                continue
            fs0, rep0 = unshifted[key] if ph else fits[key]
            drop = [fr for fr in rep0.families if not fr.feasible]
            for fr in drop:
                reach = "" if fr.reachable_radius is None else \
                    f", {fr.reachable_radius:.3g} mm reachable alone (shared knots free)"
                self.record(members, "family_infeasible", _family_footprint(fs0.family(fr.id), polygon, road_width),
                            f"configuration {c!r}: family {fr.id!r} cannot keep a turning radius of {rep0.r_min:g} mm "
                            f"(tightest {fr.min_radius_after:.3g} mm after fitting{reach}); printed plastic",
                            configuration=c, family=fr.id)
            resolved[key] = (_without_families(fs0, {fr.id for fr in drop}), rep0, bool(ph), [fr.id for fr in drop])
        return resolved, configs, phases



def record_plastic_regions(plan: Plan, process) -> None:
    """Add a fallback entry to each layer for every slice region that prints no fiber road (spline planner,
    fiber on): narrower than a road (nothing a road's width fits in), or no fiber road kept there (a dropped
    family, a configuration without family, fiber too short to print). Run after the short-strand policy,
    so it counts the roads that are printed fiber; the gap fill prints those regions plastic."""
    import shapely

    from cam.strands import FIBER

    if not process.fiber.enabled:
        return
    w = process.process.road_width
    memo: dict = {}
    for lp, first in zip(plan.layers, plan.slice_as):
        fiber = [s.path() for s in lp.strands if s.kind == FIBER and len(s.points) > 1]
        planned = [s.path() for s in lp.planned if len(s.points) > 1]
        key = (first, tuple((s.kind, round(s.length, 6)) for s in lp.planned))
        if key not in memo:
            lines = shapely.MultiLineString(fiber) if fiber else None
            roads = shapely.MultiLineString(planned) if planned else None
            out = []
            for region in lp.layer.regions:
                if lines is not None and lines.intersects(region):
                    continue
                # a road's centre line needs w/2 each side: nothing of the region is that far inside
                narrow = region.buffer(-0.5 * w).is_empty
                if not narrow and lp.fiber_region is not None and region.intersection(lp.fiber_region).area < w * w:
                    continue  # walls, floors, roofs or a no-fiber volume take it all: plastic by design
                if narrow:
                    why = "region narrower than a road"
                elif roads is not None and roads.intersects(region):
                    why = (f"the region's fiber roads are shorter than the shortest fiber run "
                           f"({process.fiber.shortest_strand:g} mm)")
                else:
                    why = "no fiber road kept in the region"
                out.append({"reason": "narrow_region" if narrow else "region_without_fiber",
                            "message": why + "; printed plastic"} | _where(region))
            memo[key] = out
        lp.fallbacks.extend(dict(e) for e in memo[key])
