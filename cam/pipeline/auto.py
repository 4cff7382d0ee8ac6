"""``--alternate auto`` inside the spline planner: plan every configuration of the slices most layers print
with the planner's own stages, and choose the pattern (:func:`cam.alternation_auto.choose`).
"""

from __future__ import annotations

import time

from cam.pipeline.model import Plan


def scored_slices(same_as: list[int], count: int) -> list[int]:
    """The ``count`` distinct slices (first layer indices) most layers print, lowest index first on ties."""
    layers: dict[int, int] = {}
    for s in same_as:
        layers[s] = layers.get(s, 0) + 1
    return sorted(sorted(layers, key=lambda s: (-layers[s], s))[:count])


def choose_pattern(plan: Plan, process, options, seeds: dict, seed, fit_new, fits: dict, order, by_key: dict,
                   progress=None) -> tuple[str, dict]:
    """The pattern to print and the report's ``alternation`` record.

    ``seed``, ``fit_new`` and ``order`` are :func:`cam.pipeline.splines.run_splines`' stages, filling its
    caches ``seeds`` (slice -> seeded configurations), ``fits`` and ``by_key`` ((slice, configuration,
    phase) -> fit, ordered strands): each scored slice is seeded in every configuration and each of its
    unshifted configurations fitted and ordered once, so the plan reuses the ones it prints.
    """
    from cam.alternation import STAGGERED_PAIR
    from cam.alternation_auto import choose
    from cam.seeding import CONFIGURATIONS

    t0 = time.perf_counter()
    if not process.fiber.enabled:  # nothing is fiber: there is no fiber to score
        return STAGGERED_PAIR, {"mode": "auto", "chosen": STAGGERED_PAIR.split(","), "scores": {},
                                "reason": f"fiber off: printed {STAGGERED_PAIR}", "seconds": 0.0}
    auto = options.auto_alternation
    slices = scored_slices(plan.same_as, auto.slices)
    seed({s: tuple(CONFIGURATIONS) for s in slices})
    keys = [(s, c, 0) for s in slices for c in CONFIGURATIONS if seeds[s][0][c].families]
    fit_new(keys)
    resolved = {k: (fits[k][0], fits[k][1], False, []) for k in keys if fits[k][1].constraint_satisfied}
    order(keys, resolved)
    field = plan.inputs.field
    samples = []
    for s in slices:
        layer = plan.layers[s].layer
        strands, why = {}, {}
        for c in CONFIGURATIONS:
            k = (s, c, 0)
            if not seeds[s][0][c].families:
                strands[c], why[c] = None, f"layer {s}: seeding found no family"
            elif k not in resolved:
                strands[c], why[c] = None, f"layer {s}: {fits[k][1].message}"
            else:
                strands[c] = by_key[k][0] if k in by_key else []
        samples.append({"layer": s, "weight": plan.same_as.count(s), "polygon": layer.polygon,
                        "area": float(layer.polygon.area),
                        "height": layer.height, "field": field.for_z(layer.z), "strands": strands, "why": why})
    if auto.cut_price is None:  # one price per cut: --cut-cost's mm of fiber, as a share of the scored region
        import dataclasses

        weight = sum(x["weight"] for x in samples)
        area = sum(x["weight"] * x["area"] for x in samples) / weight if weight else 0.0
        price = options.cut_cost * process.process.road_width / area if area > 0 else 0.0
        auto = dataclasses.replace(auto, cut_price=round(price, 6))
    pattern, record = choose(samples, CONFIGURATIONS, process.fiber.shortest_strand, process.process.road_width,
                             options.rotate_seams, auto, STAGGERED_PAIR, r_min=process.fiber.min_turning_radius,
                             continuation=process.machine.allow_layer_continuation)
    record["seconds"] = round(time.perf_counter() - t0, 3)
    if progress is not None:
        progress(f"alternation auto: {pattern} ({record['reason']})")
    return pattern, record
